"""Tasks: the objective of a phase, with metrics, success, failure and reward.

:data:`TASKS` is the explicit registry the scenario files name (see
:mod:`formation.tasks.base` for the contract and ``docs/scenarios.md`` for each
task's fields, metrics and reward).
"""

from __future__ import annotations

from formation.tasks import docking, flight, formation_keeping, pursuit, rendezvous
from formation.tasks.contact import CONTACT_FIELDS, apply_captures, with_contact_limits
from formation.tasks.base import (
    ACTIVE,
    FAILED,
    NOT_REACHED,
    SUCCEEDED,
    Failure,
    ParseContext,
    PolicyContext,
    Task,
    TaskStep,
    budget_failure,
    hold_context,
)

#: name -> Task. Add a task by adding it here. Every task gets the generic
#: contact options (:func:`formation.tasks.contact.with_contact_limits`).
TASKS: dict[str, Task] = {
    t.name: with_contact_limits(t)
    for t in (rendezvous.TASK, docking.TASK, formation_keeping.TASK, flight.FLY, flight.FLIGHT_TIME, pursuit.TASK)
}


def get_task(name: str) -> Task:
    """The registered task ``name`` (``KeyError`` listing the names if unknown)."""
    try:
        return TASKS[name]
    except KeyError:
        raise KeyError(f"unknown task {name!r}; registered: {', '.join(TASKS)}") from None


__all__ = [
    "ACTIVE",
    "CONTACT_FIELDS",
    "FAILED",
    "NOT_REACHED",
    "SUCCEEDED",
    "TASKS",
    "Failure",
    "ParseContext",
    "PolicyContext",
    "Task",
    "TaskStep",
    "apply_captures",
    "budget_failure",
    "get_task",
    "hold_context",
]
