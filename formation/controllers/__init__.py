"""Controllers for the Slider, registered by name (``docs/policies.md``).

:data:`POLICIES` is the explicit registry the scenario files name. Every policy
is written for one agent (``act(gains, obs, ctx)``, see
:mod:`formation.controllers.base`) and is jittable; callers ``vmap`` it over
agents and environments. This layer sits above the tasks (a policy reads a
task's :class:`~formation.tasks.PolicyContext`) and below the scenario (which
validates controller names and gains against this registry), the rollout and
the env (``docs/architecture.md``).
"""

from __future__ import annotations

from formation.controllers.base import Gain, Policy
from formation.controllers.consensus import CONSENSUS_RENDEZVOUS, FORMATION_CONSENSUS
from formation.controllers.docking import DOCKING_APPROACH
from formation.controllers.openloop import RAMP_WRENCH, RC_SCRIPT, rc_schedule
from formation.controllers.station import IDLE, POSE_LQR, POSE_PD
from formation.controllers.trained import TRAINED, TRAINED_MOTION

#: name -> Policy. Add a controller by adding it here.
POLICIES: dict[str, Policy] = {
    p.name: p
    for p in (
        IDLE,
        POSE_PD,
        POSE_LQR,
        CONSENSUS_RENDEZVOUS,
        FORMATION_CONSENSUS,
        DOCKING_APPROACH,
        RC_SCRIPT,
        RAMP_WRENCH,
        TRAINED,
        TRAINED_MOTION,
    )
}


def get_policy(name: str) -> Policy:
    """The registered policy ``name`` (``KeyError`` listing the names if unknown)."""
    try:
        return POLICIES[name]
    except KeyError:
        raise KeyError(f"unknown policy {name!r}; registered: {', '.join(POLICIES)}") from None


__all__ = ["POLICIES", "Gain", "Policy", "get_policy", "rc_schedule"]
