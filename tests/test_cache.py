"""The persistent compilation cache: where it goes, how it is turned off, and
that a compile really lands on disk (in a fresh process, so the suite's own
JAX configuration is untouched)."""

import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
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



def _loop(key, x):
    """A loop with random draws: what the env's programs are made of."""

    def body(c, k):
        return c * 0.99 + jnp.sin(c) * jax.random.normal(k, c.shape, c.dtype), c.sum()

    return jax.lax.scan(body, x, jax.random.split(key, 50))


def _specs():
    return jax.eval_shape(jax.random.PRNGKey, 0), jax.ShapeDtypeStruct((7,), jnp.float32)


@pytest.fixture
def export_dir(monkeypatch, tmp_path):
    """``exported_jit`` writes under ``tmp_path`` (the suite's XLA cache is kept)."""
    monkeypatch.setattr(cache, "enable_compilation_cache", lambda: tmp_path)
    return tmp_path / cache.EXPORTED_SUBDIR


def _check_equal(fn):
    key, x = jax.random.PRNGKey(3), jnp.linspace(-1.0, 1.0, 7, dtype=jnp.float32)
    for got, want in zip(fn(key, x), jax.jit(_loop)(key, x)):
        np.testing.assert_array_equal(np.asarray(got), np.asarray(want))


@pytest.mark.exported
def test_exported_program_is_stored_reused_and_equal(export_dir):
    """The first call exports and stores the program, the second loads it (the
    file is not written again); both give bit for bit the numbers of
    ``jax.jit``; another static description is another program."""
    _check_equal(cache.exported_jit(_loop, "loop", "config-a", _specs))
    (path,) = export_dir.glob("loop-*.jaxexport")
    stamp = path.stat().st_mtime_ns
    never = lambda: pytest.fail("a stored program was traced again")  # noqa: E731
    _check_equal(cache.exported_jit(_loop, "loop", "config-a", never))
    assert path.stat().st_mtime_ns == stamp
    cache.exported_jit(_loop, "loop", "config-b", _specs)
    assert len(list(export_dir.glob("loop-*.jaxexport"))) == 2


@pytest.mark.exported
def test_unreadable_exported_program_is_exported_again(export_dir):
    cache.exported_jit(_loop, "loop", "config-a", _specs)
    (path,) = export_dir.glob("loop-*.jaxexport")
    path.write_bytes(b"not a program")
    with pytest.warns(UserWarning, match="cannot read exported program"):
        fn = cache.exported_jit(_loop, "loop", "config-a", _specs)
    _check_equal(fn)
    assert path.read_bytes() != b"not a program"


def test_without_cache_dir_it_is_plain_jit(monkeypatch):
    monkeypatch.setattr(cache, "enable_compilation_cache", lambda: None)
    _check_equal(cache.exported_jit(_loop, "loop", "config-a", lambda: pytest.fail("exported without a cache")))


@pytest.mark.exported
def test_description_with_an_address_is_not_stored(export_dir):
    static = f"config {object()!r}"  # '<object object at 0x...>': new in every process
    _check_equal(cache.exported_jit(_loop, "loop", static, lambda: pytest.fail("exported an unrepeatable key")))
    assert not export_dir.exists()


def test_program_key_depends_on_name_and_static():
    assert cache.program_key("f", "a") != cache.program_key("f", "b")
    assert cache.program_key("f", "a") != cache.program_key("g", "a")
    assert cache.program_key("f", "a") == cache.program_key("f", "a")
    assert len(cache.source_digest()) == 64
