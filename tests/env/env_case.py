"""Helpers shared by the env tests: one adapter per (scenario, mode, render
mode), built once per session, so each scenario compiles once (the adapter's
kernel is also shared by all action modes)."""

from __future__ import annotations

import functools

from formation.env import parallel_env

SMALL = "goto_v1"
MULTI = "rendezvous_v1"
MODES = ("wrench", "duty", "motion")


@functools.lru_cache(maxsize=None)
def adapter(name: str, mode: str = "wrench", render_mode: str | None = None):
    return parallel_env(scenario=name, action_mode=mode, render_mode=render_mode)


def fresh(name: str, mode: str = "wrench", **options):
    """A new adapter (for tests that need separate instances). Its kernels
    are the cached ones of :func:`formation.env.parallel.kernels`: no compile
    once :func:`adapter` built the scenario."""
    return parallel_env(scenario=name, action_mode=mode, **options)
