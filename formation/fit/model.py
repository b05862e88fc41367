"""Short-horizon prediction of a flight log by the slider model.

Promises:

* :func:`segments` cuts a :class:`~formation.fit.log.FlightLog` into ``K``
  segments of ``H`` samples (the last one padded and masked), the data the
  fit works on, as arrays.
* :func:`predict` flies one segment from its initial state with the slider's
  model (the equations of :func:`formation.slider.substep`: thrust of each valve
  ``valve x T_max x thrust_scale x supply``, the actual wrench matrix with
  misalignment and centre-of-mass offset, ``formation.dynamics.rk4_step``) over
  the log's own time steps, and returns what motion capture would see: the
  geometric centre and the heading. It is differentiable in every parameter
  and in the initial state; with 0/1 valves sampled at the substep it is the
  slider's substep exactly (``tests/fit``).
* :func:`predict_pressure` predicts the logged tank pressure over the whole
  log from the initial tank mass (the air parameters are seen only there).
* Grounding, edges and contacts are not modelled here: a log to fit is a
  free flight (``docs/fit.md``).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from formation import air as air_model
from formation import dynamics
from formation.fit.log import FlightLog
from formation.params import SliderParams
from formation.pytree import pytree_dataclass
from formation.thrusters import actual_wrench_matrix


@pytree_dataclass
class Segments:
    """A log cut into ``K`` segments of ``H`` samples.

    Attributes:
        pose: ``(K, H, 3)`` measured ``[x_m, y_m, yaw_rad]`` (yaw continuous).
        valves: ``(K, H, N)`` valve fractions over each sample's interval.
        dt_s: ``(K, H)`` interval from each sample to the next, s (0 past the end).
        supply: ``(K, H)`` thrust supply factor of each interval (from the
            logged tank pressure; 1 without one).
        mask: ``(K, H)`` 1 for a real sample, 0 for padding.
        t_s: ``(K, H)`` sample times, s.
    """

    pose: jnp.ndarray
    valves: jnp.ndarray
    dt_s: jnp.ndarray
    supply: jnp.ndarray
    mask: jnp.ndarray
    t_s: jnp.ndarray


def segments(log: FlightLog, horizon: int, params: SliderParams) -> Segments:
    """Cut ``log`` into segments of ``horizon`` samples.

    Each segment is predicted from its own free initial state, so a sample's
    interval to the first sample of the next segment is not used.

    Args:
        log: the flight.
        horizon: samples per segment, ``>= 2``.
        params: the slider (its air parameters turn a logged pressure into the
            thrust supply factor).

    Raises:
        ValueError: a horizon below 2 or longer than the log, or a log whose
            valve count differs from the slider's thrusters.
    """
    if horizon < 2 or horizon > log.n_samples:
        raise ValueError(f"segment horizon {horizon} samples: must be in [2, {log.n_samples}] (the log's length)")
    if log.n_thrusters != params.thrusters.count:
        raise ValueError(f"{log.source}: {log.n_thrusters} valve columns, the slider has {params.thrusters.count} thrusters")
    # A last segment shorter than half a horizon says little about its own
    # initial state: drop those samples rather than fit them poorly.
    t_count = log.n_samples
    if t_count % horizon and t_count % horizon < max(2, horizon // 2):
        t_count -= t_count % horizon
    k = -(-t_count // horizon)
    pad = k * horizon - t_count
    dt = np.append(np.diff(log.t_s), 0.0)[:t_count]
    if log.pressure_bar is None:
        supply = np.ones(t_count)
    else:
        supply = np.asarray(air_model.thrust_supply_factor(jnp.asarray(filled_pressure(log)[:t_count]), params.air), np.float64)
    pose = np.concatenate([log.position_m, log.yaw_rad[:, None]], axis=1)[:t_count]
    valves = log.valves[:t_count]

    def cut(a):
        a = np.concatenate([a, np.zeros((pad,) + a.shape[1:])], axis=0)
        return a.reshape((k, horizon) + a.shape[1:])

    mask = cut(np.ones(t_count))
    dt = cut(dt)
    dt[:, -1] = 0.0  # the interval into the next segment is not used
    dtype = params.dtype
    return Segments(
        pose=jnp.asarray(cut(pose), dtype),
        valves=jnp.asarray(cut(valves), dtype),
        dt_s=jnp.asarray(dt, dtype),
        supply=jnp.asarray(cut(supply), dtype),
        mask=jnp.asarray(mask, dtype),
        t_s=jnp.asarray(cut(log.t_s[:t_count]), dtype),
    )


def observe(state: jnp.ndarray, params: SliderParams) -> jnp.ndarray:
    """``(3,)`` what motion capture sees of ``state``: the geometric centre
    (the state's position is the centre of mass's, ``docs/model.md``) and the heading."""
    c, s = jnp.cos(state[2]), jnp.sin(state[2])
    off = params.thrusters.com_offset_m
    return jnp.stack([state[0] - (c * off[0] - s * off[1]), state[1] - (s * off[0] + c * off[1]), state[2]])


def predict(params: SliderParams, state0: jnp.ndarray, valves: jnp.ndarray, dt_s: jnp.ndarray, supply: jnp.ndarray) -> jnp.ndarray:
    """Fly one segment and observe it.

    Args:
        params: the slider (one, unbatched).
        state0: ``(6,)`` initial ``[x, y, theta, v_x, v_y, r]`` of the centre of mass.
        valves: ``(H, N)`` valve fractions of each interval.
        dt_s: ``(H,)`` interval lengths, s.
        supply: ``(H,)`` thrust supply factors.

    Returns:
        ``(H, 3)`` observed ``[x, y, yaw]`` at each sample (the first is state0's).
    """
    th = params.thrusters
    a = actual_wrench_matrix(th)
    pm = params.platform

    def body(state, xs):
        u, dt, sup = xs
        wrench = a @ (u * th.max_thrust_n * sup)
        nxt = dynamics.rk4_step(state, wrench, pm.mass_kg, pm.inertia_kg_m2, dt)
        return nxt, observe(state, params)

    _, obs = jax.lax.scan(body, state0, (valves, dt_s, supply))
    return obs


def predict_all(params: SliderParams, states0: jnp.ndarray, seg: Segments) -> jnp.ndarray:
    """``(K, H, 3)`` :func:`predict` of every segment from ``states0`` ``(K, 6)``."""
    return jax.vmap(predict, in_axes=(None, 0, 0, 0, 0))(params, states0, seg.valves, seg.dt_s, seg.supply)


def pose_residual(pred: jnp.ndarray, seg: Segments, position_std_m: float, yaw_std_rad: float) -> jnp.ndarray:
    """``(K, H, 3)`` measurement-weighted residuals ``(predicted - measured) / std``
    (the heading's difference wrapped to ``(-pi, pi]``), zero on padding."""
    d = pred - seg.pose
    dyaw = jnp.arctan2(jnp.sin(d[..., 2]), jnp.cos(d[..., 2]))
    r = jnp.stack([d[..., 0] / position_std_m, d[..., 1] / position_std_m, dyaw / yaw_std_rad], axis=-1)
    return r * seg.mask[..., None]


def initial_guess(seg: Segments, fit_samples: int = 20) -> jnp.ndarray:
    """``(K, 6)`` starting states: the first measured pose of each segment and
    the velocity of a straight line fitted to its first ``fit_samples`` samples
    (in the body frame, as the state holds it)."""
    pose = np.asarray(seg.pose, np.float64)
    t = np.asarray(seg.t_s, np.float64)
    m = np.asarray(seg.mask, bool)
    out = np.zeros((pose.shape[0], 6))
    for k in range(pose.shape[0]):
        n = min(fit_samples, int(m[k].sum()))
        tk = t[k, :n] - t[k, 0]
        rate = np.polyfit(tk, pose[k, :n], 1)[0] if n >= 2 else np.zeros(3)
        th = pose[k, 0, 2]
        c, s = np.cos(th), np.sin(th)
        out[k] = [pose[k, 0, 0], pose[k, 0, 1], th, c * rate[0] + s * rate[1], -s * rate[0] + c * rate[1], rate[2]]
    return jnp.asarray(out, seg.pose.dtype)


@pytree_dataclass
class AirTrack:
    """The whole log's air data, for the tank-pressure residual.

    Attributes:
        valves: ``(T, N)`` valve fractions of each interval.
        dt_s: ``(T,)`` interval lengths, s (0 after the last sample).
        pressure_bar: ``(T,)`` logged tank pressure (0 where not sampled).
        filled_bar: ``(T,)`` the same, interpolated over the gaps.
        sampled: ``(T,)`` 1 where the row has a pressure sample.
        supply: ``(T,)`` thrust supply factor from it.
    """

    valves: jnp.ndarray
    dt_s: jnp.ndarray
    pressure_bar: jnp.ndarray
    filled_bar: jnp.ndarray
    sampled: jnp.ndarray
    supply: jnp.ndarray


def filled_pressure(log: FlightLog) -> np.ndarray:
    """``(T,)`` the logged tank pressure, linearly interpolated over rows
    without a sample (for the supply factor and the bearings' flow)."""
    p = log.pressure_bar
    ok = np.isfinite(p)
    return np.interp(log.t_s, log.t_s[ok], p[ok])


def air_track(log: FlightLog, params: SliderParams) -> AirTrack:
    """The log's air data (``ValueError`` if it has no ``pressure_bar`` column)."""
    if log.pressure_bar is None:
        raise ValueError(f"{log.source}: no 'pressure_bar' column; the air parameters are seen only through the tank pressure")
    dtype = params.dtype
    filled = jnp.asarray(filled_pressure(log), dtype)
    return AirTrack(
        valves=jnp.asarray(log.valves, dtype),
        dt_s=jnp.asarray(np.append(np.diff(log.t_s), 0.0), dtype),
        pressure_bar=jnp.asarray(np.nan_to_num(log.pressure_bar), dtype),
        filled_bar=filled,
        sampled=jnp.asarray(np.isfinite(log.pressure_bar), dtype),
        supply=air_model.thrust_supply_factor(filled, params.air),
    )


def predict_pressure(params: SliderParams, tank_mass0_kg: jnp.ndarray, track: AirTrack) -> jnp.ndarray:
    """``(T,)`` tank pressure predicted from the initial tank mass by the air
    bookkeeping of ``formation.air`` (isothermal tank, the default): each
    interval draws the bearings' flow and the nozzles' flow per newton of
    full-supply thrust (``1 / exhaust_velocity`` at the set point) times the
    full-supply thrust its valves opened, both at the logged pressure."""
    th, air = params.thrusters, params.air
    thrust_full = (track.valves * th.max_thrust_n * th.thrust_scale).sum(axis=-1)
    per_newton = jax.vmap(lambda p: air_model.thruster_flow_per_newton(air_model.initial_air(p, air), air))(track.filled_bar)
    used = (air_model.bearing_flow_kg_s(track.filled_bar, air) + thrust_full * per_newton) * track.dt_s
    mass = tank_mass0_kg - jnp.concatenate([jnp.zeros((1,), used.dtype), jnp.cumsum(used)[:-1]])
    return air_model.pressure_from_mass(mass, air)


@dataclasses.dataclass(frozen=True)
class NoiseModel:
    """Measurement noise the residuals are weighted by (``docs/fit.md``).

    Attributes:
        position_std_m: of each position coordinate. DESIGN: 5 mm (the
            sensing default, ``docs/world.md``).
        yaw_std_rad: of the heading. DESIGN: 0.01 rad.
        pressure_std_bar: of the tank pressure (used when air parameters are
            fitted). DESIGN: 1 bar (the sensing default).
    """

    position_std_m: float = 0.005
    yaw_std_rad: float = 0.01
    pressure_std_bar: float = 1.0
