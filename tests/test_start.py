"""What a new process pays before its first ``ParallelEnv.step``
(``docs/performance.md``, "Compile time"): ``import formation`` loads no JAX,
and building the adapter's kernels and tracing ``reset`` traces the
functional env's ``reset`` once (the packed layout is read off that trace,
not traced for again). Traces only: nothing here compiles."""

import subprocess
import sys

import jax

from formation.env import FormationEnv, make_config, parallel

#: Traces of ``FormationEnv.reset`` that building the kernels and tracing the
#: adapter's reset may cost (the packed layout comes from that one trace).
RESET_TRACES = 1


def test_import_formation_loads_no_jax():
    script = "import sys, formation; print(sorted(m for m in ('jax', 'jaxlib', 'pettingzoo') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_adapter_reset_traces_the_env_reset_once(monkeypatch):
    core = FormationEnv("goto_v1", make_config(action_mode="duty"))
    calls = []
    real = FormationEnv.reset

    def counted(self, key, params=None):
        calls.append(1)  # runs once per trace (the kernels are jitted)
        return real(self, key, params)

    monkeypatch.setattr(FormationEnv, "reset", counted)
    reset_fn, _, _ = parallel.kernels.__wrapped__(core)  # fresh kernels, not the shared cache
    reset_fn.trace(jax.random.PRNGKey(0), core.default_params())
    assert len(calls) == RESET_TRACES, f"{len(calls)} traces of FormationEnv.reset"
