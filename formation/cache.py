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
* :func:`exported_jit` also keeps the *traced and lowered* program (``jax.export``,
  serialized) in ``<cache dir>/exported``, so a warm start skips JAX's tracing
  and lowering too, which XLA's cache does not hold. The entry's name is a digest
  of everything the program depends on: the caller's name and static
  description, the ``formation`` package's source, the JAX and jaxlib versions,
  the backend and the JAX flags that change a trace. The result is the same
  program (bit for bit the same numbers as ``jax.jit(fn)``); an entry that cannot
  be read or a function that cannot be exported falls back to ``jax.jit(fn)``.
"""

from __future__ import annotations

import hashlib
import os
import warnings
from collections.abc import Callable
from pathlib import Path

ENV_VAR = "FORMATION_CACHE_DIR"
_OFF = {"off", "0", "false", "no", "none", ""}

# Compiles shorter than this are not worth a disk entry (JAX's own default is
# 1 s; the env's small jitted helpers compile in tens of milliseconds).
MIN_COMPILE_TIME_S = 0.2

_enabled_dir: Path | None = None

#: Sub-directory of the cache directory that holds the exported programs.
EXPORTED_SUBDIR = "exported"

#: JAX flags that change what a function traces to (so they key an exported program).
TRACE_FLAGS = ("jax_enable_x64", "jax_default_matmul_precision", "jax_default_prng_impl", "jax_numpy_rank_promotion", "jax_numpy_dtype_promotion")

_source_digest: str | None = None


def cache_dir() -> Path | None:
    """The directory the cache would use, or ``None`` when disabled by the user."""
    value = os.environ.get(ENV_VAR)
    if value is not None:
        return None if value.strip().lower() in _OFF else Path(value).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "formation" / "jax"


def enable_compilation_cache() -> Path | None:
    """Turn the persistent compilation cache on (see the module docstring).

    Returns:
        The directory in use, or ``None`` when the cache is off.
    """
    import jax  # here, so that importing this module (the CLI does) does not import JAX

    global _enabled_dir
    if _enabled_dir is not None:
        return _enabled_dir
    already = jax.config.jax_compilation_cache_dir
    if already:
        # The user (or JAX_COMPILATION_CACHE_DIR) chose a directory: keep it.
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
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_TIME_S)
    _enabled_dir = path
    return path


def source_digest() -> str:
    """SHA-256 of the ``formation`` package's Python source (paths and contents):
    an exported program is valid only for the code that traced it."""
    global _source_digest
    if _source_digest is None:
        root = Path(__file__).resolve().parent
        h = hashlib.sha256()
        for p in sorted(root.rglob("*.py")):
            h.update(p.relative_to(root).as_posix().encode())
            h.update(b"\0")
            h.update(p.read_bytes())
            h.update(b"\0")
        _source_digest = h.hexdigest()
    return _source_digest


def program_key(name: str, static: str) -> str:
    """The digest naming an exported program (see the module docstring)."""
    import jax
    import jaxlib

    h = hashlib.sha256()
    flags = [f"{f}={getattr(jax.config, f, None)!r}" for f in TRACE_FLAGS]
    for part in (name, static, source_digest(), jax.__version__, jaxlib.__version__, jax.default_backend(), *flags):
        h.update(str(part).encode())
        h.update(b"\0")
    return h.hexdigest()[:32]


def exported_jit(fn: Callable, name: str, static: str, arg_specs: Callable[[], tuple]) -> Callable:
    """``jax.jit(fn)``, with its traced and lowered program kept on disk.

    Args:
        fn: the function (its arguments and results are pytrees of arrays).
        name: a file-name-safe label of the function (``"env_step"``).
        static: a deterministic description of everything ``fn`` closes over
            (its configuration's ``repr``): two functions with the same name and
            ``static`` must trace to the same program.
        arg_specs: returns the arguments' ``jax.ShapeDtypeStruct`` pytrees (called
            only when the program is not on disk yet).

    Returns:
        A jitted callable of ``fn``'s signature. Without a cache directory
        (``FORMATION_CACHE_DIR=off``), or for a ``static`` holding an object's
        address (``<... at 0x...>``), it is ``jax.jit(fn)``.
    """
    import jax

    directory = enable_compilation_cache()
    if directory is None or " at 0x" in static:
        # No cache, or a description with an object's address in it (a default
        # repr): it would differ in every process, so a stored program would never
        # be found again.
        return jax.jit(fn)
    path = directory / EXPORTED_SUBDIR / f"{name}-{program_key(name, static)}.jaxexport"
    if path.is_file():
        try:
            return jax.jit(jax.export.deserialize(bytearray(path.read_bytes())).call)
        except Exception as err:  # a truncated or foreign file: export it again
            warnings.warn(f"formation: cannot read exported program {path} ({err}); tracing again", stacklevel=2)
    try:
        exp = jax.export.export(jax.jit(fn))(*arg_specs())
    except Exception as err:  # e.g. a custom call jax.export does not accept
        warnings.warn(f"formation: cannot export {name} ({err}); it is traced in every process", stacklevel=2)
        return jax.jit(fn)
    try:
        blob = exp.serialize()  # needs the flatbuffers package
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        tmp.write_bytes(blob)
        os.replace(tmp, path)  # atomic: a concurrent reader sees the whole file or none
    except (OSError, ImportError) as err:
        warnings.warn(f"formation: cannot write exported program {path} ({err})", stacklevel=2)
    return jax.jit(exp.call)
