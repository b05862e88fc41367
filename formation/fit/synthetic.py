"""Synthetic flight logs made by the simulator, for tests and the docs.

Promises:

* :func:`synthesize` flies one slider through :func:`formation.world.step`
  (PWM, the real valve pattern, hardware errors, air) with per-substep traces,
  and returns the :class:`~formation.fit.log.FlightLog` motion capture would
  have recorded: the geometric centre and heading at every substep, with
  optional Gaussian measurement noise, the valve states, the tank pressure
  at every control step (2 Hz; empty in the rows between).
* A gentle centring feedback (on by default) keeps long flights on the table.
* :func:`identification` (the default manoeuvre) interleaves excitation
  and spin-ups; :func:`excitation` is a manoeuvre that excites every thruster and stays near
  where it starts: random firings, each control step followed by its mirror
  (the thrusters whose nominal wrenches are the negatives), so velocity and
  spin return close to zero every two steps.
* :func:`spin_up` fires the counter-clockwise set (the paper's directed
  motion) for a while, then the clockwise set as long: the manoeuvre that pins
  down the inertia (``docs/fit.md``).
* :func:`perturbed` draws "true" hardware around a base slider.
* The same arguments give the same log.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from formation.air import tank_pressure_bar
from formation.allocation import allocate
from formation.fit.log import FlightLog
from formation.fit.model import observe
from formation.params import SliderParams
from formation.thrusters import MOTION_NAMES, directed_motion_command, nominal_wrench_matrix
from formation.world import default_world_params, initial_world_state, step

#: Where a synthetic flight starts: the middle of the paper's 4 x 4 m table, at rest.
START_STATE = (2.0, 2.0, 0.0, 0.0, 0.0, 0.0)
START_PRESSURE_BAR = 200.0  # paper, Sec. "Initial Test": filled to 200 bar


def mirror_permutation(params: SliderParams) -> np.ndarray:
    """``(N,)`` for each thruster the one whose nominal wrench is its negative.

    Raises:
        ValueError: a layout without such pairs (the paper's has four).
    """
    a = np.asarray(nominal_wrench_matrix(params.thrusters), np.float64)
    out = []
    for k in range(a.shape[1]):
        d = np.linalg.norm(a + a[:, [k]], axis=0)
        j = int(np.argmin(d))
        if d[j] > 1e-6:
            raise ValueError(f"thruster {k + 1} has no mirror thruster (no nominal wrench is its negative)")
        out.append(j)
    return np.asarray(out)


def excitation(params: SliderParams, n_steps: int, *, seed: int = 0, fire_prob: float = 0.4) -> np.ndarray:
    """``(n_steps, N)`` magnitude commands, N: random firings and their mirrors.

    Each thruster fires with probability ``fire_prob`` at a random duty in
    ``[0.5, 1]`` of its full thrust in even steps; odd steps fire the mirrors.
    """
    rng = np.random.default_rng(seed)
    tmax = np.asarray(params.thrusters.max_thrust_n, np.float64)
    mirror = mirror_permutation(params)
    out = np.zeros((n_steps, tmax.size))
    for i in range(0, n_steps, 2):
        m = np.where(rng.random(tmax.size) < fire_prob, rng.uniform(0.5, 1.0, tmax.size), 0.0) * tmax
        out[i] = m
        if i + 1 < n_steps:
            out[i + 1, mirror] = m
    return out


def identification(params: SliderParams, n_steps: int, *, seed: int = 0, pairs: int = 4, fire_prob: float = 0.5) -> np.ndarray:
    """``(n_steps, N)`` the default manoeuvre to fit from: blocks of
    ``2 pairs + 6`` control steps, ``pairs`` :func:`excitation` pairs, then a
    :func:`spin_up` of 2 steps, 2 coasting and 2 back down, the spin's sense
    alternating from block to block (translation pins the thrust-to-mass
    ratios, the spin the inertia)."""
    rng = np.random.default_rng(seed)
    blocks = []
    for b in range(-(-n_steps // (2 * pairs + 6))):
        exc = excitation(params, 2 * pairs, seed=int(rng.integers(2**31)), fire_prob=fire_prob)
        spin = spin_up(params, 2, 2)
        blocks += [exc, spin if b % 2 == 0 else spin[::-1]]
    return np.concatenate(blocks)[:n_steps]


def spin_up(params: SliderParams, spin_steps: int, coast_steps: int = 0) -> np.ndarray:
    """``(2 spin_steps + coast_steps, N)``: counter-clockwise set fully open for
    ``spin_steps``, coast, then the clockwise set as long (spin back down)."""
    ccw = np.asarray(directed_motion_command(MOTION_NAMES.index("counter_clockwise"), params.thrusters))
    cw = np.asarray(directed_motion_command(MOTION_NAMES.index("clockwise"), params.thrusters))
    n = ccw.size
    return np.concatenate([np.tile(ccw, (spin_steps, 1)), np.zeros((coast_steps, n)), np.tile(cw, (spin_steps, 1))])


def perturbed(base: SliderParams, *, seed: int = 0, mass_rel: float = 0.05, inertia_rel: float = 0.1, thrust_scale_std: float = 0.05) -> SliderParams:
    """``base`` with mass and inertia off by up to ``mass_rel`` / ``inertia_rel``
    (uniform, relative) and thrust scales ``1 + thrust_scale_std * n``."""
    rng = np.random.default_rng(seed)
    pm, th = base.platform, base.thrusters
    n = th.count
    return base.replace(
        platform=pm.replace(
            mass_kg=pm.mass_kg * (1.0 + rng.uniform(-mass_rel, mass_rel)),
            inertia_kg_m2=pm.inertia_kg_m2 * (1.0 + rng.uniform(-inertia_rel, inertia_rel)),
        ),
        thrusters=th.replace(thrust_scale=jnp.asarray(1.0 + thrust_scale_std * rng.standard_normal(n), th.thrust_scale.dtype)),
    )


#: Gains of the centring feedback that keeps a synthetic flight near its start
#: (position N/m, velocity N s/m, yaw rate N m s). DESIGN: gentle beside 0.7 N thrusters.
CENTRING_GAINS = (0.3, 1.5, 0.5)


@functools.partial(jax.jit, static_argnames=("gains",))
def _fly(wp, ws, commands, keys, centre, gains):
    kp, kd, kr = gains
    th = jax.tree.map(lambda x: x[0], wp.slider.thrusters)

    def body(ws, xs):
        m, k = xs
        s = ws.sliders.state[0]
        c, sn = jnp.cos(s[2]), jnp.sin(s[2])
        # PD on the true state toward the start, in the body frame; its firings
        # are logged like the excitation's, so they inform the fit too.
        f_in = -kp * (s[:2] - centre) - kd * jnp.stack([c * s[3] - sn * s[4], sn * s[3] + c * s[4]])
        wrench = jnp.stack([c * f_in[0] + sn * f_in[1], -sn * f_in[0] + c * f_in[1], -kr * s[5]])
        m = jnp.clip(m + allocate(th, wrench).thrust_n, 0.0, th.max_thrust_n)
        ws, ev = step(wp, ws, m[None], key=k)
        return ws, (ev.trace.state[:, 0], ev.trace.valve_open[:, 0], ws.sliders.air, ws.edge_hit_count[0])

    _, (states, valves, air, edges) = jax.lax.scan(body, ws, (commands, keys))
    return states, valves, air, edges


def synthesize(
    truth: SliderParams,
    commands,
    *,
    position_std_m: float = 0.0,
    yaw_std_rad: float = 0.0,
    pressure_std_bar: float = 0.0,
    thrust_noise_std: float = 0.0,
    seed: int = 0,
    start_state=START_STATE,
    start_pressure_bar: float = START_PRESSURE_BAR,
    centring: bool = True,
) -> FlightLog:
    """Fly ``commands`` with hardware ``truth`` and record it as motion capture would.

    Args:
        truth: the slider's actual parameters (one, unbatched).
        commands: ``(C, N)`` magnitude commands per control step, N.
        position_std_m, yaw_std_rad: Gaussian measurement noise of the pose.
        pressure_std_bar: Gaussian noise of the logged tank pressure.
        thrust_noise_std: the world's per-firing thrust noise (process noise
            the log does not see; 0 by default).
        seed: of the measurement and thrust noise.
        start_state: ``[x, y, theta, v_x, v_y, r]`` of the centre of mass.
        start_pressure_bar: initial tank pressure.
        centring: add a gentle PD feedback (:data:`CENTRING_GAINS`, on the true
            state, allocated by ``formation.allocation``) that holds the slider
            near its start, as a lab would fly a long identification run.

    Returns:
        A log with one sample per substep (``C S + 1`` rows).

    Raises:
        ValueError: the flight touched a table edge (not a free flight).
    """
    dtype = truth.dtype
    commands = jnp.asarray(commands, dtype)
    wp = default_world_params(1, dtype, slider=truth, trace_substeps=True, thrust_noise_std=thrust_noise_std)
    ws = initial_world_state(wp, jnp.asarray(start_state, dtype)[None], start_pressure_bar)
    keys = jax.random.split(jax.random.PRNGKey(seed), commands.shape[0])
    centre = jnp.asarray(start_state[:2], dtype)
    states, valves, air, edges = _fly(wp, ws, commands, keys, centre, CENTRING_GAINS if centring else (0.0, 0.0, 0.0))
    if int(edges[-1]) > 0:
        raise ValueError("the synthetic flight hit a table edge: shorten it or change the manoeuvre")
    s_count = truth.timing.substeps_per_control
    states = jnp.concatenate([ws.sliders.state[:1], states.reshape(-1, 6)], axis=0)
    obs = np.asarray(jax.vmap(lambda s: observe(s, truth))(states), np.float64)
    valves = np.asarray(valves, np.float64).reshape(-1, truth.thrusters.count)
    valves = np.concatenate([valves, np.zeros((1, valves.shape[1]))], axis=0)
    # The tank pressure as a 2 Hz sensor would log it: at the start of every
    # control step (where the world reports the tank), empty in the rows between.
    p_steps = np.asarray(jax.vmap(lambda a: tank_pressure_bar(a, truth.air))(jax.tree.map(lambda x: x[:, 0], air)), np.float64)
    t = np.arange(obs.shape[0]) * truth.timing.substep_dt_s
    p = np.full(t.size, np.nan)
    p[::s_count] = np.concatenate([[start_pressure_bar], p_steps])
    p[::s_count] += pressure_std_bar * np.random.default_rng(seed + 1).standard_normal(p[::s_count].size)
    rng = np.random.default_rng(seed)
    pos = obs[:, :2] + position_std_m * rng.standard_normal((obs.shape[0], 2))
    yaw = obs[:, 2] + yaw_std_rad * rng.standard_normal(obs.shape[0])
    return FlightLog(t_s=t, position_m=pos, yaw_rad=yaw, valves=valves, pressure_bar=p, source="<synthetic>")
