"""Helpers shared by the env tests: one adapter per (scenario, mode, render
mode), built once per session, so each scenario compiles once (the adapter's
kernel is also shared by all action modes); hand-written scenarios flown
under fixed actions (one jitted scan each); quiet world events for judging a
task on a hand-made world state."""

from __future__ import annotations

import functools

import jax
from step_events import quiet

from formation.env import FormationEnv, make_config, parallel_env
from formation.scenario import loads

SMALL = "goto_v1"
MULTI = "rendezvous_v1"
MODES = ("wrench", "duty", "motion")


@functools.lru_cache(maxsize=None)
def adapter(name: str, mode: str = "wrench", render_mode: str | None = None):
    return parallel_env(scenario=name, action_mode=mode, render_mode=render_mode)


def fresh(name, mode: str = "wrench", **options):
    """A new adapter (for tests that need separate instances). Its kernels
    are the cached ones of :func:`formation.env.parallel.kernels`: no compile
    once :func:`adapter` built the scenario."""
    return parallel_env(scenario=name, action_mode=mode, **options)


def scripted(toml: str, source: str, **options) -> FormationEnv:
    """A hand-written scenario (TOML text) as a functional env in the duty
    mode (valves commanded directly: no allocator, cheap to compile);
    ``options`` are more :func:`formation.env.make_config` options."""
    return FormationEnv(loads(toml, source=source), make_config(action_mode="duty", **options))


def fly_fixed(env, actions, keys, record, *, state=None, key=None):
    """``(first state, final state, records)`` on the host: ``env.step`` under
    fixed ``actions`` with each of ``keys`` in one jitted ``lax.scan``, from
    ``state`` or from ``env.reset(key)`` (inside the jitted call).
    ``record(obs, state, reward, terminated, truncated, info)`` picks what each
    step keeps."""

    def run(state, key):
        if state is None:
            _, state = env.reset(key)

        def body(state, k):
            obs, state, rew, term, trunc, info = env.step(k, state, actions)
            return state, record(obs, state, rew, term, trunc, info)

        final, out = jax.lax.scan(body, state, keys)
        return state, final, out

    return jax.device_get(jax.jit(run)(state, key))


def quiet_events(world_state, **changes):
    """A :class:`formation.world.StepEvents` of a step in which nothing
    happened (no contact, no edge, no air drawn), the world's own grounded and
    lost flags as this step's, with ``changes``."""
    a = world_state.sliders.state.shape[0]
    grounded, lost = world_state.sliders.grounded, world_state.lost
    flags = {"grounded": grounded, "newly_grounded": grounded, "lost": lost, "newly_lost": lost}
    return quiet(a, **{**flags, **changes})


def count_step_traces(monkeypatch) -> list:
    """Patch ``FormationEnv.step_command`` so that each run of its Python body
    appends to the returned list: inside ``jax.jit`` that is once per trace,
    not per call (a kernel cached before the patch must be rebuilt by the test)."""
    traces: list = []
    step_command = FormationEnv.step_command

    def counted(self, *args, **kwargs):
        traces.append(1)  # runs at trace time only (inside jax.jit)
        return step_command(self, *args, **kwargs)

    monkeypatch.setattr(FormationEnv, "step_command", counted)
    return traces
