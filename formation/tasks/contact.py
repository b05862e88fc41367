"""Contact in every task: the generic phase options that fail a phase on
contact, and the capture a task declares its own (docking's).

Promises:

* :func:`with_contact_limits` gives any :class:`~formation.tasks.base.Task`
  the phase fields :data:`CONTACT_FIELDS`, parsed once here for every task
  (``docs/scenarios.md``): ``max_contact_events`` (contact events among the
  phase's participants since the phase started), ``max_impact_speed_m_s``
  (the approach speed of any touch between participants) and
  ``min_separation_m`` (the closest approach of any two participants,
  centre distance minus radii, every substep). Crossing one fails the phase
  with ``Failure.COLLISION``. A phase that sets none gets the task's own
  criteria object, unchanged (files valid today compile and behave as before);
  one that sets any gets :class:`Limited` criteria, which read through to the
  task's own.
* A task may name a *capture* (``Task.capture``: docking's chaser and
  target). Its touch in the step the task succeeds is the task's own, not a
  collision: it is exempt from the limits then, and :func:`apply_captures`
  (after the timeline's verdict, :func:`formation.pipeline.advance`) removes
  it from the world's contact-event counts and, where the phase asks for a
  latch, welds the pair (:func:`formation.world.latch.capture`). The capture
  pair is exempt from ``min_separation_m`` throughout (docking closes that
  gap to zero by design).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax.numpy as jnp
import numpy as np

from formation.errors import Where, integer, number
from formation.pytree import pytree_dataclass, where_tree
from formation.tasks.base import Failure, Task, combine_failure, participants_mask
from formation.world import latch as world_latch

#: The generic contact options of every phase (``docs/scenarios.md``).
CONTACT_FIELDS = ("max_contact_events", "max_impact_speed_m_s", "min_separation_m")


@dataclasses.dataclass(frozen=True)
class ContactLimits:
    """A phase's contact limits; ``None`` is no limit (the default of each).

    Attributes:
        max_contact_events: most contact events among participants in the phase.
        max_impact_speed_m_s: largest allowed approach speed of a touch, m/s.
        min_separation_m: smallest allowed gap between participants, m.
    """

    max_contact_events: int | None = None
    max_impact_speed_m_s: float | None = None
    min_separation_m: float | None = None


@dataclasses.dataclass(frozen=True)
class Limited:
    """A task's criteria with the phase's :class:`ContactLimits`. Attributes
    not its own (``agents``, ``chaser``, ...) are read from ``criteria``, so
    code that reads a task's criteria reads these the same way."""

    criteria: Any
    limits: ContactLimits

    def __getattr__(self, name):  # only called for names Limited lacks
        if name in ("criteria", "limits") or name.startswith("__"):
            raise AttributeError(name)
        return getattr(self.criteria, name)


@pytree_dataclass
class LimitedState:
    """The task's own state and the contact events counted in the phase.

    Attributes:
        inner: the task's state.
        events: int32, contact events among participants since the phase started.
    """

    inner: Any
    events: jnp.ndarray


def parse_limits(where: Where, raw: dict) -> ContactLimits:
    """The :data:`CONTACT_FIELDS` of a phase's task table (absent: no limit)."""
    out = {}
    if "max_contact_events" in raw:
        out["max_contact_events"] = integer(where.key("max_contact_events"), raw["max_contact_events"], lo=0)
    if "max_impact_speed_m_s" in raw:
        out["max_impact_speed_m_s"] = number(where.key("max_impact_speed_m_s"), raw["max_impact_speed_m_s"], lo=0.0)
    if "min_separation_m" in raw:
        out["min_separation_m"] = number(where.key("min_separation_m"), raw["min_separation_m"], lo=0.0)
    return ContactLimits(**out)


def _own(c):
    return c.criteria if isinstance(c, Limited) else c


def capture_mask(task: Task, criteria, n_agents: int) -> np.ndarray:
    """``(A, A)`` bool, symmetric: the task's capture pair (all False if none)."""
    m = np.zeros((n_agents, n_agents), bool)
    if task.capture is not None:
        cap = task.capture(_own(criteria))
        if cap is not None:
            i, j, _ = cap
            m[i, j] = m[j, i] = True
    return m


def contact_failure(limits: ContactLimits, participants, exempt, events, success, count) -> tuple:
    """``(failure code, events counted)`` of one step under ``limits``.

    Args:
        limits: the phase's limits.
        participants: ``(A,)`` bool.
        exempt: ``(A, A)`` bool, the task's capture pair.
        events: the step's :class:`~formation.world.StepEvents`.
        success: bool, the task succeeded this step (its capture is its own).
        count: int32, events counted in the phase before this step.
    """
    a = participants.shape[0]
    pair = participants[:, None] & participants[None, :] & np.triu(np.ones((a, a), bool), 1)
    judged = pair & ~(exempt & success)
    count = count + jnp.sum(jnp.where(judged, events.pair_contact_events, 0), dtype=jnp.int32)
    bad = jnp.asarray(False)
    if limits.max_contact_events is not None:
        bad = bad | (count > limits.max_contact_events)
    if limits.max_impact_speed_m_s is not None:
        bad = bad | jnp.any(judged & (events.impact_speed_m_s > limits.max_impact_speed_m_s))
    if limits.min_separation_m is not None:
        bad = bad | jnp.any(pair & ~exempt & (events.min_separation_m < limits.min_separation_m))
    return jnp.where(bad, int(Failure.COLLISION), 0).astype(jnp.int32), count


def with_contact_limits(task: Task) -> Task:
    """``task`` with the generic contact options (module docstring)."""

    def parse(where, raw, ctx, agents):
        limits = parse_limits(where, raw)
        own = task.parse(where, {k: v for k, v in raw.items() if k not in CONTACT_FIELDS}, ctx, agents)
        return own if limits == ContactLimits() else Limited(own, limits)

    def init(c, wp, ws):
        if not isinstance(c, Limited):
            return task.init(c, wp, ws)
        return LimitedState(inner=task.init(c.criteria, wp, ws), events=jnp.zeros((), jnp.int32))

    def step(c, ts, wp, ws, events, phase_time_s):
        if not isinstance(c, Limited):
            return task.step(c, ts, wp, ws, events, phase_time_s)
        inner, out = task.step(c.criteria, ts.inner, wp, ws, events, phase_time_s)
        a = wp.n_agents
        code, count = contact_failure(
            c.limits, participants_mask(c.agents, a), capture_mask(task, c, a), events, jnp.asarray(out.success, bool), ts.events
        )
        failure = combine_failure(out.failure, code)
        return LimitedState(inner=inner, events=count), out.replace(failure=failure)

    def reference(c, ts, wp, ws, phase_time_s):
        if not isinstance(c, Limited):
            return task.reference(c, ts, wp, ws, phase_time_s)
        return task.reference(c.criteria, ts.inner, wp, ws, phase_time_s)

    capture = None if task.capture is None else (lambda c: task.capture(_own(c)))
    return dataclasses.replace(
        task, fields=task.fields + CONTACT_FIELDS, parse=parse, init=init, step=step, reference=reference, capture=capture
    )


def apply_captures(tasks, phases, ws, events, phase_before, succeeded):
    """The world after a step's verdict, with the capture of a phase that
    succeeded in it applied (:func:`formation.world.latch.capture`).

    Args:
        tasks, phases: the scenario's phases and their registered tasks (static).
        ws: the world's state after the step.
        events: the step's events.
        phase_before: int32, the phase judged in the step.
        succeeded: bool, it succeeded.
    """
    for p, (task, ph) in enumerate(zip(tasks, phases)):
        cap = None if task.capture is None else task.capture(ph.criteria)
        if cap is None:
            continue
        chaser, target, latch = cap
        captured = world_latch.capture(ws, events, chaser, target, latch)
        ws = where_tree(succeeded & (phase_before == p), captured, ws)
    return ws
