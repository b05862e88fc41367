"""Fly a whole scenario (all phases) for one run, under ``jit``; batch over runs.

Promises:

* :func:`rollout` is one run: ``lax.scan`` over the scenario's control steps,
  each step :func:`formation.pipeline.control_step` (``sense -> controllers ->
  world.step_wrench / step_motion -> timeline.step``, the functions the env
  uses too; no Python control flow on traced values). A phase
  ends on success or failure (its task's failure, or its timeout); on success
  the next phase starts at once (its task state is initialized from the world
  at that step); a failure ends the run; after the end the controllers are
  silent and the outcomes are frozen; a phase still active when
  ``duration_s`` ends fails with ``out_of_time``. ``vmap`` it over keys.
* :func:`run_batch` is ``jit(vmap(rollout))`` (without ``record``, written out
  as :func:`rollout_batch`: the same runs, traced for less) compiled once per (scenario,
  record, dtype) and returns NumPy arrays with a leading run axis ``R``.
  Without ``record`` the time loop is a ``lax.while_loop`` that stops when the
  run has ended (under ``vmap``: when every run of the batch has), so a batch
  costs its slowest run, not the scenario's duration; with ``record`` it is a
  ``lax.scan`` over the full duration (fixed-length trajectories).
* Deterministic per key: the key is split into a sampling key (dispersion) and
  a flight key (sensing noise, dropout, thrust noise), folded in per step.

Outputs of one run (``A`` agents, ``P`` phases, ``T`` control steps; the names
are the keys of the returned dict):

==========================  ===========  ===================================================
name                        shape        meaning
==========================  ===========  ===================================================
``success``                 ()  bool     every phase succeeded
``phase_status``            (P,) int32   0 not reached, 2 succeeded, 3 failed (``formation.tasks``)
``phase_failure``           (P,) int32   ``formation.tasks.Failure`` code, 0 if none
``phase_start_s``           (P,)         run time the phase started (NaN: not reached)
``phase_end_s``             (P,)         run time it ended (NaN: not reached)
``phase_time_s``            (P,)         time from the phase's start to its success (NaN: none)
``end_time_s``              ()           run time the run ended (last success / failure / duration)
``initial_pressure_bar``    (A,)         tank pressure at the start (the air budget)
``final_pressure_bar``      (A,)         tank pressure at the end of the run
``air_used_kg``             (A,)         air drawn until the end of the run, kg
``grounded``                (A,) bool    grounded at the end of the run
``lost``                    (A,) bool    lost (drop edge) at the end of the run
``collision_count``         (A,) int32   slider-slider contact impulses until the end
``edge_hit_count``          (A,) int32   bumper impulses until the end
``contact_event_count``     (A,) int32   contact events (touches begun) until the end
``pair_contact_events``     (A, A) int32 contact events per pair until the end
``peak_impact_m_s``         (A, A)       largest approach speed at a touch's start, m/s
``min_separation_m``        (A, A)       closest approach, centre distance minus radii, m
``edge_event_count``        (A,) int32   edge touches begun until the end
``latch_root``              (A,) int32   docking latch at the end: the agent each is welded to (-1: none)
``grounding_count``         () int32     agents grounded at the end
``reward_sum``              (A,)         sum of the tasks' rewards until the end
``dispersion/<path>``       ()           each dispersed value drawn, by field path
==========================  ===========  ===================================================

With ``record=True`` also (per control step, after the step):
``traj/time_s`` (T,), ``traj/state`` (T, A, 6), ``traj/pressure_bar`` (T, A),
``traj/valve_open_fraction`` (T, A, 8), ``traj/thrust_mean_n`` (T, A, 8),
``traj/command`` (T, A, 3) wrench or (T, A) motion, ``traj/phase`` (T,) int32
(the phase active during the step; P once the run has ended),
``traj/done`` (T,) bool, ``traj/reward`` (T, A), ``traj/collided_with`` (T, A, A),
``traj/pair_contact_events`` (T, A, A) (touches begun in the step, a dock's capture left out),
``traj/impact_speed_m_s`` (T, A, A) (their approach speed, 0 if none),
``traj/latch_root`` (T, A) int32 (docking latches: the agent each is welded to, -1 none),
``traj/edge_hit`` (T, A), ``traj/grounded`` (T, A), ``traj/lost`` (T, A),
``traj/saturated`` (T, A), and ``traj/metric/<phase index>/<metric>`` (T,)
(NaN while that phase is not active). ``traj/initial_state`` (A, 6) is the
state at ``t = 0``.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from formation import air as air_model
from formation import pipeline
from formation.allocation.primitive import batched_trace
from formation.executables import Program
from formation.pytree import where_tree
from formation.scenario import Scenario, sample
from formation.shapes import Key, RunKeys
from formation.tasks import SUCCEEDED, Failure, timeline


def keys_of(seed: int, run_ids) -> RunKeys:
    """``(len(run_ids), 2)`` keys: run ``i`` of ``seed`` gets ``fold_in(PRNGKey(seed), i)``.

    A run's key depends on ``(seed, i)`` only, so chunks of a sweep give the
    same keys as one big call and results do not depend on the chunking.
    Made on the host (NumPy, the same words as JAX's: :func:`_host_fold_in`)
    for the default threefry keys and ``0 <= seed < 2**31``, so a sweep runs no
    small device program before its chunk program; otherwise by JAX.
    """
    ids = np.asarray(run_ids, dtype=np.uint32)
    seed = int(seed)
    if 0 <= seed < 2**31 and jax.config.jax_default_prng_impl == "threefry2x32" and not jax.config.jax_enable_custom_prng:
        # PRNGKey(seed) is [seed >> 32, seed & 0xFFFFFFFF] = [0, seed] here.
        return _host_fold_in(np.uint32(0), np.uint32(seed), ids)
    base = jax.random.PRNGKey(seed)
    return jax.vmap(lambda i: jax.random.fold_in(base, i))(jnp.asarray(ids))


#: Threefry-2x32's rotations, alternating by group of four rounds (JAX's
#: ``jax._src.random.threefry2x32``; Salmon et al., "Parallel random numbers:
#: as easy as 1, 2, 3", SC 2011).
_THREEFRY_ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))
#: Threefry's key-schedule parity constant (same sources).
_THREEFRY_PARITY = 0x1BD11BDA


def _host_fold_in(k1, k2, ids: np.ndarray) -> np.ndarray:
    """``jax.random.fold_in(key, i)`` of the key ``[k1, k2]`` for each uint32
    ``i``, in NumPy: JAX's fold-in is threefry-2x32 of the counter pair
    ``(0, i)`` (``threefry_seed(i)``) under that key, 20 rounds with the key
    injected every four. ``(len(ids), 2)`` uint32, equal word for word
    (``tests/test_rollout_keys.py``)."""
    u = np.uint32
    ks = (u(k1), u(k2), u(k1) ^ u(k2) ^ u(_THREEFRY_PARITY))
    x0 = np.zeros(ids.shape, u) + ks[0]
    x1 = ids.astype(u) + ks[1]
    for group in range(5):
        for r in _THREEFRY_ROTATIONS[group % 2]:
            x0 = x0 + x1
            x1 = (x1 << u(r)) | (x1 >> u(32 - r))
            x1 = x0 ^ x1
        x0 = x0 + ks[(group + 1) % 3]
        x1 = x1 + ks[(group + 2) % 3] + u(group + 1)
    return np.stack([x0, x1], axis=-1)


def run_keys(seed: int, start: int = 0, count: int = 1) -> RunKeys:
    """Keys of runs ``start .. start + count - 1`` of a seed (:func:`keys_of`)."""
    return keys_of(seed, np.arange(start, start + count))


def _start(scenario: Scenario, key: Key, dtype):
    """A run's sampled parameters, initial world, flight key and loop carry."""
    k_sample, k_fly = jax.random.split(key)
    wp, ws0, run = sample(scenario, k_sample, dtype=dtype)
    carry0 = dict(
        cs=pipeline.init_controller_state(scenario, run, dtype=dtype),
        ws=ws0,
        tl=timeline.init(scenario, wp, ws0),
        end_time=jnp.asarray(scenario.duration_s, dtype),
        final_ws=ws0,
        reward_sum=jnp.zeros((scenario.n_agents,), dtype),
    )
    return wp, ws0, run, k_fly, carry0


def _step(scenario: Scenario, wp, run, k_fly, c: dict, k, *, record: bool, dtype, discard_done: bool = False):
    """One control step of one run: ``(carry, k) -> (carry, per-step outputs or None)``.

    ``discard_done``: the caller drops this step's carry for a finished run
    (:func:`rollout_batch`), so the world is told (its ``in_use``).
    """
    ws, tl = c["ws"], c["tl"]
    live = tl.phase < len(scenario.phases)
    command, ws2, tl2, ev, verdict, cs2 = pipeline.control_step_stateful(
        scenario, wp, ws, tl, run, c["cs"], key=jax.random.fold_in(k_fly, k), dtype=dtype,
        in_use=live if discard_done else None,
    )
    now = ws2.time_s
    c2 = dict(
        cs=cs2,
        ws=ws2,
        tl=tl2,
        end_time=jnp.where(verdict.ended, now, c["end_time"]),
        final_ws=where_tree(live, ws2, c["final_ws"]),
        reward_sum=c["reward_sum"] + verdict.reward,
    )
    if not record:
        return c2, None
    y = {
        "time_s": now,
        "state": ws2.sliders.state,
        "pressure_bar": air_model.tank_pressure_bar(ws2.sliders.air, wp.slider.air),
        "valve_open_fraction": ev.valve_open_fraction,
        "thrust_mean_n": ev.thrust_mean_n,
        "command": command,
        "phase": tl.phase,
        "done": verdict.finished,
        "reward": verdict.reward,
        "collided_with": ev.collided_with,
        # From the world's counts: a dock's capture is left out (pipeline.advance).
        "pair_contact_events": ws2.pair_contact_events - ws.pair_contact_events,
        "impact_speed_m_s": ev.impact_speed_m_s,
        "latch_root": ws2.latch_root,
        "edge_hit": ev.edge_hit,
        "grounded": ev.grounded,
        "lost": ev.lost,
        "saturated": ev.saturated,
    }
    for i, metrics in enumerate(verdict.metrics):
        for name, v in metrics.items():
            y[f"metric/{i}/{name}"] = v
    return c2, y


def _finish(scenario: Scenario, wp, ws0, run, c: dict, traj) -> dict:
    """A run's outputs from its final carry (and trajectory, if recorded)."""
    # A phase still active when the duration ends fails for lack of time.
    tl = timeline.expire(c["tl"], c["end_time"])
    fw = c["final_ws"]
    out = {
        "success": jnp.all(tl.status == SUCCEEDED),
        "phase_status": tl.status,
        "phase_failure": tl.failure,
        "phase_start_s": tl.start_s,
        "phase_end_s": tl.end_s,
        "phase_time_s": tl.success_s,
        "end_time_s": c["end_time"],
        "initial_pressure_bar": air_model.tank_pressure_bar(ws0.sliders.air, wp.slider.air),
        "final_pressure_bar": air_model.tank_pressure_bar(fw.sliders.air, wp.slider.air),
        "air_used_kg": fw.air_used_kg,
        "grounded": fw.sliders.grounded,
        "lost": fw.lost,
        "collision_count": fw.collision_count,
        "edge_hit_count": fw.edge_hit_count,
        "contact_event_count": fw.contact_event_count,
        "pair_contact_events": fw.pair_contact_events,
        "peak_impact_m_s": fw.peak_impact_m_s,
        "min_separation_m": fw.min_separation_m,
        "edge_event_count": fw.edge_event_count,
        "latch_root": fw.latch_root,
        "grounding_count": jnp.sum(fw.sliders.grounded).astype(jnp.int32),
        "reward_sum": c["reward_sum"],
    }
    for name, v in run.dispersion.items():
        out[f"dispersion/{name}"] = v
    if traj is not None:
        out["traj/initial_state"] = ws0.sliders.state
        for name, v in traj.items():
            out[f"traj/{name}"] = v
    return out


def rollout(scenario: Scenario, key: Key, *, record: bool = False, dtype=jnp.float32) -> dict:
    """One run of ``scenario`` (jittable, ``vmap``-able over ``key``).

    Args:
        scenario: validated scenario (static).
        key: the run's PRNG key.
        record: also return the trajectory (``traj/...``).
        dtype: float dtype (float32 for speed).

    Returns:
        dict of arrays (see the module docstring).
    """
    wp, ws0, run, k_fly, carry0 = _start(scenario, key, dtype)
    n_phases = len(scenario.phases)

    def body(c, k):
        return _step(scenario, wp, run, k_fly, c, k, record=record, dtype=dtype)

    traj = None
    if record:
        c, traj = jax.lax.scan(body, carry0, jnp.arange(scenario.n_steps))
    else:
        # Stop at the end of the run (under vmap: once every run has ended).
        def cond(kc):
            k, c = kc
            return (k < scenario.n_steps) & (c["tl"].phase < n_phases)

        def step_once(kc):
            k, c = kc
            return k + 1, body(c, k)[0]

        _, c = jax.lax.while_loop(cond, step_once, (jnp.asarray(0, jnp.int32), carry0))
    return _finish(scenario, wp, ws0, run, c, traj)


def rollout_batch(scenario: Scenario, keys: RunKeys, *, dtype=jnp.float32) -> dict:
    """``vmap(rollout)`` over ``keys`` (``record=False``), the time loop written
    out of the ``vmap``: the same runs, bit for bit, for a third of the trace.

    The loop is the one ``vmap`` makes of :func:`rollout`'s ``while_loop``
    (its predicate is per run, so JAX batches every carry: step every run
    while any is still flying, keep the new carry only where that run's own
    predicate held), written so that the step is traced once under ``vmap``.
    Batching the loop instead traces the step, then batches its program two or
    three times over to find which of the carry is batched, every nested
    ``scan`` and ``cond`` doing the same inside: that was most of a warm
    sweep's start (``docs/performance.md``, "Compile time"). Not for
    ``record=True``: ``vmap`` of the ``scan`` keeps the carry that no run
    changes unbatched, so writing it out changes float32 rounding.
    """
    wp, ws0, run, k_fly, carry0 = jax.vmap(lambda key: _start(scenario, key, dtype))(keys)
    n_phases = len(scenario.phases)
    # A finished run's step is discarded (its carry kept): the world is told,
    # so that finished runs (docked, latched, touching) do not hold the
    # batch in the full substep loop or open its contact gates.
    step = jax.vmap(lambda c, wp, run, kf, k: _step(scenario, wp, run, kf, c, k, record=False, dtype=dtype,
                                                    discard_done=True)[0],
                    in_axes=(0, 0, 0, 0, None))

    def cond(kc):
        k, c = kc
        return (k < scenario.n_steps) & jnp.any(c["tl"].phase < n_phases)

    def step_once(kc):
        k, c = kc
        live = c["tl"].phase < n_phases  # the run's own predicate (k < n_steps holds here)
        return k + 1, jax.vmap(where_tree)(live, step(c, wp, run, k_fly, k), c)

    _, c = jax.lax.while_loop(cond, step_once, (jnp.asarray(0, jnp.int32), carry0))
    return jax.vmap(lambda wp, ws0, run, c: _finish(scenario, wp, ws0, run, c, None))(wp, ws0, run, c)


def _traced_batch(scenario: Scenario, keys: RunKeys, *, dtype) -> dict:
    """:func:`rollout_batch` with the allocator traced once at the batch's shape
    (``formation.allocation.primitive.batched_trace``), not per problem and then
    batched by each ``vmap``: 2 s less of a warm sweep's trace, the rows bit for
    bit the same (``docs/performance.md``, "Monte Carlo")."""
    with batched_trace():
        return rollout_batch(scenario, keys, dtype=dtype)


_COMPILED: dict = {}


def compiled(scenario: Scenario, *, record: bool = False, dtype=jnp.float32):
    """``jit(vmap(rollout))`` for ``scenario`` (:func:`rollout_batch` without
    ``record``), cached (one compile per scenario, record flag and dtype; the
    batch size is a shape, so a new size retraces). Without ``record`` it is
    a :class:`formation.executables.Program` keyed by what it closes over
    (the scenario, every field of it: controllers, varied values, durations;
    and the dtype): a sweep loads its executable from the store
    (:meth:`formation.sweep.runner.ChunkRunner.compile`); other callers get
    the jitted function as before."""
    k = (scenario, record, jnp.dtype(dtype).name)
    if k not in _COMPILED:
        if record:
            _COMPILED[k] = jax.jit(jax.vmap(lambda key: rollout(scenario, key, record=True, dtype=dtype)))
        else:
            jitted = jax.jit(functools.partial(_traced_batch, scenario, dtype=dtype))
            _COMPILED[k] = Program("rollout-batch", jitted, (scenario, jnp.dtype(dtype).name))
    return _COMPILED[k]


def run_batch(scenario: Scenario, keys: RunKeys, *, record: bool = False, dtype=jnp.float32) -> dict[str, np.ndarray]:
    """Fly ``len(keys)`` runs of ``scenario`` at once.

    Args:
        scenario: validated scenario.
        keys: ``(R,)`` PRNG keys (e.g. :func:`run_keys`), one per run.
        record: also return trajectories (memory grows with ``R x T``).
        dtype: float dtype of the simulation.

    Returns:
        dict name -> NumPy array with leading axis ``R`` (names in the module
        docstring; ``dispersion/<path>`` holds the sampled values per run).
    """
    out = compiled(scenario, record=record, dtype=dtype)(keys)
    return {k: np.asarray(v) for k, v in jax.device_get(out).items()}


def run_one(scenario: Scenario, key: Key, *, record: bool = False, dtype=jnp.float32) -> dict[str, np.ndarray]:
    """One run (``run_batch`` with ``R = 1``, the run axis removed)."""
    out = run_batch(scenario, jnp.asarray(key)[None], record=record, dtype=dtype)
    return {k: v[0] for k, v in out.items()}


def failure_name(code: int) -> str:
    """Readable name of a failure code."""
    try:
        return Failure(int(code)).name.lower()
    except ValueError:
        return f"code {int(code)}"

