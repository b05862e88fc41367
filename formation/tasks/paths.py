"""Reference paths: a sequence of straight legs and circular arcs, flown from a
start pose with a smooth time law, holding the last point when done
(``docs/scenarios.md``, "Leader paths").

Promises:

* :func:`parse_path` validates a phase's ``[[phases.path]]`` array of tables
  (each segment a line ``to_m`` or an arc ``arc_deg`` + ``radius_m``, timed by
  ``duration_s`` or a mean ``speed_m_s``) into a frozen, hashable
  :class:`Path`, or raises :class:`~formation.errors.ScenarioError` naming the
  file, the field and the value.
* :func:`evaluate` gives, at phase time ``t``, the path's position, velocity
  and acceleration (inertial, m, m/s, m/s^2) and its heading, rate and angular
  acceleration, from a start pose ``(x, y, theta)`` that may be traced (the
  leader's pose when the phase starts). Each segment runs a minimum-jerk time
  law ``s(u) = 10u^3 - 15u^4 + 6u^5`` (``u = t / T`` of the segment), so the
  reference is twice continuously differentiable: it comes to rest at every
  waypoint (velocity and acceleration 0 there) and, after the last segment,
  holds the last point at rest. Position, velocity and acceleration are
  consistent (each the derivative of the one before).
* Geometry: a line goes from where the path is to ``to_m`` (table
  coordinates); an arc continues tangentially from the current direction of
  travel (the last line's direction; at the start, the start heading),
  turning left for ``arc_deg > 0``. With ``heading = "along"`` the heading
  turns with the direction of travel on arcs (lines keep it); with
  ``"fixed"`` (the default) it stays the start heading.

Jittable and ``vmap``-able; only the static segment list is branched on.
"""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp

from formation.errors import Where, array, check_table, number

SEGMENT_FIELDS = ("to_m", "arc_deg", "radius_m", "duration_s", "speed_m_s")
HEADING_MODES = ("fixed", "along")
#: Peak / mean speed of the minimum-jerk law (``s'(1/2) = 15/8``).
PEAK_TO_MEAN_SPEED = 15.0 / 8.0


@dataclasses.dataclass(frozen=True)
class Segment:
    """One leg: ``kind`` ``"line"`` (to ``to_m``) or ``"arc"`` (``arc_rad``
    signed, left positive, radius ``radius_m``); timed by ``duration_s`` or by
    the mean ``speed_m_s`` (the other is None)."""

    kind: str
    to_m: tuple[float, float] | None
    arc_rad: float
    radius_m: float
    duration_s: float | None
    speed_m_s: float | None


@dataclasses.dataclass(frozen=True)
class Path:
    segments: tuple[Segment, ...]
    heading: str  # "fixed" or "along"


def parse_path(w: Where, raw, heading: str, table_size_m) -> Path:
    """The ``path`` array of tables of a phase (``heading``: the phase's
    ``path_heading``, already one of :data:`HEADING_MODES`)."""
    array(w, raw, min_length=1)
    segs = []
    for k, seg in enumerate(raw):
        ws = w.index(k)
        check_table(ws, seg, SEGMENT_FIELDS)
        if ("to_m" in seg) == ("arc_deg" in seg):
            ws.fail(seg, "a segment is a line (to_m) or an arc (arc_deg and radius_m), exactly one")
        if ("duration_s" in seg) == ("speed_m_s" in seg):
            ws.fail(seg, "give exactly one of duration_s and speed_m_s (mean speed)")
        dur = number(ws.key("duration_s"), seg["duration_s"], lo=0.0, lo_open=True) if "duration_s" in seg else None
        speed = number(ws.key("speed_m_s"), seg["speed_m_s"], lo=0.0, hi=2.0, lo_open=True) if "speed_m_s" in seg else None
        if "to_m" in seg:
            if "radius_m" in seg:
                ws.key("radius_m").fail(seg["radius_m"], "only for an arc (arc_deg)")
            wt = ws.key("to_m")
            array(wt, seg["to_m"], length=2)
            to = tuple(number(wt.index(i), seg["to_m"][i], lo=0.0, hi=table_size_m[i]) for i in range(2))
            segs.append(Segment("line", to, 0.0, 0.0, dur, speed))  # type: ignore[arg-type]
        else:
            if "radius_m" not in seg:
                ws.key("radius_m").missing()
            arc = number(ws.key("arc_deg"), seg["arc_deg"], lo=-3600.0, hi=3600.0)
            if arc == 0.0:
                ws.key("arc_deg").fail(arc, "must not be 0 (use a line)")
            radius = number(ws.key("radius_m"), seg["radius_m"], lo=0.0, hi=max(table_size_m), lo_open=True)
            segs.append(Segment("arc", None, math.radians(arc), radius, dur, speed))
    return Path(tuple(segs), heading)


def _law(u):
    """Minimum-jerk ``s(u)``, ``s'(u)``, ``s''(u)`` on ``[0, 1]`` (clipped outside)."""
    u = jnp.clip(u, 0.0, 1.0)
    s = u**3 * (10.0 - 15.0 * u + 6.0 * u**2)
    ds = 30.0 * u**2 * (1.0 - u) ** 2
    dds = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u)
    return s, ds, dds


def _perp(v):
    return jnp.stack([-v[..., 1], v[..., 0]], axis=-1)


def _rot(a, v):
    c, s = jnp.cos(a), jnp.sin(a)
    return jnp.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def total_duration(path: Path, start_pose) -> jnp.ndarray:
    """Time the whole path takes from ``start_pose``, s."""
    return _plan(path, jnp.asarray(start_pose))[-1]["t1"]


def _plan(path: Path, start_pose):
    """Per segment: its start point, direction, heading, duration and times."""
    dtype = start_pose.dtype
    p = start_pose[:2]
    direction = start_pose[2]
    heading = start_pose[2]
    t = jnp.zeros((), dtype)
    out = []
    for seg in path.segments:
        item = {"p0": p, "heading0": heading, "t0": t}
        if seg.kind == "line":
            to = jnp.asarray(seg.to_m, dtype)
            delta = to - p
            length = jnp.sqrt(jnp.sum(delta**2))
            # A line of zero length keeps the direction (and takes its duration).
            direction = jnp.where(length > 0, jnp.arctan2(delta[1], delta[0]), direction)
            item.update(delta=delta, length=length, turn=jnp.zeros((), dtype))
            p = to
        else:
            side = 1.0 if seg.arc_rad > 0 else -1.0
            centre = p + side * seg.radius_m * jnp.stack([-jnp.sin(direction), jnp.cos(direction)])
            r0 = p - centre
            item.update(centre=centre, r0=r0, length=jnp.asarray(seg.radius_m * abs(seg.arc_rad), dtype))
            p = centre + _rot(seg.arc_rad, r0)
            direction = direction + seg.arc_rad
            item["turn"] = jnp.asarray(seg.arc_rad if path.heading == "along" else 0.0, dtype)
            heading = heading + item["turn"]
        dur = jnp.asarray(seg.duration_s, dtype) if seg.duration_s is not None else item["length"] / seg.speed_m_s
        item["T"] = jnp.maximum(dur, 1e-9)
        t = t + item["T"]
        item["t1"] = t
        out.append(item)
    return out


def evaluate(path: Path, start_pose, t):
    """The path at phase time ``t`` from ``start_pose`` ``(3,)``.

    Returns:
        ``(position (2,), velocity (2,), accel (2,), heading, rate, angular_accel)``
        (inertial; m, m/s, m/s^2; rad, rad/s, rad/s^2).
    """
    start_pose = jnp.asarray(start_pose)
    t = jnp.asarray(t, start_pose.dtype)
    plan = _plan(path, start_pose)
    result = None
    for k, (seg, it) in enumerate(zip(path.segments, plan)):
        s, ds, dds = _law((t - it["t0"]) / it["T"])
        rate, acc = ds / it["T"], dds / it["T"] ** 2
        if seg.kind == "line":
            pos = it["p0"] + it["delta"] * s
            vel = it["delta"] * rate
            accel = it["delta"] * acc
        else:
            a = seg.arc_rad
            rv = _rot(a * s, it["r0"])
            pos = it["centre"] + rv
            vel = a * rate * _perp(rv)
            accel = a * acc * _perp(rv) - (a * rate) ** 2 * rv
        heading = it["heading0"] + it["turn"] * s
        here = (pos, vel, accel, heading, it["turn"] * rate, it["turn"] * acc)
        if result is None:
            result = here
        else:
            # This segment once its start time has come (the previous one has ended at rest).
            now = t >= it["t0"]
            result = tuple(jnp.where(now, h, r) for h, r in zip(here, result))
    return result
