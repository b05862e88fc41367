"""The reward and info assembly of one env step (``docs/env.md``, "Rewards"
and "Episodes"), beside :mod:`formation.env.costs` (what air and contact cost).

Promises:

* :func:`step_reward` is the documented sum of the reward's terms under the
  weights of :class:`~formation.env.params.RewardWeights` (traced): the
  phase's own shaped reward, the progress toward the reference shown, the
  phase's success bonus and failure penalty, the agent's own failure
  penalty, minus the price of its air and contact
  (:func:`formation.env.costs.price`); 0 for agents already done.
* :func:`step_info` is the functional env's per-step diagnostics (every entry
  an array of fixed shape, so it traces and batches).
"""

from __future__ import annotations

import jax.numpy as jnp

from formation.env import costs


def step_reward(w, state, ws, verdict, events, n_phases: int, dtype):
    """``(reward (A,), costs)``: the step's reward from the state before it
    (``state``: the env state, its world before the step), the world after it
    (``ws``), the timeline's verdict and the world's events; ``costs`` are the
    per-agent quantities priced (:func:`formation.env.costs.step_costs`)."""
    ws0 = state.world
    p0, p1 = ws0.sliders.state[:, :2], ws.sliders.state[:, :2]
    ref = state.ref_position_m
    # Progress: how much closer to the reference the agent was last shown.
    progress = jnp.linalg.norm(p0 - ref, axis=-1) - jnp.linalg.norm(p1 - ref, axis=-1)
    shown = jnp.asarray(state.timeline.phase < n_phases)
    cost = costs.step_costs(ws0, events)  # air and contact, priced below (formation.env.costs)
    reward = (
        w.task * jnp.asarray(verdict.reward, dtype)
        + w.progress * jnp.where(shown, progress, 0.0)
        + w.success_bonus * verdict.succeeded.astype(dtype)
        - w.failure_penalty * verdict.failed.astype(dtype)
        - w.agent_failure_penalty * (events.newly_grounded | events.newly_lost).astype(dtype)
        - costs.price(w, cost)
    )
    return jnp.where(state.done, 0.0, reward).astype(dtype), cost


def step_info(state, events, verdict, saturated) -> dict:
    """Per-step diagnostics of the state after the step: ``phase`` (int32
    active phase, ``P`` when finished), ``phase_succeeded``/``phase_failed``
    (bool, this step), ``success`` (bool, every phase succeeded), ``failure``
    (int32, first failure code of the timeline), ``air_used_kg`` ``(A,)`` this
    step, ``saturated`` ``(A,)``, ``collisions`` ``(A,)`` this step,
    ``task_reward`` ``(A,)`` the phase's own shaped reward this step (before
    the weights of :class:`~formation.env.RewardConfig`), ``alive`` ``(A,)``
    the agent is still in the episode (``~state.done``: the static-shape form
    of PettingZoo's agent removal). The env adds the step's costs
    (``air_used_g``, ``contacts``, ``edge_hits``, ``impact_speed_m_s``,
    :mod:`formation.env.costs`); no ``pressure_bar`` (read the state for
    ground truth)."""
    fail = state.timeline.failure
    first_fail = jnp.max(fail)  # codes of a finished timeline: at most one non-zero
    return {
        "phase": state.timeline.phase,
        "phase_succeeded": verdict.succeeded,
        "phase_failed": verdict.failed,
        "success": verdict.all_succeeded,
        "failure": first_fail,
        "air_used_kg": events.air_used_kg,
        "saturated": saturated,
        "collisions": events.collision_count,
        "task_reward": verdict.reward,
        "alive": ~state.done,
    }
