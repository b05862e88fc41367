"""The ``[[phases]]`` of a scenario file: each phase's task (looked up in
:data:`formation.tasks.TASKS`, which parses its own criteria), timeout,
participants and per-phase controllers (``docs/scenarios.md``).

Promises: :func:`parse_phases` returns the frozen :class:`PhaseSpec` tuple or
raises :class:`~formation.errors.ScenarioError` naming the file, the field and
the value (an unknown task lists the registered names).
"""

from __future__ import annotations

from typing import Any

from formation.errors import Where, array, check_table, number, string
from formation.scenario.controllers import parse_controller
from formation.scenario.schema import PhaseSpec, TableSpec
from formation.scenario.sections import RADIUS_M
from formation.tasks import TASKS, ParseContext

PHASE_FIELDS = ("name", "task", "timeout_s", "advance", "agents", "controllers")
#: How a phase ends (docs/scenarios.md, "[[phases]]").
ADVANCE_MODES = ("on_success", "at_timeout")


def parse_phases(w: Where, raw: Any, agents, table: TableSpec, duration: float) -> tuple[PhaseSpec, ...]:
    array(w, raw, min_length=1)
    names = tuple(a.name for a in agents)
    ctx = ParseContext(agent_names=names, table_size_m=table.size_m, radius_m=RADIUS_M)
    phases = []
    for i, p in enumerate(raw):
        wp = w.index(i)
        if not isinstance(p, dict):
            wp.fail(p, "must be a table")
        if "task" not in p:
            wp.key("task").missing()
        task_name = string(wp.key("task"), p["task"])
        if task_name not in TASKS:
            wp.key("task").fail(task_name, f"unknown task (registered: {', '.join(TASKS)})")
        task = TASKS[task_name]
        check_table(wp, p, PHASE_FIELDS + task.fields)
        label = string(wp.key("name"), p.get("name", f"{task_name}{i}"))
        timeout = number(wp.key("timeout_s"), p.get("timeout_s", duration), lo=0.0, lo_open=True)
        advance = string(wp.key("advance"), p.get("advance", "on_success"), choices=ADVANCE_MODES)
        if advance == "at_timeout" and "timeout_s" not in p:
            wp.key("advance").fail(advance, "needs timeout_s (the time the phase lasts)")
        if "agents" in p:
            wa = wp.key("agents")
            array(wa, p["agents"], min_length=1)
            idx = []
            for k, n in enumerate(p["agents"]):
                n = string(wa.index(k), n)
                if n not in names:
                    wa.index(k).fail(n, f"unknown agent (agents: {', '.join(names)})")
                if names.index(n) in idx:
                    wa.index(k).fail(n, "listed twice")
                idx.append(names.index(n))
            participants = tuple(sorted(idx))
        else:
            participants = tuple(range(len(agents)))
        controllers = [a.controller for a in agents]
        if "controllers" in p:
            wc = wp.key("controllers")
            check_table(wc, p["controllers"], names)
            for n, c in p["controllers"].items():
                controllers[names.index(n)] = parse_controller(wc.key(n), c)
        task_raw = {k: v for k, v in p.items() if k not in PHASE_FIELDS}
        criteria = task.parse(wp, task_raw, ctx, participants)
        phases.append(
            PhaseSpec(
                name=label, task=task_name, timeout_s=timeout, agents=participants, criteria=criteria,
                controllers=tuple(controllers), advance=advance,
            )
        )
    return tuple(phases)
