"""Table edges and slider-slider contacts, resolved between substeps.

Promises (one environment of ``A`` discs; positions and velocities in the
inertial table frame):

* Bumper edges: a disc that reaches past an edge while moving outward has its
  normal velocity reversed and scaled by the edge restitution, and every disc
  is projected back inside ``[r, L - r]`` on each axis. Position clamping makes
  this hold at any speed: no slider ends a substep outside the table.
* Drop edges: a slider whose *centre* crosses an edge is lost: it stops on the
  edge line (centre clamped to ``[0, L]``), with zero velocity, and takes no
  further part in contacts or sensing.
* Disc contacts: frictionless impulses along the line of centres with
  restitution ``e`` between every approaching overlapping pair (all pairs,
  vectorised; ``A`` is small), and a positional correction that removes the
  overlap, shared in inverse proportion to mass. Impulses are equal and
  opposite, so linear momentum is conserved to rounding; with ``e = 1`` a
  two-body bounce conserves kinetic energy. Several simultaneous contacts are
  resolved by a fixed number of Jacobi passes (every pair from the same state,
  corrections summed); a chain of simultaneous contacts (Newton's cradle) is
  therefore only approximate.
* Grounded sliders are immovable (inverse mass 0): they rest on the table and
  friction holds them; a moving slider bounces off them as off a wall, and the
  table absorbs the momentum.

Tunnelling needs a relative displacement of more than ``r_i + r_j`` (0.35 m for
two paper sliders) in one 10 ms substep, i.e. 35 m/s; it is not handled.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def bumper_edges(position_m, velocity_m_s, radius_m, size_m, restitution, active):
    """Reflect and clamp discs at the edges of ``[0, size_m[0]] x [0, size_m[1]]``.

    Args:
        position_m: ``(A, 2)`` centres, m.
        velocity_m_s: ``(A, 2)`` inertial velocities, m/s.
        radius_m: ``(A,)`` disc radii, m.
        size_m: ``(2,)`` table size, m.
        restitution: edge coefficient of restitution.
        active: ``(A,)`` bool; inactive (lost) discs are left as they are.

    Returns:
        ``(position_m, velocity_m_s, hit)`` with ``hit`` ``(A,)`` bool: an
        outward-moving disc was reflected.
    """
    px, py, vx, vy, hit = bumper_edges_xy(
        position_m[:, 0], position_m[:, 1], velocity_m_s[:, 0], velocity_m_s[:, 1], radius_m, size_m, restitution, active
    )
    return jnp.stack([px, py], axis=-1), jnp.stack([vx, vy], axis=-1), hit


def bumper_edges_xy(px, py, vx, vy, radius_m, size_m, restitution, active):
    """:func:`bumper_edges` on separate ``(A,)`` components (what the world's
    substep uses: no stacking). Returns ``(px, py, vx, vy, hit)``."""

    def axis(p, v, hi):
        out = (((p < radius_m) & (v < 0)) | ((p > hi) & (v > 0))) & active
        v = jnp.where(out, -restitution * v, v)
        p = jnp.where(active, jnp.clip(p, radius_m, hi), p)
        return p, v, out

    px, vx, out_x = axis(px, vx, size_m[0] - radius_m)
    py, vy, out_y = axis(py, vy, size_m[1] - radius_m)
    return px, py, vx, vy, out_x | out_y


def drop_edges(position_m, velocity_m_s, size_m, active):
    """Lose the discs whose centre has left the table.

    Args:
        position_m: ``(A, 2)`` centres, m.
        velocity_m_s: ``(A, 2)`` inertial velocities, m/s.
        size_m: ``(2,)`` table size, m.
        active: ``(A,)`` bool, not lost yet.

    Returns:
        ``(position_m, velocity_m_s, newly_lost)``: the newly lost stop on the
        edge line with zero velocity.
    """
    px, py, vx, vy, outside = drop_edges_xy(
        position_m[:, 0], position_m[:, 1], velocity_m_s[:, 0], velocity_m_s[:, 1], size_m, active
    )
    return jnp.stack([px, py], axis=-1), jnp.stack([vx, vy], axis=-1), outside


def drop_edges_xy(px, py, vx, vy, size_m, active):
    """:func:`drop_edges` on separate ``(A,)`` components. Returns
    ``(px, py, vx, vy, newly_lost)``."""
    outside = ((px < 0) | (px > size_m[0]) | (py < 0) | (py > size_m[1])) & active
    px = jnp.where(outside, jnp.clip(px, 0.0, size_m[0]), px)
    py = jnp.where(outside, jnp.clip(py, 0.0, size_m[1]), py)
    vx = jnp.where(outside, 0.0, vx)
    vy = jnp.where(outside, 0.0, vy)
    return px, py, vx, vy, outside


def disc_contacts(position_m, velocity_m_s, radius_m, inverse_mass_per_kg, restitution, active):
    """One Jacobi pass of impulses and overlap removal over all pairs.

    Args:
        position_m: ``(A, 2)`` centres, m.
        velocity_m_s: ``(A, 2)`` inertial velocities, m/s.
        radius_m: ``(A,)`` radii, m.
        inverse_mass_per_kg: ``(A,)`` ``1/m``; 0 makes a disc immovable (grounded).
        restitution: slider-slider coefficient of restitution.
        active: ``(A,)`` bool; inactive discs neither push nor are pushed.

    Returns:
        ``(position_m, velocity_m_s, impulse)`` with ``impulse`` ``(A, A)`` bool,
        symmetric: the pair exchanged an impulse in this pass.
    """
    px, py, vx, vy, hit = disc_contacts_xy(
        position_m[:, 0],
        position_m[:, 1],
        velocity_m_s[:, 0],
        velocity_m_s[:, 1],
        radius_m,
        inverse_mass_per_kg,
        restitution,
        active,
    )
    return jnp.stack([px, py], axis=-1), jnp.stack([vx, vy], axis=-1), hit


def disc_contacts_xy(px, py, vx, vy, radius_m, inverse_mass_per_kg, restitution, active, group=None):
    """:func:`disc_contacts` on separate ``(A,)`` components (what the world's
    substep uses: no stacking). Returns ``(px, py, vx, vy, impulse)``.
    ``group``: optional ``(A,)`` int, latch groups (``formation.world.latch``):
    discs of one group never touch."""
    a = px.shape[0]
    # Separate x and y (A, A) arrays and one plain sum per component: measured
    # fastest on CPU (no reductions over a size-2 axis, no stacking).
    dx = px[None, :] - px[:, None]  # [i, j] = p_j - p_i
    dy = py[None, :] - py[:, None]
    dist2 = dx * dx + dy * dy
    idx = jnp.arange(a)
    # Coincident centres: separate along +X for i < j (antisymmetric, so the
    # pair still gets equal and opposite corrections).
    fallback = jnp.sign(idx[None, :] - idx[:, None]).astype(px.dtype)
    safe = dist2 > 1e-18
    inv = jax.lax.rsqrt(jnp.where(safe, dist2, 1.0))  # 1 / distance
    dist = dist2 * inv
    nx = jnp.where(safe, dx * inv, fallback)
    ny = jnp.where(safe, dy * inv, 0.0)
    pair = active[:, None] & active[None, :] & (idx[:, None] != idx[None, :])
    if group is not None:
        pair = pair & (group[:, None] != group[None, :])
    overlap = radius_m[:, None] + radius_m[None, :] - dist
    w = inverse_mass_per_kg
    wsum = w[:, None] + w[None, :]
    touching = pair & (overlap > 0) & (wsum > 0)
    vn = (vx[None, :] - vx[:, None]) * nx + (vy[None, :] - vy[:, None]) * ny  # < 0: approaching
    hit = touching & (vn < 0)
    wsafe = jnp.where(touching, wsum, 1.0)
    # Impulse magnitude J on j along n (and -J on i): restitution law along n.
    j_mag = jnp.where(hit, -(1.0 + restitution) * vn / wsafe, 0.0)
    # Overlap share: i moves back by overlap * w_i / (w_i + w_j).
    s_mag = jnp.where(touching, overlap / wsafe, 0.0)
    vx = vx - w * jnp.sum(j_mag * nx, axis=1)
    vy = vy - w * jnp.sum(j_mag * ny, axis=1)
    px = px - w * jnp.sum(s_mag * nx, axis=1)
    py = py - w * jnp.sum(s_mag * ny, axis=1)
    return px, py, vx, vy, hit


#: Relative margin of the cheap reach test over the exact overlap test, so
#: that rounding never lets a touching pair through untested.
REACH_MARGIN = 1e-4


def any_overlap(px, py, radius_m, active):
    """Whether any two active discs overlap (the cheap test before the impulses).

    Conservative by ``REACH_MARGIN``: False guarantees that
    :func:`disc_contacts_xy` would change nothing (no pair touching).

    Args:
        px, py: ``(A,)`` centres, m.
        radius_m: ``(A,)`` radii, m.
        active: ``(A,)`` bool.

    Returns:
        Scalar bool.
    """
    a = px.shape[0]
    dx = px[None, :] - px[:, None]
    dy = py[None, :] - py[:, None]
    reach = (radius_m[:, None] + radius_m[None, :]) * (1.0 + REACH_MARGIN)
    upper = np.triu(np.ones((a, a), bool), 1)  # each pair once
    near = (dx * dx + dy * dy < reach * reach) & upper & active[:, None] & active[None, :]
    return jnp.any(near)


# ---------------------------------------------------------------- contact events

#: A touch ends once the pair's gap (centre distance minus radii, measured
#: before the solver each substep) exceeds this, m; it begins only with an
#: overlap. The hysteresis keeps a pair resting in contact (gap 0 to rounding
#: after the solver) from flickering into a stream of events. DESIGN
#: assumption (docs/world.md): 1 mm, what a 0.05 m/s docking approach
#: closes in two 10 ms substeps, and a fifth of the own-position sensing
#: noise (5 mm), so no controller resolves it.
CONTACT_RELEASE_M = 1e-3


def pair_dist2(px, py):
    """``(A, A)`` squared centre distances of ``(A,)`` centres, m^2."""
    dx = px[None, :] - px[:, None]
    dy = py[None, :] - py[:, None]
    return dx * dx + dy * dy


def separation_m(px, py, radius_m):
    """``(A, A)`` centre distance minus radii, m (``inf`` on the diagonal)."""
    a = px.shape[0]
    gap = jnp.sqrt(pair_dist2(px, py)) - radius_m[:, None] - radius_m[None, :]
    return jnp.where(np.eye(a, dtype=bool), jnp.inf, gap)


def touches(px, py, vx, vy, radius_m, pair_ok, touching, release_m=CONTACT_RELEASE_M):
    """Which pairs touch now, which touches began, and how fast they came in.

    Evaluated on the positions and velocities *before* the solver's impulses
    (after the flight substep): a touch begins when a pair that was not
    touching overlaps; it goes on while the gap stays within ``release_m``.

    Args:
        px, py, vx, vy: ``(A,)`` inertial centres (m) and velocities (m/s).
        radius_m: ``(A,)`` radii, m.
        pair_ok: ``(A, A)`` bool, pairs that may touch (both active, not the
            same disc).
        touching: ``(A, A)`` bool, touching at the end of the last substep.
        release_m: the hysteresis, m.

    Returns:
        ``(touching, began, approach_m_s)``: ``(A, A)`` bool, ``(A, A)`` bool,
        and the ``(A, A)`` normal approach speed (``>= 0``), m/s.
    """
    dx = px[None, :] - px[:, None]
    dy = py[None, :] - py[:, None]
    dist2 = dx * dx + dy * dy
    safe = dist2 > 1e-18
    inv = jax.lax.rsqrt(jnp.where(safe, dist2, 1.0))
    gap = dist2 * inv - radius_m[:, None] - radius_m[None, :]
    now = pair_ok & ((gap < 0) | (touching & (gap <= release_m)))
    vn = ((vx[None, :] - vx[:, None]) * dx + (vy[None, :] - vy[:, None]) * dy) * jnp.where(safe, inv, 0.0)
    return now, now & ~touching, jnp.maximum(-vn, 0.0)


def edge_touches(px, py, radius_m, size_m, active, touching, release_m=CONTACT_RELEASE_M):
    """Bumper touches, before the edge clamp: ``(touching, began)``, each ``(A,)``
    bool. A touch begins when a disc reaches past an edge (rim beyond it) and
    goes on while its rim stays within ``release_m`` of one."""

    def gap(p, hi):  # distance of the rim inside the nearest edge along an axis
        return jnp.minimum(p - radius_m, hi - radius_m - p)

    g = jnp.minimum(gap(px, size_m[0]), gap(py, size_m[1]))
    now = active & ((g < 0) | (touching & (g <= release_m)))
    return now, now & ~touching
