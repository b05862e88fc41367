"""Helpers shared by the env tests: one adapter per (scenario, mode, render
mode), built once per session, so each scenario compiles once (the adapter's
kernel is also shared by all action modes); hand-written scenarios flown
under fixed actions (one jitted scan each); quiet world events for judging a
task on a hand-made world state."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from formation.env import FormationEnv, make_config, parallel_env
from formation.scenario import loads
from formation.world import StepEvents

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
    z, zi, pair = jnp.zeros((a,), bool), jnp.zeros((a,), jnp.int32), jnp.zeros((a, a), bool)
    grounded, lost = world_state.sliders.grounded, world_state.lost
    events = StepEvents(
        collided_with=pair,
        collision_count=zi,
        touching=pair,
        pair_contact_events=jnp.zeros((a, a), jnp.int32),
        contact_event_count=zi,
        impact_speed_m_s=jnp.zeros((a, a)),
        min_separation_m=jnp.full((a, a), jnp.inf),
        edge_hit=z,
        edge_event_count=zi,
        grounded=grounded,
        newly_grounded=grounded,
        lost=lost,
        newly_lost=lost,
        saturated=z,
        air_used_kg=jnp.zeros((a,)),
        valve_open_fraction=jnp.zeros((a, 8)),
        thrust_mean_n=jnp.zeros((a, 8)),
    )
    return events.replace(**changes)
