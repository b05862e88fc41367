"""The scenario's phase machine: which phase is active, its task's verdict each
control step, the per-phase outcomes, and the reference the controllers are shown.

The one implementation behind both the whole-episode runner
(:func:`formation.rollout.rollout`) and the functional environment
(:mod:`formation.env.functional`).

Promises (one environment, ``P`` phases, ``A`` agents; pure, jittable and
``vmap``-able; only the static scenario is branched on in Python):

* Phases run in order; phase 0 starts at :func:`init`. After each control
  step :func:`step` judges the active phase with its task: it *succeeds* when
  the task says so; it *fails* when the task reports a failure (which wins
  over success) or, failing that, when its ``timeout_s`` has passed without
  success (``Failure.TIMEOUT``; compared with a tolerance of a thousandth of
  a control step, so float drift in the clock does not shift it by a step).
* A phase with ``advance = "at_timeout"`` is not ended by its task's
  success: it lasts its ``timeout_s`` and then *succeeds* if its task
  succeeded at some step of it (``success_s``: the first such time), or
  fails with ``Failure.TIMEOUT`` if it never did; a task failure still fails
  it at once.
* Success starts the next phase at once: its task's ``init`` on the world
  state after the step, and its phase clock starts then. A failure, or the
  last phase's success, ends the timeline (``phase == P``); after that
  nothing changes, the task reward is 0 and :func:`context` asks nobody to
  act (``active`` all False, reference = current pose).
* Outcomes per phase live in the state: status (``NOT_REACHED / ACTIVE /
  SUCCEEDED / FAILED``), failure code, start and end time and the phase time
  to success (NaN where none). :func:`expire` fails a phase still running
  when the run's time is up (``Failure.OUT_OF_TIME``).
* Every phase's task state exists from the start (initialized at
  :func:`init`, re-initialized when the phase starts), so the pytree has one
  fixed structure. :func:`step` lets every phase's task judge the step and
  keeps the active one's verdict (``jnp.where``; the other states are left
  as they were); :func:`context` and the next phase's ``init`` pick their
  phase with ``lax.switch``.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from formation.pytree import pytree_dataclass, where_tree
from formation.tasks import TASKS
from formation.tasks.base import ACTIVE, FAILED, NOT_REACHED, SUCCEEDED, Failure

#: Timeout tolerance, as a fraction of the control step.
TIMEOUT_TOLERANCE_STEPS = 1e-3


@pytree_dataclass
class TimelineState:
    """Where the timeline stands.

    Attributes:
        phase: int32, the active phase (``P`` once the timeline has ended).
        phase_start_s: simulated time the active phase started, s.
        status: ``(P,)`` int32 ``NOT_REACHED / ACTIVE / SUCCEEDED / FAILED``.
        failure: ``(P,)`` int32 :class:`~formation.tasks.base.Failure` code of each phase.
        start_s: ``(P,)`` time each phase started, s (NaN: not reached).
        end_s: ``(P,)`` time each phase ended, s (NaN: not ended).
        success_s: ``(P,)`` time from each phase's start to its (first) success, s (NaN: none).
        task_states: tuple of each phase's task state.
    """

    phase: jnp.ndarray
    phase_start_s: jnp.ndarray
    status: jnp.ndarray
    failure: jnp.ndarray
    start_s: jnp.ndarray
    end_s: jnp.ndarray
    success_s: jnp.ndarray
    task_states: tuple


@pytree_dataclass
class TimelineStep:
    """One step's verdict.

    Attributes:
        reward: ``(A,)`` the active task's reward, in the task's dtype (0 once
            the timeline has ended).
        succeeded: bool, a phase succeeded this step.
        failed: bool, a phase failed this step.
        failure: int32 failure code of a phase that failed this step (0: none).
        ended: bool, the timeline ended at this step.
        finished: bool, the timeline has ended (now or before).
        all_succeeded: bool, every phase has succeeded.
        metrics: tuple, per phase, of the task's metrics ``{name: scalar}``
            (float, NaN unless that phase was the one judged this step).
    """

    reward: jnp.ndarray
    succeeded: jnp.ndarray
    failed: jnp.ndarray
    failure: jnp.ndarray
    ended: jnp.ndarray
    finished: jnp.ndarray
    all_succeeded: jnp.ndarray
    metrics: tuple


def _tasks(scenario):
    return [TASKS[ph.task] for ph in scenario.phases]


def init(scenario, wp, ws) -> TimelineState:
    """The timeline at the start of a run: phase 0 active, every task state initialized.

    Args:
        scenario: the static scenario.
        wp, ws: the world's parameters and its initial state.

    Returns:
        The initial :class:`TimelineState` (phase 0 starts at ``ws.time_s``).
    """
    tasks = _tasks(scenario)
    n = len(tasks)
    now = jnp.asarray(ws.time_s)
    states = tuple(t.init(ph.criteria, wp, ws) for t, ph in zip(tasks, scenario.phases))
    nan = jnp.full((n,), math.nan, now.dtype)
    return TimelineState(
        phase=jnp.asarray(0, jnp.int32),
        phase_start_s=now,
        status=jnp.full((n,), NOT_REACHED, jnp.int32).at[0].set(ACTIVE),
        failure=jnp.zeros((n,), jnp.int32),
        start_s=nan.at[0].set(now),
        end_s=nan,
        success_s=nan,
        task_states=states,
    )


def step(scenario, tl: TimelineState, wp, ws, events) -> tuple[TimelineState, TimelineStep]:
    """Judge the active phase after a control step and advance the timeline.

    Args:
        scenario: the static scenario.
        tl: the timeline before the step.
        wp, ws: the world's parameters and its state after the step.
        events: the step's :class:`formation.world.StepEvents`.

    Returns:
        The new :class:`TimelineState` and the step's :class:`TimelineStep`.
    """
    tasks = _tasks(scenario)
    phases = scenario.phases
    n = len(tasks)
    dtype = ws.sliders.state.dtype
    now = ws.time_s
    phase_time = now - tl.phase_start_s

    # Every phase's task judges the step and the active one's verdict is kept
    # (what a switch does under vmap anyway); the rewards keep the tasks' dtype.
    index = jnp.minimum(tl.phase, n)
    judged_by = [tasks[i].step(phases[i].criteria, tl.task_states[i], wp, ws, events, phase_time) for i in range(n)]
    states = tuple(where_tree(index == i, ts, tl.task_states[i]) for i, (ts, _) in enumerate(judged_by))
    success, failure, reward = jnp.asarray(False), jnp.asarray(0, jnp.int32), judged_by[0][1].reward
    for i, (_, out) in enumerate(judged_by):
        here = index == i
        success = jnp.where(here, jnp.asarray(out.success, bool), success)
        failure = jnp.where(here, jnp.asarray(out.failure, jnp.int32), failure)
        reward = jnp.where(here, out.reward, reward)
    nan = jnp.asarray(math.nan, dtype)
    metrics = tuple({m: jnp.where(index == i, jnp.asarray(v, dtype), nan) for m, v in out.metrics.items()} for i, (_, out) in enumerate(judged_by))
    active = tl.phase < n
    p = jnp.minimum(tl.phase, n - 1)
    timeouts = jnp.asarray([ph.timeout_s for ph in phases], dtype)
    timed_out = phase_time >= timeouts[p] - TIMEOUT_TOLERANCE_STEPS * scenario.control_dt_s
    # "at_timeout" phases: success does not end them; at their timeout they
    # succeed if the task ever succeeded in them.
    timed = jnp.asarray([ph.advance == "at_timeout" for ph in phases], bool)[p]
    ever = success | ~jnp.isnan(tl.success_s[p])
    failure = jnp.where((failure == 0) & timed_out & ~jnp.where(timed, ever, success), int(Failure.TIMEOUT), failure)
    failed = active & (failure != 0)
    succeeded = active & ~failed & jnp.where(timed, timed_out & ever, success)
    first_success = active & success & ~failed & jnp.isnan(tl.success_s[p])
    judged = succeeded | failed

    status = tl.status.at[p].set(jnp.where(failed, FAILED, jnp.where(succeeded, SUCCEEDED, tl.status[p])))
    fail_codes = tl.failure.at[p].set(jnp.where(failed, failure, tl.failure[p]))
    end_s = tl.end_s.at[p].set(jnp.where(judged, now, tl.end_s[p]))
    success_s = tl.success_s.at[p].set(jnp.where(first_success, phase_time, tl.success_s[p]))
    next_phase = jnp.where(succeeded, tl.phase + 1, jnp.where(failed, n, tl.phase))

    # Start the next phase: initialize its task on the current world state.
    def start(q):
        def branch(states):
            ts = tasks[q].init(phases[q].criteria, wp, ws)
            return states[:q] + (ts,) + states[q + 1 :]

        return branch

    starting = succeeded & (next_phase < n)
    q = jnp.clip(next_phase, 0, n - 1)
    started = jax.lax.switch(q, [start(i) for i in range(n)], states)
    states = where_tree(starting, started, states)
    status = status.at[q].set(jnp.where(starting, ACTIVE, status[q]))
    start_s = tl.start_s.at[q].set(jnp.where(starting, now, tl.start_s[q]))
    new_tl = TimelineState(
        phase=next_phase.astype(jnp.int32),
        phase_start_s=jnp.where(starting, now, tl.phase_start_s),
        status=status,
        failure=fail_codes,
        start_s=start_s,
        end_s=end_s,
        success_s=success_s,
        task_states=states,
    )
    finished = next_phase >= n
    verdict = TimelineStep(
        reward=jnp.where(active, reward, 0.0),
        succeeded=succeeded,
        failed=failed,
        failure=jnp.where(failed, failure, 0).astype(jnp.int32),
        ended=active & finished,
        finished=finished,
        all_succeeded=jnp.all(status == SUCCEEDED),
        metrics=metrics,
    )
    return new_tl, verdict


def expire(tl: TimelineState, now) -> TimelineState:
    """The run's time is up: a phase still active fails with ``Failure.OUT_OF_TIME``.

    Args:
        tl: the timeline when the time ran out.
        now: the run's end time, s (its ``end_s``).

    Returns:
        The ended timeline (unchanged if it had already ended).
    """
    n = tl.status.shape[0]
    p = jnp.minimum(tl.phase, n - 1)
    running = tl.phase < n
    return tl.replace(
        phase=jnp.where(running, n, tl.phase).astype(jnp.int32),
        status=tl.status.at[p].set(jnp.where(running, FAILED, tl.status[p])),
        failure=tl.failure.at[p].set(jnp.where(running, int(Failure.OUT_OF_TIME), tl.failure[p])),
        end_s=tl.end_s.at[p].set(jnp.where(running, now, tl.end_s[p])),
    )


def context(scenario, tl: TimelineState, wp, ws):
    """What the controllers are told now.

    Args:
        scenario: the static scenario.
        tl: the timeline.
        wp, ws: the world's parameters and its current state.

    Returns:
        The active phase's :class:`~formation.tasks.PolicyContext` (leaves over
        agents); once the timeline has ended, nobody is active and the
        reference is the current pose at rest.
    """
    tasks = _tasks(scenario)
    phases = scenario.phases
    n = len(tasks)
    phase_time = ws.time_s - tl.phase_start_s

    def ref(p):
        return lambda states: tasks[p].reference(phases[p].criteria, states[p], wp, ws, phase_time)

    def idle(states):
        # The last phase's context with nobody active, asked to stay where it is.
        last = tasks[n - 1].reference(phases[n - 1].criteria, states[n - 1], wp, ws, phase_time)
        pose = ws.sliders.state[:, :3].astype(last.ref_pose.dtype)
        return last.replace(
            active=jnp.zeros_like(last.active),
            ref_pose=pose,
            ref_velocity=jnp.zeros_like(last.ref_velocity),
            ref_accel=jnp.zeros_like(last.ref_accel),
        )

    return jax.lax.switch(jnp.minimum(tl.phase, n), [ref(p) for p in range(n)] + [idle], tl.task_states)
