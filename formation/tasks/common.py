"""Parsing helpers shared by the tasks."""

from __future__ import annotations

from formation.errors import Where, string


def agent_index(where: Where, raw, ctx) -> int:
    """An agent named in a task field, as its index."""
    name = string(where, raw)
    if name not in ctx.agent_names:
        where.fail(raw, f"unknown agent (agents: {', '.join(ctx.agent_names)})")
    return ctx.agent_names.index(name)
