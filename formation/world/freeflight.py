"""The free-flight test of a control step: a conservative bound on how far
each slider can move within the step, and from it whether the step certainly
needs no contact, edge or weld work.

Promises:

* :func:`reach_bound_m` bounds each slider's displacement over one control
  step (``tests/world/test_world_free_flight.py`` checks it against flights at
  full thrust).
* :func:`pattern_force_bound_n` bounds it as tightly as the largest
  substep's force, from the PWM pattern's structure (a control step without
  command delay), without the per-substep sums
  (``tests/world/test_world_free_flight.py`` checks it against them).
* :func:`free_flight` is True only when every substep's contact gate would be
  closed and every edge clamp the identity, so that :func:`formation.world.step`
  may run its substeps without them and get the same result bit for bit; a
  NaN anywhere gives False. One environment; ``vmap`` it.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from formation import pwm
from formation.world.contact import REACH_MARGIN, pair_dist2
from formation.world.params import WorldParams
from formation.world.state import WorldState


#: Slack of :func:`free_flight`'s displacement bound: relative, and absolute
#: in m. DESIGN: far above float32's rounding of the bound and of a carried
#: coordinate (1.2e-7 relative; 4e-6 m at 32 m), far below any gap it guards.
FREE_FLIGHT_SLACK = 1e-3
FREE_FLIGHT_SLACK_M = 1e-4


def force_bound_n(is_open, coef) -> jnp.ndarray:
    """``(A,)`` bound on each slider's full-supply body force over a control
    step, N: ``|F_s| = |sum_n open_sn c_n| <= sum_n (max_s open_sn) |c_n|``
    for the valve pattern ``is_open`` ``(S, A, N)`` and the valves' body
    wrenches ``coef`` ``(A, 3, N)`` (``formation.slider.drive_weights``).
    Looser than the largest substep's force when valves open at different
    substeps, and needs no per-substep sums."""
    ever = jnp.max(is_open.astype(coef.dtype), axis=0)  # (A, N)
    return jnp.sum(ever * jnp.sqrt(coef[:, 0] * coef[:, 0] + coef[:, 1] * coef[:, 1]), axis=-1)


def pattern_force_bound_n(magnitude_n, thrusters, coef, timing) -> jnp.ndarray:
    """``(A,)`` bound on each slider's full-supply body force over a control
    step without command delay, N, as tight as the largest substep's
    ``|sum_n open_sn c_n|`` but from the pattern's structure, without the
    ``(S, A, N)`` pattern or its per-substep sums.

    PWM (``formation.pwm``): in every period valve ``n`` is open for its
    first ``on_n`` substeps, so the open sets are nested, ``{n : on_n >=
    on_m}`` for the valves ``m`` with ``on_m > 0``: ``N`` sums of ``N``
    terms. Average actuation: one set, every valve at its duty. A valve that
    is stuck (open or closed, begun or not) may be open or shut in any
    substep: it is left out of the sums and its ``|c_n|`` added, so the bound
    holds for every subset of stuck valves. ``coef`` ``(A, 3, N)`` as in
    :func:`force_bound_n`; ``magnitude_n`` ``(A, N)`` the command.
    """
    stuck = thrusters.stuck_open | thrusters.stuck_closed  # (A, N)
    cx, cy = coef[:, 0], coef[:, 1]
    stuck_n = jnp.sum(jnp.where(stuck, jnp.sqrt(cx * cx + cy * cy), 0.0), axis=-1)
    if timing.actuation == "average":
        w = jnp.where(stuck, 0.0, pwm.duty(magnitude_n, thrusters.max_thrust_n)).astype(coef.dtype)
        fx, fy = jnp.sum(w * cx, axis=-1), jnp.sum(w * cy, axis=-1)
        return jnp.sqrt(fx * fx + fy * fy) + stuck_n
    on = pwm.on_substeps(magnitude_n, thrusters.max_thrust_n, timing)  # (A, N)
    # The sums' operands reach them through a barrier, computed once: fused
    # into them, XLA CPU re-evaluated the deviates' inverse error function
    # (16 evaluations per deviate, about 8 % of a docking sweep's flights;
    # docs/performance.md, "The world step") and the duty's rounding in
    # each of the N x N terms.
    free_on = jnp.where(stuck, -1, on)  # a stuck valve is in no set
    on, free_on, cx, cy = jax.lax.optimization_barrier((on, free_on, cx, cy))
    # (A, M, N): valve n is open whenever valve m is (the set at threshold m).
    # Its force as selects summed valve by valve, elementwise: as one
    # (A, M, N) product XLA CPU called a matrix library for 16,384 products
    # of 8 x 8, 5 % of a 4,096 x 4 world step. Where the bound lands only
    # picks the loop, and both loops give the same bits there
    # (formation.world.substeps).
    inside = free_on[:, None, :] >= on[:, :, None]
    n = on.shape[-1]

    def set_sums(c):  # (A, M): the component c (A, N) summed over each set
        total = jnp.where(inside[..., 0], c[:, None, 0], 0.0)
        for k in range(1, n):
            total = total + jnp.where(inside[..., k], c[:, None, k], 0.0)
        return total

    fx, fy = set_sums(cx), set_sums(cy)
    force = jnp.where(on > 0, jnp.sqrt(fx * fx + fy * fy), 0.0)  # (A, M)
    largest = force[:, 0]
    for m in range(1, n):
        largest = jnp.maximum(largest, force[:, m])
    return largest + stuck_n


def reach_bound_m(params: WorldParams, state: WorldState, force_n, body) -> jnp.ndarray:
    """``(A,)`` bound on how far each slider's centre moves in one control step, m.

    RK4 changes a velocity by ``dt`` times a weighted mean of its four stage
    accelerations, each at most ``a_max = F / m + |g|`` (``force_n`` = ``F``,
    a bound on the step's full-supply body forces, :func:`force_bound_n` or
    :func:`pattern_force_bound_n`;
    ``supply <= 1``; and the tilt), and moves the centre by ``dt`` times a
    weighted mean of stage velocities; summed over the ``S`` substeps of
    ``T = S dt`` the displacement is at most ``|v0| T + a_max T^2 / 2``,
    which the contacts, edges and a grounded slider's stop only ever reduce
    when they do not act. With :data:`FREE_FLIGHT_SLACK` and
    :data:`FREE_FLIGHT_SLACK_M` on top.
    """
    timing = params.slider.timing
    t = timing.substeps_per_control * timing.substep_dt_s
    s6 = state.sliders.state
    speed = jnp.sqrt(s6[:, 3] * s6[:, 3] + s6[:, 4] * s6[:, 4])  # body or inertial: one norm
    accel = force_n * body.inv_mass + jnp.sqrt(body.gx * body.gx + body.gy * body.gy)
    return (speed * t + 0.5 * accel * (t * t)) * (1.0 + FREE_FLIGHT_SLACK) + FREE_FLIGHT_SLACK_M


def free_flight(params: WorldParams, state: WorldState, force_n, body) -> jnp.ndarray:
    """Whether one control step from ``state`` certainly needs no contact,
    edge or weld work (scalar bool, one environment).

    True when no slider is latched, touching another or an edge, and, with
    each slider's displacement bounded by :func:`reach_bound_m` (``force_n``:
    :func:`force_bound_n`), no active
    pair can come within the contact gate's reach (the radii plus
    ``REACH_MARGIN``) and no active slider's rim (bumper; centre for drop
    edges) can reach an edge. Then every substep's contact gate is closed and
    every edge clamp is the identity, so the substeps without them give the
    same result bit for bit. A NaN anywhere gives False.
    """
    a = params.n_agents
    radius = params.slider.platform.radius_m
    active = ~state.lost
    s6 = state.sliders.state
    x, y = s6[:, 0], s6[:, 1]
    d = reach_bound_m(params, state, force_n, body)
    size = params.table.size_m
    rim = radius if params.edge_mode == "bumper" else jnp.zeros_like(radius)
    room = jnp.minimum(jnp.minimum(x - rim, size[0] - rim - x), jnp.minimum(y - rim, size[1] - rim - y))
    free = jnp.all((room > d) | ~active) & ~jnp.any(state.edge_touching)
    if a > 1:
        gap = jnp.sqrt(pair_dist2(x, y)) - (radius[:, None] + radius[None, :]) * (1.0 + REACH_MARGIN)
        pair = active[:, None] & active[None, :] & ~np.eye(a, dtype=bool)
        free = free & jnp.all((gap > d[:, None] + d[None, :]) | ~pair)
        free = free & ~jnp.any(state.touching) & jnp.all(state.latch_root < 0)
    return free
