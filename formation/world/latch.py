"""Docking latches: welded sliders fly on as one rigid body.

Promises (one environment of ``A`` sliders; ``docs/world.md``):

* A *group* is a root slider and the sliders latched to it
  (``WorldState.latch_root``: the root's index, ``-1`` for a root or a free
  slider), each at a fixed pose in the root's body frame
  (``WorldState.latch_offset``, ``[x, y, dtheta, cos dtheta, sin dtheta]``).
* :func:`weld` is the weld constraint, solved each substep after the flight
  substep by a momentum-conserving projection: the group's mass ``M``,
  centre of mass ``c`` and, about ``c``, its moment of inertia ``I_g =
  sum(I_k + m_k |o_k - o_bar|^2)`` and angular momentum ``L = sum(I_k w_k +
  m_k (p_k - c) x v_k)`` give the common rigid motion ``V = P / M``,
  ``W = L / I_g``; every member's pose is re-derived from the root's heading
  and its offset about the unchanged ``c``, and its velocity set to
  ``V + W x (p_k - c)``, ``r_k = W``. Linear and angular momentum are
  conserved to rounding; the kinetic energy lost is the latch's (a perfectly
  inelastic capture). A group with a grounded member stands still (the
  table's friction holds it); a member lost over a drop edge, or every member
  of a group whose root is lost, flies free.
* Members of one group exchange no contact impulses and never touch
  (:func:`group_of` feeds the contact solver's pair mask).
* :func:`capture` latches a chaser to a target (and the target's group) and
  removes the capture's touch from the contact-event counts.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def group_of(latch_root):
    """``(A,)`` int32 group id of every slider: its root, or itself."""
    return jnp.where(latch_root >= 0, latch_root, jnp.arange(latch_root.shape[0])).astype(jnp.int32)


def members(latch_root, active):
    """``(A,)`` bool, sliders the weld moves: latched (or the root of a
    latched one), active, with an active root."""
    a = latch_root.shape[0]
    group = group_of(latch_root)
    is_root = jnp.zeros((a,), bool).at[jnp.where(latch_root >= 0, latch_root, a)].set(True, mode="drop")
    return ((latch_root >= 0) | is_root) & active & active[group]


def _seg(v, group, a):
    return jax.ops.segment_sum(v, group, num_segments=a)


def weld(kin, latch_root, offset, mass_kg, inertia_kg_m2, grounded, active):
    """Project the sliders' :class:`~formation.slider.Kinematics` ``(A,)`` onto
    their groups' rigid motion (module docstring). Sliders outside any group
    are returned bit for bit."""
    a = latch_root.shape[0]
    group = group_of(latch_root)
    inside = members(latch_root, active)
    m = jnp.where(inside, mass_kg, 0.0)
    big_m = _seg(m, group, a)[group]
    safe_m = jnp.where(big_m > 0, big_m, 1.0)
    px, py = kin.x + kin.x_lo, kin.y + kin.y_lo
    cx = _seg(m * px, group, a)[group] / safe_m
    cy = _seg(m * py, group, a)[group] / safe_m
    vx = _seg(m * kin.vx, group, a)[group] / safe_m
    vy = _seg(m * kin.vy, group, a)[group] / safe_m
    ox, oy, dth, oc, os_ = offset[:, 0], offset[:, 1], offset[:, 2], offset[:, 3], offset[:, 4]
    ox = jnp.where(latch_root >= 0, ox, 0.0)  # a root sits at its own origin
    oy = jnp.where(latch_root >= 0, oy, 0.0)
    obx = _seg(m * ox, group, a)[group] / safe_m
    oby = _seg(m * oy, group, a)[group] / safe_m
    inertia = jnp.where(inside, inertia_kg_m2, 0.0)
    i_g = _seg(inertia + m * ((ox - obx) ** 2 + (oy - oby) ** 2), group, a)[group]
    ang = inertia * kin.r + m * ((px - cx) * kin.vy - (py - cy) * kin.vx)
    w = _seg(ang, group, a)[group] / jnp.where(i_g > 0, i_g, 1.0)
    held = _seg(jnp.where(inside & grounded, 1.0, 0.0), group, a)[group] > 0
    vx, vy, w = (jnp.where(held, 0.0, v) for v in (vx, vy, w))
    # Poses from the root's heading and the fixed offsets, about the same c.
    rc, rs = kin.cos[group], kin.sin[group]
    dx, dy = ox - obx, oy - oby
    rx, ry = rc * dx - rs * dy, rs * dx + rc * dy
    is_member = latch_root >= 0
    cos = jnp.where(is_member, rc * oc - rs * os_, kin.cos)
    sin = jnp.where(is_member, rs * oc + rc * os_, kin.sin)
    welded = kin.replace(
        x=cx + rx,
        y=cy + ry,
        x_lo=jnp.zeros_like(kin.x_lo),
        y_lo=jnp.zeros_like(kin.y_lo),
        theta=jnp.where(is_member, kin.theta[group] + dth, kin.theta),
        theta_lo=jnp.where(is_member, kin.theta_lo[group], kin.theta_lo),
        vx=vx - w * ry,
        vy=vy + w * rx,
        r=w,
        cos=cos,
        sin=sin,
    )
    return jax.tree.map(lambda n, o: jnp.where(inside, n, o), welded, kin)


def capture(ws, events, chaser: int, target: int, latch: bool):
    """The world after a successful dock of ``chaser`` onto ``target``.

    The capture's touch (begun in this step, or still going on) is not a
    contact event: it is taken off the pair's and both agents' counts. With
    ``latch``, the chaser's whole group joins the target's, each member at its
    present pose relative to the target's root, and the pair stops touching.

    Args:
        ws: the ``WorldState`` after the step.
        events: the step's ``StepEvents``.
        chaser, target: agent indices (static).
        latch: weld the pair (static).
    """
    i, j = chaser, target
    touched = (events.pair_contact_events[i, j] > 0) | ws.touching[i, j]
    forgive = (touched & (ws.pair_contact_events[i, j] > 0)).astype(jnp.int32)
    pair = ws.pair_contact_events.at[i, j].add(-forgive).at[j, i].add(-forgive)
    count = ws.contact_event_count.at[i].add(-forgive).at[j].add(-forgive)
    ws = ws.replace(pair_contact_events=pair, contact_event_count=count)
    if not latch:
        return ws
    root = ws.latch_root
    group = group_of(root)
    new_root = group[j]
    moving = (group == group[i]) | (group == new_root)  # both groups, re-rooted at new_root
    s = ws.sliders.state
    theta_r = s[new_root, 2]
    c, sn = jnp.cos(theta_r), jnp.sin(theta_r)
    dx, dy = s[:, 0] - s[new_root, 0], s[:, 1] - s[new_root, 1]
    dth = s[:, 2] - theta_r
    offset = jnp.stack([c * dx + sn * dy, -sn * dx + c * dy, dth, jnp.cos(dth), jnp.sin(dth)], axis=-1)
    idx = jnp.arange(root.shape[0])
    root = jnp.where(moving, jnp.where(idx == new_root, -1, new_root), root).astype(jnp.int32)
    offset = jnp.where(moving[:, None], offset, ws.latch_offset)
    same = group_of(root)
    touching = ws.touching & (same[:, None] != same[None, :])
    return ws.replace(latch_root=root, latch_offset=offset.astype(ws.latch_offset.dtype), touching=touching)
