"""The persistent compilation cache: where it goes, how it is turned off, and
that a compile really lands on disk (in a fresh process, so the suite's own
JAX configuration is untouched)."""

import os
import subprocess
import sys
from pathlib import Path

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


def test_compile_lands_in_cache(tmp_path):
    script = (
        "import jax, jax.numpy as jnp\n"
        "from formation.cache import enable_compilation_cache, MIN_COMPILE_TIME_S\n"
        "import formation.cache as c; c.MIN_COMPILE_TIME_S = 0.0\n"
        "d = enable_compilation_cache()\n"
        "jax.config.update('jax_persistent_cache_min_compile_time_secs', 0.0)\n"
        "jax.jit(lambda x: jnp.sin(x) * 3.0 + x)(jnp.arange(7.0)).block_until_ready()\n"
        "print(d)\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env[cache.ENV_VAR] = str(tmp_path / "jaxcache")
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True)
    assert Path(out.stdout.strip()) == tmp_path / "jaxcache"
    assert any((tmp_path / "jaxcache").iterdir()), "no compiled entry written"
