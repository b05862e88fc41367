"""One naming rule for result columns: agents and phases by name."""

from __future__ import annotations

import types

from formation.sweep.runner import param_column
from formation.sweep.vary import parse_override

SCENARIO = types.SimpleNamespace(agent_names=("chaser", "target"), phases=(types.SimpleNamespace(name="dock"),))


def test_param_columns_name_agents_and_phases():
    assert param_column(SCENARIO, "agents[1].position_m[0]") == "param.agents.target.position_m[0]"
    assert param_column(SCENARIO, "agents[0].thrust_scale[3]") == "param.agents.chaser.thrust_scale[3]"
    assert param_column(SCENARIO, "phases[0].timeout_s") == "param.phases.dock.timeout_s"
    assert param_column(SCENARIO, "table.tilt_mrad") == "param.table.tilt_mrad"


def test_a_param_column_is_a_vary_name():
    name = param_column(SCENARIO, "agents[1].position_m[0]")[len("param."):]
    assert parse_override(f"{name}=uniform(1,2)") is not None
