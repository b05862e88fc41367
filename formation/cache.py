"""A persistent compilation cache for JAX, on by default for the CLI and the envs.

Promises:

* :func:`enable_compilation_cache` points JAX's persistent compilation cache at
  one directory, so that a second ``formation run`` or a second env in a new
  process loads the compiled step instead of compiling it again (the compile is
  most of the time to a first step: ``docs/performance.md``).
* Where: ``$FORMATION_CACHE_DIR`` if set; else ``$XDG_CACHE_HOME/formation/jax``;
  else ``~/.cache/formation/jax``. ``FORMATION_CACHE_DIR=off`` (or ``0``,
  ``false``, ``none``, empty) disables it.
* It never overrides a cache directory the user already gave JAX
  (``JAX_COMPILATION_CACHE_DIR`` or ``jax.config.update``), is idempotent, and a
  directory that cannot be created leaves the cache off with a warning rather
  than failing the run.
* A cache directory that is moved, copied or mounted at another path stays
  warm where JAX runs on the CPU only (no accelerator plugin installed): JAX's
  GPU caches are then left off (``jax_persistent_cache_enable_xla_caches =
  "none"``, unless the user set it), since their path, inside the cache
  directory, is part of every key (``docs/performance.md``, "Compile time").
* It does not import JAX itself when JAX is not imported yet (the CLI, before
  a command's body runs): it then sets JAX's own environment variables
  (``JAX_COMPILATION_CACHE_DIR`` and the two options below), which JAX reads
  when it is imported, so that a command that stops at bad input stops before
  JAX's import (1.3-1.7 s of CPU). Child processes (Ray workers started
  locally, a pytest child) inherit them, and with them the same cache.
* A minimum compile time the user set (``JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS``)
  is kept; otherwise it is :data:`MIN_COMPILE_TIME_S`.
* JAX's cache keeps only XLA's compiled code, keyed by the lowered program,
  so a warm start would still trace and lower; :mod:`formation.executables`
  keeps, inside the same directory, an index keyed without tracing that lets
  the env adapter's ``reset`` and ``step`` load their entries directly
  (``FORMATION_EXECUTABLE_STORE=off`` turns that index off alone;
  ``docs/performance.md``, "Compile time").
* :func:`collector_paused` keeps Python's cyclic collector off for a trace and
  lowering (the env's first step, a sweep's chunk program), then restores it
  as it was.
"""

from __future__ import annotations

import contextlib
import gc
import os
import sys
import warnings
from pathlib import Path

ENV_VAR = "FORMATION_CACHE_DIR"
_OFF = {"off", "0", "false", "no", "none", ""}

# Compiles shorter than this are not worth a disk entry (JAX's own default is
# 1 s; the env's small jitted helpers compile in tens of milliseconds).
MIN_COMPILE_TIME_S = 0.2

_enabled_dir: Path | None = None

#: JAX's option that puts XLA's GPU kernel and autotuning caches inside the
#: cache directory; their path joins every compile's key, on the CPU too.
XLA_CACHES_OPTION = "jax_persistent_cache_enable_xla_caches"
#: JAX's options this module sets, by their config names (each also read by
#: JAX from the upper-cased environment variable when it is imported).
DIR_OPTION = "jax_compilation_cache_dir"
MIN_TIME_OPTION = "jax_persistent_cache_min_compile_time_secs"


def _accelerator_plugin_installed() -> bool:
    """Whether JAX may find a GPU or TPU: a PJRT plugin in the ``jax_plugins``
    namespace (the CUDA and ROCm plugins) or libtpu is installed. (Not a scan
    of every package's entry points: 0.05-0.3 s of a start.)"""
    import importlib.util

    return any(importlib.util.find_spec(name) is not None for name in ("jax_plugins", "libtpu"))


def _keys_keep_path() -> bool:
    """Whether JAX's GPU caches stay as they are: the user's choice, or a
    GPU/TPU whose autotuning cache is worth a path in the key."""
    return XLA_CACHES_OPTION.upper() in os.environ or _accelerator_plugin_installed()


def switched_off(value: str | None) -> bool:
    """Whether an environment variable's value turns a switch off (``off``,
    ``0``, ``false``, ``no``, ``none`` or empty, any case; unset is not off).
    The cache's and the executable store's switches read alike."""
    return value is not None and value.strip().lower() in _OFF


def cache_dir() -> Path | None:
    """The directory the cache would use, or ``None`` when disabled by the user."""
    value = os.environ.get(ENV_VAR)
    if value is not None:
        return None if switched_off(value) else Path(value).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "formation" / "jax"


def enable_compilation_cache() -> Path | None:
    """Turn the persistent compilation cache on (see the module docstring).

    Returns:
        The directory in use, or ``None`` when the cache is off.
    """
    global _enabled_dir
    if _enabled_dir is not None:
        return _enabled_dir
    jax = sys.modules.get("jax")
    # The user (or JAX_COMPILATION_CACHE_DIR) chose a directory: keep it.
    already = jax.config.jax_compilation_cache_dir if jax is not None else os.environ.get(DIR_OPTION.upper())
    if already:
        _enabled_dir = Path(already)
        return _enabled_dir
    path = cache_dir()
    if path is None:
        return None
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        warnings.warn(f"formation: compilation cache off, cannot create {path} ({err}); set {ENV_VAR}", stacklevel=2)
        return None
    options = {DIR_OPTION: str(path)}
    if MIN_TIME_OPTION.upper() not in os.environ:
        options[MIN_TIME_OPTION] = MIN_COMPILE_TIME_S
    if not _keys_keep_path():
        options[XLA_CACHES_OPTION] = "none"
    for name, value in options.items():
        if jax is not None:
            jax.config.update(name, value)
        else:  # read by JAX when it is imported
            os.environ[name.upper()] = str(value)
    _enabled_dir = path
    return path


@contextlib.contextmanager
def collector_paused():
    """Python's cyclic collector off inside the block, then on again if it was.

    Tracing and lowering a large program makes millions of short-lived objects,
    so the collector runs hundreds of times, each pass over JAX's whole heap:
    off meanwhile, the env's first trace and lowering take 0.85-0.94x of the
    CPU and a sweep's chunk program about 0.5 s less (``docs/performance.md``).
    """
    collecting = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if collecting:
            gc.enable()
