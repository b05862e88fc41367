"""Training scripts (``train_ippo.py``, ``train_sb3.py``) and trained weights
(``trained/*.npz``) for the Slider's controllers.

The controllers themselves, and their registry :data:`POLICIES`, live in
:mod:`formation.controllers` (``docs/architecture.md``: the simulator's layers
import only downward, and nothing in ``formation`` imports this package). The
names below are re-exported so that ``from policies import POLICIES`` keeps
working.
"""

from __future__ import annotations

from formation.controllers import POLICIES, Gain, Policy, get_policy, rc_schedule

__all__ = ["POLICIES", "Gain", "Policy", "get_policy", "rc_schedule"]
