"""A per-agent Kalman filter on the sensed own and relative poses (coasts through dropouts).

Promises:

* :func:`init_state` is one agent's :class:`EstimatorState` for ``n_agents`` agents;
  :func:`update` runs one control step of the filter and returns the filtered
  observation, shaped like :class:`formation.world.Observation` with one
  neighbour slot per agent (slot ``j`` holds agent ``j``), so any controller
  written for the raw observation runs on it unchanged.
* The model is the double integrator per axis (the design model of
  ``docs/policies.md``): a constant-velocity Kalman filter with white
  acceleration noise of spectral density ``q`` per axis (``Q = q [[dt^3/3,
  dt^2/2], [dt^2/2, dt]]``), driven by the command the controller issued last
  step (own axes by ``+a``, relative axes by ``-a``: the neighbours' own commands
  are unknown and are part of ``q``). Own axes ``x, y, theta`` (inertial) are
  updated every step from the own pose and velocity; the relative axes of
  neighbour ``j`` (inertial position, and the relative heading) are updated
  when a slot holds ``j`` (position and velocity; heading without a rate
  measurement) and only predicted otherwise: the filter coasts, and a
  neighbour unseen for longer than ``coast_s`` leaves the filtered
  observation's mask.
* Measurement stds are gains (defaults: the DESIGN sensing stds of
  ``formation.world.params.SensingParams``); a scenario with other sensing sets
  them in the controller's gains. Angles are innovated wrapped to ``[-pi, pi)``.
"""

from __future__ import annotations

import jax.numpy as jnp

from formation.controllers.base import Gain, rot, wrap
from formation.pytree import pytree_dataclass, where_tree
from formation.world import Observation

#: std used for "not measured" (the heading-rate channels): a gain of ~0.
_UNMEASURED = 1.0e4


@pytree_dataclass
class EstimatorState:
    """One agent's filter.

    Attributes:
        own_x: ``(3, 2)`` ``[value, rate]`` of inertial ``x``, ``y`` (m, m/s) and ``theta`` (rad, rad/s).
        own_p: ``(3, 2, 2)`` their covariances.
        rel_x: ``(A, 3, 2)`` of each agent relative to self: inertial ``x``, ``y`` and heading.
        rel_p: ``(A, 3, 2, 2)`` their covariances.
        age_s: ``(A,)`` time since each agent was last seen, s (large: never).
        accel: ``(3,)`` last command as inertial accelerations ``[a_x, a_y (m/s^2), alpha (rad/s^2)]``.
        started: bool, the own axes have been initialized from a measurement.
    """

    own_x: jnp.ndarray
    own_p: jnp.ndarray
    rel_x: jnp.ndarray
    rel_p: jnp.ndarray
    age_s: jnp.ndarray
    accel: jnp.ndarray
    started: jnp.ndarray


def gains(use: float = 1.0) -> dict[str, Gain]:
    """The estimator's gains (every stateful controller has them); ``use``: the default of ``estimator``."""
    return {
        "estimator": Gain(use, "1: act on the Kalman-filtered observation (formation.controllers.estimator); 0: on the raw one", lo=0.0, hi=1.0),
        "est_accel_psd": Gain(1.0e-4, "white-acceleration spectral density of the filter's model, (m/s^2)^2/Hz (rad^2/s^3 for headings)", lo=0.0, lo_open=True),
        "est_position_std_m": Gain(0.005, "own position measurement std, m (DESIGN sensing)", lo=0.0, lo_open=True),
        "est_heading_std_rad": Gain(0.01, "own heading measurement std, rad (DESIGN sensing)", lo=0.0, lo_open=True),
        "est_velocity_std_m_s": Gain(0.01, "own velocity measurement std, m/s (DESIGN sensing)", lo=0.0, lo_open=True),
        "est_yaw_rate_std_rad_s": Gain(0.01, "own yaw-rate measurement std, rad/s (DESIGN sensing)", lo=0.0, lo_open=True),
        "est_neighbour_position_std_m": Gain(0.02, "neighbour relative position std, m (DESIGN sensing)", lo=0.0, lo_open=True),
        "est_neighbour_heading_std_rad": Gain(0.02, "neighbour relative heading std, rad (DESIGN sensing)", lo=0.0, lo_open=True),
        "est_neighbour_velocity_std_m_s": Gain(0.02, "neighbour relative velocity std, m/s (DESIGN sensing)", lo=0.0, lo_open=True),
        "coast_s": Gain(5.0, "longest time a neighbour is flown on prediction alone before it leaves the mask, s", lo=0.0),
    }


def init_state(n_agents: int, dtype) -> EstimatorState:
    big = jnp.asarray(1.0e2, dtype)
    p0 = big * jnp.eye(2, dtype=dtype)
    return EstimatorState(
        own_x=jnp.zeros((3, 2), dtype),
        own_p=jnp.broadcast_to(p0, (3, 2, 2)),
        rel_x=jnp.zeros((n_agents, 3, 2), dtype),
        rel_p=jnp.broadcast_to(p0, (n_agents, 3, 2, 2)),
        age_s=jnp.full((n_agents,), 1.0e6, dtype),
        accel=jnp.zeros((3,), dtype),
        started=jnp.asarray(False),
    )


def _predict(x, p, u, q, dt):
    """Constant-velocity prediction of ``(..., 2)`` states with input acceleration ``u (...)``."""
    f = jnp.asarray([[1.0, dt], [0.0, 1.0]], x.dtype)
    qm = q * jnp.asarray([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]], x.dtype)
    b = jnp.stack([0.5 * dt * dt * u, dt * u], axis=-1)
    x2 = jnp.einsum("ij,...j->...i", f, x) + b
    p2 = jnp.einsum("ij,...jk,lk->...il", f, p, f) + qm
    return x2, p2


def _correct(x, p, innov, r_std, seen):
    """Update with a full-state measurement (innovation ``(..., 2)``, stds ``(..., 2)``) where ``seen``."""
    s = p + jnp.eye(2, dtype=x.dtype) * (r_std * r_std)[..., None, :]
    det = s[..., 0, 0] * s[..., 1, 1] - s[..., 0, 1] * s[..., 1, 0]
    s_inv = jnp.stack(
        [jnp.stack([s[..., 1, 1], -s[..., 0, 1]], -1), jnp.stack([-s[..., 1, 0], s[..., 0, 0]], -1)], -2
    ) / det[..., None, None]
    k = p @ s_inv
    x2 = x + jnp.einsum("...ij,...j->...i", k, innov)
    p2 = p - k @ p
    p2 = 0.5 * (p2 + jnp.swapaxes(p2, -1, -2))
    m = seen[..., None]
    return jnp.where(m, x2, x), jnp.where(m[..., None], p2, p)


def update(g: dict, obs, ctx, st: EstimatorState, dt_s: float):
    """One step: predict with the last command, correct with ``obs``; ``(filtered obs, state)``."""
    dtype = obs.pose.dtype
    n = st.rel_x.shape[0]
    q = g["est_accel_psd"]
    # Own axes. Before the first step the state is set to the measurement.
    v_meas = rot(obs.pose[2]) @ obs.velocity[:2]
    z_own = jnp.stack([obs.pose, jnp.concatenate([v_meas, obs.velocity[2:]])], axis=-1)  # (3, 2)
    x_pred, p_pred = _predict(st.own_x, st.own_p, st.accel, q, dt_s)
    x_pred = jnp.where(st.started, x_pred, z_own)
    innov = z_own - x_pred
    innov = innov.at[2, 0].set(wrap(innov[2, 0]))
    r_own = jnp.stack(
        [
            jnp.stack([g["est_position_std_m"], g["est_velocity_std_m_s"]]),
            jnp.stack([g["est_position_std_m"], g["est_velocity_std_m_s"]]),
            jnp.stack([g["est_heading_std_rad"], g["est_yaw_rate_std_rad_s"]]),
        ]
    )
    own_x, own_p = _correct(x_pred, p_pred, innov, r_own, jnp.ones((3,), bool))
    own_x = own_x.at[2, 0].set(wrap(own_x[2, 0]))
    theta = own_x[2, 0]
    r_i = rot(theta)
    # Relative axes: gather each agent's detection from the slots.
    hit = obs.neighbour_mask[None, :] & (obs.neighbour_index[None, :] == jnp.arange(n)[:, None])  # (A, K)
    w = hit.astype(dtype)
    cnt = jnp.sum(w, axis=1)
    seen = cnt > 0
    wn = w / jnp.maximum(cnt, 1.0)[:, None]
    rho = wn @ obs.neighbour_position_m  # (A, 2) body
    nu = wn @ obs.neighbour_velocity_m_s
    # Mean of the (wrapped) headings: one slot per agent in practice.
    dpsi = wn @ obs.neighbour_heading_rad
    z_pos = jnp.stack([rho @ r_i.T, nu @ r_i.T], axis=-1)  # (A, 2 axes, [p, v])
    z_head = jnp.stack([dpsi, jnp.zeros_like(dpsi)], axis=-1)[:, None, :]
    z_rel = jnp.concatenate([z_pos, z_head], axis=1)  # (A, 3, 2)
    rx_pred, rp_pred = _predict(st.rel_x, st.rel_p, jnp.broadcast_to(-st.accel, (n, 3)), q, dt_s)
    fresh = seen & (st.age_s > g["coast_s"])  # (re)acquired: restart from the measurement
    rx_pred = jnp.where(fresh[:, None, None], z_rel, rx_pred)
    rp_pred = jnp.where(fresh[:, None, None, None], st.rel_p[:1] * 0 + jnp.eye(2, dtype=dtype), rp_pred)
    r_innov = z_rel - rx_pred
    r_innov = r_innov.at[:, 2, 0].set(wrap(r_innov[:, 2, 0]))
    r_rel = jnp.stack(
        [
            jnp.stack([g["est_neighbour_position_std_m"], g["est_neighbour_velocity_std_m_s"]]),
            jnp.stack([g["est_neighbour_position_std_m"], g["est_neighbour_velocity_std_m_s"]]),
            jnp.stack([g["est_neighbour_heading_std_rad"], jnp.asarray(_UNMEASURED, dtype)]),
        ]
    )
    rel_x, rel_p = _correct(rx_pred, rp_pred, r_innov, jnp.broadcast_to(r_rel, (n, 3, 2)), jnp.broadcast_to(seen[:, None], (n, 3)))
    rel_x = rel_x.at[:, 2, 0].set(wrap(rel_x[:, 2, 0]))
    age = jnp.where(seen, 0.0, st.age_s + dt_s)
    st2 = EstimatorState(own_x=own_x, own_p=own_p, rel_x=rel_x, rel_p=rel_p, age_s=age, accel=st.accel, started=jnp.asarray(True))
    idx = jnp.arange(n, dtype=jnp.int32)
    mask = (age <= g["coast_s"]) & (idx != ctx.index)
    filtered = Observation(
        neighbour_position_m=rel_x[:, :2, 0] @ r_i,
        neighbour_heading_rad=rel_x[:, 2, 0],
        neighbour_velocity_m_s=rel_x[:, :2, 1] @ r_i,
        neighbour_mask=mask,
        neighbour_index=jnp.where(mask, idx, -1),
        pose=jnp.stack([own_x[0, 0], own_x[1, 0], theta]),
        velocity=jnp.concatenate([own_x[:2, 1] @ r_i, own_x[2:, 1]]),
        pressure_bar=obs.pressure_bar,
        grounded=obs.grounded,
        lost=obs.lost,
    )
    return filtered, st2


def with_command(g: dict, st: EstimatorState, wrench) -> EstimatorState:
    """Remember the issued body wrench as inertial accelerations (the next prediction's input)."""
    theta = st.own_x[2, 0]
    a_xy = rot(theta) @ wrench[:2] / g["mass_kg"]
    return st.replace(accel=jnp.concatenate([a_xy, wrench[2:] / g["inertia_kg_m2"]]))


def by_agent(obs, n_agents: int, index):
    """The raw observation with one slot per agent (slot ``j`` holds agent ``j``), like the filtered one."""
    hit = obs.neighbour_mask[None, :] & (obs.neighbour_index[None, :] == jnp.arange(n_agents)[:, None])  # (A, K)
    w = hit.astype(obs.pose.dtype)
    cnt = jnp.sum(w, axis=1)
    wn = w / jnp.maximum(cnt, 1.0)[:, None]
    idx = jnp.arange(n_agents, dtype=jnp.int32)
    mask = (cnt > 0) & (idx != index)
    return obs.replace(
        neighbour_position_m=wn @ obs.neighbour_position_m,
        neighbour_heading_rad=wn @ obs.neighbour_heading_rad,
        neighbour_velocity_m_s=wn @ obs.neighbour_velocity_m_s,
        neighbour_mask=mask,
        neighbour_index=jnp.where(mask, idx, -1),
    )


def observe(g: dict, obs, ctx, st: EstimatorState, dt_s: float):
    """``(observation to act on, state)``: the filtered one if ``estimator = 1``, else the raw one
    (one slot per agent either way); the filter runs in both cases."""
    filtered, st2 = update(g, obs, ctx, st, dt_s)
    raw = by_agent(obs, st.rel_x.shape[0], ctx.index)
    return where_tree(g["estimator"] > 0.5, filtered, raw), st2


def stateful(core, extra_init=None):
    """``(init, step, act)`` of a wrench controller ``core(gains, obs, ctx, extra, est) -> (wrench, extra)``
    flown on :func:`observe`'s observation; ``extra`` is the controller's own state
    (``extra_init(n_agents, dtype)``, default a ``(3,)`` integrator)."""

    def init(g, n_agents, dtype):
        extra = jnp.zeros((3,), dtype) if extra_init is None else extra_init(n_agents, dtype)
        return {"est": init_state(n_agents, dtype), "extra": extra}

    def step(g, obs, ctx, s):
        o, est = observe(g, obs, ctx, s["est"], g["control_dt_s"])
        wrench, extra = core(g, o, ctx, s["extra"], est)
        return wrench, {"est": with_command(g, est, wrench), "extra": extra}

    def act(g, obs, ctx):
        n = ctx.formation_offset_m.shape[0]
        return step(g, obs, ctx, init(g, n, obs.pose.dtype))[0]

    return init, step, act
