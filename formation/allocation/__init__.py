"""Thrust allocation: ``min x'x  s.t.  A x = b,  lb <= x <= ub`` for every slider.

* :func:`solve` / :func:`allocate`: batched, jitted, fixed-work JAX solver (exact when
  ``b`` is reachable; weighted least-squares-then-least-thrust when it is not).
* :func:`solve_reference`: the same problem with qpsolvers + piqp, one at a time.

See ``docs/allocation.md`` for the formulation, algorithm and measurements.
"""

from formation.allocation.reference import ReferenceResult, solve_reference
from formation.allocation.solver import (
    DEFAULTS,
    MIN_TORQUE_ARM_M,
    PAPER_FAST_F64,
    AllocationResult,
    allocate,
    default_schedule,
    default_weights,
    solve,
    thrust_bounds,
)

__all__ = [
    "DEFAULTS",
    "MIN_TORQUE_ARM_M",
    "PAPER_FAST_F64",
    "AllocationResult",
    "ReferenceResult",
    "allocate",
    "default_schedule",
    "default_weights",
    "solve",
    "solve_reference",
    "thrust_bounds",
]
