"""Scenario files: schema, validation, bundled scenarios and sampling.

    scenario = load("docking_v1")              # a path or a bundled name
    wp, ws, run = sample(scenario, key)         # one dispersed run (jit/vmap over keys)

The file format is documented in ``docs/scenarios.md``; errors are
:class:`ScenarioError` (a ``ValueError``) naming file, field path and value.
"""

from formation.scenario.dist import Fixed, Normal, Uniform
from formation.errors import ScenarioError
from formation.scenario.loader import SCENARIO_DIR, TANK_RATING_BAR, bundled_names, from_dict, load, loads, resolve
from formation.scenario.sample import Plan, RunParams, dispersed_fields, dispersion_names, plan, sample
from formation.scenario.schema import (
    AgentSpec,
    ControllerSpec,
    DisturbanceSpec,
    PhaseSpec,
    Scenario,
    SensingSpec,
    TableSpec,
)

__all__ = [
    "SCENARIO_DIR",
    "TANK_RATING_BAR",
    "AgentSpec",
    "ControllerSpec",
    "DisturbanceSpec",
    "Fixed",
    "Normal",
    "PhaseSpec",
    "Plan",
    "RunParams",
    "Scenario",
    "ScenarioError",
    "SensingSpec",
    "TableSpec",
    "Uniform",
    "bundled_names",
    "dispersed_fields",
    "dispersion_names",
    "from_dict",
    "load",
    "loads",
    "plan",
    "resolve",
    "sample",
]
