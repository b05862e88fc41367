"""The persistent compilation cache: where it goes, how it is turned off, and
that a compile really lands on disk (in a fresh process, so the suite's own
JAX configuration is untouched)."""

import os
import subprocess
import sys

import pytest

from formation import cache


def test_cache_dir_follows_env_var(monkeypatch, tmp_path):
    monkeypatch.setenv(cache.ENV_VAR, str(tmp_path / "c"))
    assert cache.cache_dir() == tmp_path / "c"


@pytest.mark.parametrize("value", ["off", "0", "False", "none", ""])
def test_cache_can_be_disabled(monkeypatch, value):
    monkeypatch.setenv(cache.ENV_VAR, value)
    assert cache.cache_dir() is None


def test_cache_dir_defaults_to_user_cache(monkeypatch, tmp_path):
    monkeypatch.delenv(cache.ENV_VAR, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert cache.cache_dir() == tmp_path / "formation" / "jax"


def test_compile_lands_in_cache_and_a_moved_cache_stays_warm(tmp_path):
    # Enabled before JAX is imported (as the CLI does): through JAX's own
    # environment variables, without importing JAX.
    script = (
        "import sys\n"
        "from formation.cache import enable_compilation_cache\n"
        "import formation.cache as c; c.MIN_COMPILE_TIME_S = 0.0\n"
        "d = enable_compilation_cache()\n"
        "assert 'jax' not in sys.modules\n"
        "import jax, jax.numpy as jnp\n"
        "from jax._src import monitoring\n"
        "assert jax.config.jax_compilation_cache_dir == str(d), jax.config.jax_compilation_cache_dir\n"
        "assert jax.config.jax_persistent_cache_min_compile_time_secs == 0.0\n"
        "hits = []\n"
        "monitoring.register_event_listener(lambda e, **k: hits.append(e) if e.endswith('/cache_hits') else None)\n"
        "jax.jit(lambda x: jnp.sin(x) * 3.0 + x)(jnp.arange(7.0)).block_until_ready()\n"
        "print(d, len(hits))\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in (cache.DIR_OPTION.upper(), cache.MIN_TIME_OPTION.upper(), cache.XLA_CACHES_OPTION.upper())}
    env[cache.ENV_VAR] = str(tmp_path / "jaxcache")
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split() == [str(tmp_path / "jaxcache"), "0"]
    assert any((tmp_path / "jaxcache").iterdir()), "no compiled entry written"
    if cache._accelerator_plugin_installed():
        return  # JAX's GPU caches stay on, and their path is in the key
    # The same compile from the directory at another path: found there.
    (tmp_path / "jaxcache").rename(tmp_path / "moved")
    env[cache.ENV_VAR] = str(tmp_path / "moved")
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True)
    where, hits = out.stdout.split()
    assert where == str(tmp_path / "moved") and int(hits) > 0, out.stdout
