"""One chunk of a sweep: scenario + overrides -> padded batched rollout -> columns.

Promises:

* :func:`prepare` builds the sweep's :class:`~formation.scenario.Scenario`
  from the scenario text, the ``--vary`` overrides and ``--policy``, and
  raises ``ValueError`` naming the offending argument.
* :class:`ChunkRunner` flies runs ``start <= i < stop`` with
  :func:`formation.rollout.run_batch`, the chunk padded (by repeating its last
  run) to the sweep's one batch size, so a sweep compiles one shape; the
  padding rows are dropped. Run ``i`` always uses
  ``fold_in(PRNGKey(seed), i)``.
* :func:`get_runner` caches one runner (one compiled function) per sweep per
  process: a Ray worker compiles once however many chunks it runs.
* :meth:`ChunkRunner.compile` (and a runner's first chunk where it was not
  called) loads the chunk program from the executable store
  (:mod:`formation.executables`) without tracing it where the store has it,
  and stores it after a compile otherwise; the columns are the same bit for
  bit either way (``tests/test_executables.py``).
* :func:`to_columns` is the results schema (``docs/sweeps.md``).
"""

from __future__ import annotations

import re
import threading
import time

import jax
import jax.numpy as jnp
import numpy as np

from formation.cache import collector_paused, enable_compilation_cache
from formation.rollout import compiled, failure_name, run_batch
from formation.scenario import ScenarioError, from_dict
from formation.scenario.loader import parse_toml
from formation.sweep.spec import SweepSpec, run_keys
from formation.sweep.store import atomic_write_table, columns_to_table
from formation.sweep.vary import apply_overrides, blame, parse_override
from formation.tasks import SUCCEEDED

_SCENARIOS: dict = {}
_RUNNERS: dict = {}
_BRACKET_SELECT = re.compile(r"^(agents|phases)\[(\d+)\]\.")


def _normalise(text: str) -> str:
    """Accept the result-column spelling ``agents[1].x`` as ``agents.1.x``."""
    return _BRACKET_SELECT.sub(lambda m: f"{m.group(1)}.{m.group(2)}.", text.strip())


def prepare(spec: SweepSpec):
    """The validated scenario of a sweep (cached per process).

    Raises:
        ValueError: a bad scenario, ``--vary`` or ``--policy``, naming it.
    """
    key = (spec.scenario_text, spec.scenario_source, spec.scenario_name, spec.vary, spec.policy)
    if key in _SCENARIOS:
        return _SCENARIOS[key]
    overrides = tuple(parse_override(_normalise(v)) for v in spec.vary)
    doc = parse_toml(spec.scenario_text, spec.scenario_source)
    doc, touched = apply_overrides(doc, overrides)
    if spec.policy is not None:
        for agent in doc.get("agents", []) if isinstance(doc.get("agents"), list) else []:
            if isinstance(agent, dict):
                agent["controller"] = spec.policy
        for phase in doc.get("phases", []) if isinstance(doc.get("phases"), list) else []:
            if isinstance(phase, dict):
                phase.pop("controllers", None)
    try:
        scenario = from_dict(doc, source=spec.scenario_source, default_name=spec.scenario_name)
    except ScenarioError as exc:
        culprit = blame(exc.field, touched)
        if culprit is not None:
            raise ValueError(f"--vary {culprit.text!r}: {exc}") from None
        if spec.policy is not None and ".controller" in exc.field:
            raise ValueError(f"--policy {spec.policy!r}: {exc}") from None
        raise
    _SCENARIOS[key] = scenario
    return scenario


class ChunkRunner:
    """Flies chunks of one sweep (one compiled batch shape)."""

    def __init__(self, spec: SweepSpec):
        if spec.x64 != bool(jax.config.jax_enable_x64):
            jax.config.update("jax_enable_x64", spec.x64)
        self.spec = spec
        self.scenario = prepare(spec)
        self.batch = spec.batch_size
        self._lock = threading.Lock()
        self._ready = False  # compile() ran (here, or on a Ray worker's first chunk)

    def compile(self) -> dict[str, tuple[float, float]]:
        """Compile the sweep's batched rollout now (ahead of time), so that the
        wait can be shown apart from the flying; the chunks then reuse it.

        The executable store (:mod:`formation.executables`) is asked first:
        on a hit the chunk program is loaded without tracing or lowering it
        and every chunk (from every thread) calls that one executable.

        Returns ``{stage: (wall s, CPU s)}``: ``load`` on a store hit, else
        ``trace``, ``lower`` and ``compile`` (XLA's compile, or loading the
        executable from the persistent cache when it is warm; the compile
        is then stored)."""
        with self._lock:
            return self._compile()

    def _compile(self) -> dict[str, tuple[float, float]]:
        keys = run_keys(self.spec.seed, np.zeros(self.batch, np.int64))
        program = compiled(self.scenario, dtype=jnp.float32)
        times = {}
        w, c = time.perf_counter(), time.process_time()
        store_key = program.key((keys,))
        if store_key is not None and program.load(store_key):
            times["load"] = (time.perf_counter() - w, time.process_time() - c)
            self._ready = True
            return times
        # The collector off while the program is traced and lowered, as the
        # env's first step (docs/performance.md, "Monte Carlo").
        stage = program
        with collector_paused():
            for name, advance in (("trace", lambda f: f.trace(keys)), ("lower", lambda t: t.lower()),
                                  ("compile", lambda lo: program.compile(lo, store_key))):
                w, c = time.perf_counter(), time.process_time()
                stage = advance(stage)
                times[name] = (time.perf_counter() - w, time.process_time() - c)
        self._ready = True
        return times

    def __call__(self, start: int, stop: int, *, record: bool = False) -> dict[str, np.ndarray]:
        """Columns of runs ``start <= i < stop`` (``stop - start <= batch_size``)."""
        ids = np.arange(start, stop, dtype=np.int64)
        return self.run_ids(ids, record=record)

    def run_ids(self, ids: np.ndarray, *, record: bool = False) -> dict[str, np.ndarray]:
        n = len(ids)
        if not 1 <= n <= self.batch and not record:
            raise ValueError(f"a chunk holds 1..{self.batch} runs, got {n}")
        if not record and not self._ready:  # a Ray worker's first chunk: load from the store or compile
            with self._lock:
                if not self._ready:
                    self._compile()
        padded = ids if record else np.concatenate([ids, np.full(self.batch - n, ids[-1], ids.dtype)])
        out = run_batch(self.scenario, run_keys(self.spec.seed, padded), record=record, dtype=jnp.float32)
        out = {k: v[:n] for k, v in out.items()}
        return out if record else to_columns(self.scenario, self.spec.seed, ids, out)


def get_runner(spec: SweepSpec) -> ChunkRunner:
    """The cached :class:`ChunkRunner` of a sweep in this process."""
    key = spec.digest()
    if key not in _RUNNERS:
        enable_compilation_cache()  # a Ray worker or a resumed sweep loads the compile from disk
        _RUNNERS.clear()  # one sweep at a time per process: free the old compile
        _RUNNERS[key] = ChunkRunner(spec)
    return _RUNNERS[key]


def param_column(scenario, path: str) -> str:
    """The results column of a dispersed value: agents and phases by name, the
    rest as written in the TOML file, so it is also a valid ``--vary`` NAME.

    ``agents[0].position_m[1]`` -> ``param.agents.chaser.position_m[1]``.
    """
    names = {"agents": scenario.agent_names, "phases": tuple(p.name for p in scenario.phases)}

    def by_name(m):
        return f"{m.group(1)}.{names[m.group(1)][int(m.group(2))]}."

    return "param." + _BRACKET_SELECT.sub(by_name, path)


def to_columns(scenario, seed: int, ids: np.ndarray, out: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Flatten :func:`formation.rollout.run_batch` outputs to 1-D result columns.

    Args:
        scenario: the sweep's scenario (phase and agent names).
        seed: the sweep's seed.
        ids: ``(R,)`` run ids.
        out: ``run_batch`` outputs with leading axis ``R``.

    Returns:
        column name -> ``(R,)`` array (see ``docs/sweeps.md`` for the schema).
    """
    # ``reward_sum`` (an RL signal) is left out: its float32 sum differs in the
    # last bits between batch sizes (XLA vectorizes it differently), and rows
    # must be identical whatever the chunk size (docs/sweeps.md).
    r = len(ids)
    cols: dict[str, np.ndarray] = {
        "run_id": np.asarray(ids, np.int64),
        "seed": np.full(r, seed, np.int64),
    }
    for k, v in out.items():
        if k.startswith("dispersion/"):
            cols[param_column(scenario, k[len("dispersion/"):])] = np.asarray(v, np.float64)
    cols["success"] = np.asarray(out["success"], bool)
    end = np.asarray(out["end_time_s"], np.float64)
    cols["time_to_success_s"] = np.where(cols["success"], end, np.nan)
    cols["end_time_s"] = end
    status = np.asarray(out["phase_status"])
    failure = np.asarray(out["phase_failure"])
    reason = np.full(r, "", dtype=object)
    for p, ph in enumerate(scenario.phases):
        pre = f"phase.{ph.name}."
        cols[pre + "success"] = status[:, p] == SUCCEEDED
        cols[pre + "reached"] = status[:, p] != 0
        cols[pre + "failure"] = np.asarray([failure_name(c) if c else "" for c in failure[:, p]], dtype=object)
        cols[pre + "time_s"] = np.asarray(out["phase_time_s"][:, p], np.float64)
        cols[pre + "start_s"] = np.asarray(out["phase_start_s"][:, p], np.float64)
        cols[pre + "end_s"] = np.asarray(out["phase_end_s"][:, p], np.float64)
        failed_here = (failure[:, p] != 0) & (reason == "")
        for i in np.flatnonzero(failed_here):
            reason[i] = f"{ph.name}: {failure_name(failure[i, p])}"
    cols["failure_reason"] = reason
    cc = np.asarray(out["collision_count"], np.int64)
    cols["collisions"] = cc.sum(axis=1) // 2  # each pair impulse counts on both agents
    cols["groundings"] = np.asarray(out["grounding_count"], np.int64)
    cols["edge_hits"] = np.asarray(out["edge_hit_count"], np.int64).sum(axis=1)
    # Contact that counts: touches that began (each pair once), the hardest
    # one's approach speed and the closest approach of any pair.
    pair_events = np.asarray(out["pair_contact_events"], np.int64)
    cols["contact_events"] = np.triu(pair_events, 1).sum(axis=(1, 2))
    cols["peak_impact_m_s"] = np.asarray(out["peak_impact_m_s"], np.float64).max(axis=(1, 2))
    sep = np.asarray(out["min_separation_m"], np.float64).min(axis=(1, 2))
    cols["min_separation_m"] = np.where(np.isfinite(sep), sep, np.nan)  # one agent: no pair
    cols["edge_events"] = np.asarray(out["edge_event_count"], np.int64).sum(axis=1)
    per_agent = (
        ("air_used_kg", "air_used_kg", np.float64),
        ("initial_pressure_bar", "initial_pressure_bar", np.float64),
        ("final_pressure_bar", "final_pressure_bar", np.float64),
        ("grounded", "grounded", bool),
        ("lost", "lost", bool),
        ("collisions", "collision_count", np.int64),
        ("edge_hits", "edge_hit_count", np.int64),
        ("contact_events", "contact_event_count", np.int64),
        ("edge_events", "edge_event_count", np.int64),
    )
    for col, key, dtype in per_agent:
        v = np.asarray(out[key])
        for a, name in enumerate(scenario.agent_names):
            cols[f"{col}.{name}"] = v[:, a].astype(dtype)
    return cols


def record_runs(spec: SweepSpec, ids, path, meta: dict) -> None:
    """Re-fly runs ``ids`` with ``record=True`` and write their trajectories.

    The file has one row per (run, control step, agent); step 0 is the initial
    state (``docs/sweeps.md``). The same keys give the same runs as the sweep.
    """
    runner = ChunkRunner(spec)
    ids = np.asarray(ids, np.int64)
    out = runner.run_ids(ids, record=True)
    atomic_write_table(columns_to_table(trajectory_columns(runner.scenario, ids, out), meta), path)


def trajectory_columns(scenario, ids: np.ndarray, out: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Long-format trajectory columns from recorded ``run_batch`` outputs."""
    r, t, a = out["traj/state"].shape[:3]
    state = np.concatenate([out["traj/initial_state"][:, None], out["traj/state"]], axis=1)  # (R, T+1, A, 6)
    time = np.concatenate([np.zeros((r, 1)), out["traj/time_s"]], axis=1)
    pres = np.concatenate([out["initial_pressure_bar"][:, None], out["traj/pressure_bar"]], axis=1)
    shape = (r, t + 1, a)
    rep = lambda x: np.broadcast_to(x, shape).reshape(-1)  # noqa: E731
    cols = {
        "run_id": rep(np.asarray(ids)[:, None, None]),
        "step": rep(np.arange(t + 1)[None, :, None]),
        "time_s": rep(time[:, :, None]).astype(np.float64),
        "agent": rep(np.asarray(scenario.agent_names, dtype=object)[None, None, :]),
    }
    for k, name in enumerate(("x_m", "y_m", "theta_rad", "v_x_m_s", "v_y_m_s", "r_rad_s")):
        cols[name] = state[..., k].reshape(-1).astype(np.float64)
    cols["pressure_bar"] = pres.reshape(-1).astype(np.float64)

    def after(key, fill, dtype):
        v = np.asarray(out[key])
        first = np.full((r, 1) + v.shape[2:], fill, dtype=v.dtype if fill is None else np.result_type(v.dtype, type(fill)))
        return np.concatenate([first, v], axis=1).astype(dtype)

    for key, name, fill, dtype in (
        ("traj/grounded", "grounded", False, bool),
        ("traj/lost", "lost", False, bool),
        ("traj/edge_hit", "edge_hit", False, bool),
        ("traj/saturated", "saturated", False, bool),
        ("traj/reward", "reward", np.nan, np.float64),
    ):
        cols[name] = after(key, fill, dtype).reshape(-1)
    cols["phase"] = rep(after("traj/phase", 0, np.int64)[:, :, None])
    cols["done"] = rep(after("traj/done", False, bool)[:, :, None])
    vf = after("traj/valve_open_fraction", 0.0, np.float64)  # (R, T+1, A, 8)
    for k in range(vf.shape[-1]):
        cols[f"valve_open_fraction.T{k + 1}"] = vf[..., k].reshape(-1)
    cmd = np.asarray(out["traj/command"])
    if cmd.ndim == 4:  # wrench (R, T, A, 3)
        c = after("traj/command", np.nan, np.float64)
        for k, name in enumerate(("command_f_x_n", "command_f_y_n", "command_tau_n_m")):
            cols[name] = c[..., k].reshape(-1)
    else:
        cols["command_motion"] = after("traj/command", -1, np.int64).reshape(-1)
    return cols
