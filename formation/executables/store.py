"""The executable store's entries and :class:`Program` (:mod:`formation.executables`).

Promises:

* Where: ``executables/`` inside the directory of JAX's persistent compilation
  cache (:mod:`formation.cache`), on wherever that cache is on and is a local
  directory. ``FORMATION_CACHE_DIR=off`` turns it off with the cache, and
  ``FORMATION_EXECUTABLE_STORE=off`` (or ``0``, ``false``, ``no``, ``none``,
  empty) turns off the store alone; a path there puts the store in that
  directory instead (its entries still name JAX's cache entries).
* It never serializes an executable. An entry is a small pickle of what JAX's
  ``jax.experimental.serialize_executable`` pickles (the unloaded executable's
  shardings, avals, layouts and pytrees) with the XLA executable itself replaced
  by the *key of JAX's own persistent-cache entry* of that compile; a load
  deserializes that entry exactly as a persistent-cache hit does. The entry is
  written only when the compile just read or wrote that persistent-cache entry
  (:func:`_install_recorder` sees JAX's read and write of it), so the bytes are
  always those JAX serialized from a fresh compile: serializing an executable
  that was itself loaded from the cache drops kernels on jax 0.10 (``NOT_FOUND:
  Function ... not found`` at its first call), the reason an earlier store was
  removed.
* Writes go to a temporary file in the store, then ``os.replace``: a reader
  sees a whole entry or none, and processes writing the same key (xdist
  workers) each replace it whole. An entry carries a checksum; a corrupt,
  truncated or unreadable one is ignored (one warning per process) and
  rewritten by the compile that follows. A load that fails for any reason
  (the persistent entry evicted, a version mismatch the key did not catch)
  leaves the program to trace and compile as without the store.
* :class:`Program` is a jitted function with, after a load, its executable:
  calls go to the loaded executable (its C++ dispatch) and fall back to the
  jitted function for arguments it was not compiled for; everything else
  (``trace``, ``lower``, ...) is the jitted function's.
* ``Program.compile(..., defer_write=True)`` (the adapter's step) takes JAX's
  persistent-cache write off the path to the first call: JAX computes its key
  and misses as usual, but its write of the freshly compiled executable is
  handed to a background thread that starts with the program's second call
  (so after its first call's caller has had the outputs: serializing and
  compressing hold the GIL for about 0.45 s of CPU, ``docs/performance.md``,
  "A cold compile") or at exit. It writes the same bytes under
  the same key as JAX would (``executable.serialize()``, JAX's own framing
  and compression), atomically (a temporary file, then ``os.replace``), and
  only then the store's entry naming it. A process that ends first waits
  for the write at exit (so a cold start that exits at once still leaves a
  warm cache); one killed meanwhile leaves at most a temporary file, never
  a partial entry. Where JAX's cache is not a plain local directory without
  eviction, nothing is deferred; where JAX would not write the entry (a
  short compile, host callbacks), nothing is written.
"""

from __future__ import annotations

import atexit
import functools
import hashlib
import io
import os
import pickle
import threading
from pathlib import Path

import jax

from formation import cache as cache_mod
from formation.executables.key import FORMAT, _warn_once, program_key

ENV_VAR = "FORMATION_EXECUTABLE_STORE"
#: The store's folder inside JAX's persistent cache directory.
SUBDIR = "executables"
_MAGIC = b"formation-executable\n"
#: Values of :data:`ENV_VAR` that keep the default place (any other names a directory).
_ON = {"on", "1", "true", "yes"}

_local = threading.local()


def store_dir() -> Path | None:
    """The store's directory, or ``None`` when it is off (see the module docstring)."""
    value = os.environ.get(ENV_VAR, "on").strip()
    if cache_mod.switched_off(value) or cache_mod.switched_off(os.environ.get(cache_mod.ENV_VAR)):
        return None
    jax_dir = jax.config.jax_compilation_cache_dir
    if not jax_dir or "://" in str(jax_dir) or not jax.config.jax_enable_compilation_cache:
        return None
    return Path(jax_dir) / SUBDIR if value.lower() in _ON else Path(value).expanduser()



# --- seeing JAX's persistent-cache entry of a compile --------------------------


def _install_recorder() -> bool:
    """Wrap JAX's persistent-cache read and write so that a thread inside
    :meth:`Program.compile` sees the key of the entry its compile read or wrote."""
    from jax._src import compiler

    if getattr(compiler, "_formation_recorder", False):
        return True
    read, write = getattr(compiler, "_cache_read", None), getattr(compiler, "_cache_write", None)
    if read is None or write is None:
        return False

    @functools.wraps(read)
    def cache_read(module_name, cache_key, *args, **kwargs):
        out = read(module_name, cache_key, *args, **kwargs)
        seen = getattr(_local, "seen", None)
        if seen is not None and out[0] is not None:
            seen.append(("read", cache_key))
        return out

    @functools.wraps(write)
    def cache_write(cache_key, *args, **kwargs):
        seen = getattr(_local, "seen", None)
        if seen is not None and getattr(_local, "defer", False) and not kwargs:
            # (compile_time_s, module_name, backend, executable, host_callbacks):
            # a fresh executable, just compiled by JAX's _compile_and_write_cache.
            seen.append(("deferred", cache_key, args))
            return None
        out = write(cache_key, *args, **kwargs)
        if seen is not None:
            seen.append(("write", cache_key))
        return out

    compiler._cache_read, compiler._cache_write = cache_read, cache_write
    compiler._formation_recorder = True
    return True

# --- JAX's entry, written after the first call ---------------------------------


def _plain_jax_cache():
    """JAX's persistent cache where a deferred write can be atomic (a local
    ``LRUCache`` without eviction, JAX's default), else ``None``."""
    from jax._src import compilation_cache, lru_cache

    backend = jax.devices()[0].client
    cache = compilation_cache._get_cache(backend)
    if type(cache) is not lru_cache.LRUCache or cache.eviction_enabled:
        return None
    return cache


def _write_jax_entry(cache_key: str, compile_time_s, module_name, backend, executable, host_callbacks) -> bool:
    """JAX's ``_cache_write`` of a fresh executable, with the file written
    atomically; ``True`` where the entry exists afterwards."""
    from jax._src import compilation_cache, distributed, lru_cache, monitoring

    if distributed.global_state.process_id != 0 or host_callbacks:
        return False
    if compile_time_s < jax.config.jax_persistent_cache_min_compile_time_secs:
        return False
    cache = _plain_jax_cache()
    if cache is None:
        return False
    path = cache.path / f"{cache_key}{lru_cache._CACHE_SUFFIX}"
    if path.exists():
        return True
    data = compilation_cache.combine_executable_and_time(executable.serialize(), int(compile_time_s))
    data = compilation_cache.compress_executable(data)
    if len(data) < jax.config.jax_persistent_cache_min_entry_size_bytes:
        return False
    monitoring.record_event("/jax/compilation_cache/cache_misses")
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return True


class _DeferredWrite:
    """A background thread that writes JAX's entry of one fresh compile, then
    the store's entry naming it, once :meth:`release` is called (the program's
    second call) or at exit (see the module docstring)."""

    def __init__(self, job):
        self.job, self.go, self.called = job, threading.Event(), False
        # A daemon, so that exit is not blocked before atexit releases it;
        # atexit then waits for it (its file appears whole or not at all).
        self.thread = threading.Thread(target=self._run, name="formation-cache-write", daemon=True)
        self.thread.start()
        atexit.register(self.finish)

    def _run(self):
        self.go.wait()
        try:
            self.job()
        except Exception as err:  # noqa: BLE001 - an unwritten entry only costs the next start a compile
            _warn_once("deferred", f"cannot write a compile's cache entry ({type(err).__name__}: {err})")

    def release(self):
        self.go.set()

    def finish(self):
        self.go.set()
        if self.thread.is_alive() and self.thread is not threading.current_thread():
            self.thread.join()
        atexit.unregister(self.finish)


# --- entries -------------------------------------------------------------------


def _pickler_classes():
    from jax._src.lib import _jax
    from jax._src.lib import xla_client as xc
    from jax.experimental import serialize_executable as se

    class Pickler(se._JaxPjrtPickler):
        def __init__(self, file, executable, jax_key):
            super().__init__(file)
            self.executable, self.jax_key = executable, jax_key

        def persistent_id(self, obj):
            if isinstance(obj, (xc.LoadedExecutable, _jax.Executable)):
                if obj is not self.executable:
                    raise pickle.PicklingError("an executable other than the compile's own")
                return ("jax-cache", self.jax_key)
            return super().persistent_id(obj)

    class Unpickler(se._JaxPjrtUnpickler):
        def persistent_load(self, pid):
            if pid[0] == "jax-cache":
                from jax._src import compilation_cache

                executable, _ = compilation_cache.get_executable_and_time(pid[1], None, self.backend, self.execution_devices)
                if executable is None:
                    raise LookupError(f"JAX's persistent cache has no entry {pid[1]}")
                return executable
            return super().persistent_load(pid)

    return Pickler, Unpickler


def _entry_path(directory: Path, name: str, key: str) -> Path:
    return directory / f"{name}-{key}.bin"


def _write(path: Path, payload: bytes) -> None:
    digest = hashlib.sha256(payload).digest()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    try:
        tmp.write_bytes(_MAGIC + digest + payload)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _read(path: Path) -> bytes | None:
    """The entry's payload, or ``None`` where there is none or it is damaged."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return None
    except OSError as err:
        _warn_once("unreadable", f"cannot read {path.name} ({err}); compiling")
        return None
    head = len(_MAGIC)
    payload = data[head + 32 :]
    if not data.startswith(_MAGIC) or hashlib.sha256(payload).digest() != data[head : head + 32]:
        _warn_once("corrupt", f"ignoring the damaged entry {path.name}; compiling and rewriting it")
        return None
    return payload


def save(directory: Path, name: str, key: str, compiled, jax_key: str) -> bool:
    """Write the entry of ``compiled`` (whose executable is JAX's persistent
    entry ``jax_key``); ``False`` where it cannot be stored."""
    unloaded = getattr(compiled._executable, "_unloaded_executable", None)
    if unloaded is None or compiled._params.const_args or (getattr(unloaded, "mut", None) and unloaded.mut.in_mut):
        return False
    Pickler, _ = _pickler_classes()
    args_flat, in_tree = jax.tree.flatten(compiled.args_info)
    try:
        with io.BytesIO() as file:
            Pickler(file, unloaded.xla_executable, jax_key).dump((unloaded, args_flat, compiled._no_kwargs))
            body = file.getvalue()
        payload = pickle.dumps((FORMAT, key, body, in_tree, compiled.out_tree))
        _write(_entry_path(directory, name, key), payload)
    except Exception as err:  # noqa: BLE001 - a store that cannot write only costs the next start a compile
        _warn_once("write", f"cannot store {name} ({type(err).__name__}: {err})")
        return False
    return True


def load(directory: Path, name: str, key: str):
    """The loaded ``jax.stages.Compiled`` of an entry, or ``None``."""
    path = _entry_path(directory, name, key)
    payload = _read(path)
    if payload is None:
        return None
    try:
        fmt, stored_key, body, in_tree, out_tree = pickle.loads(payload)
        if fmt != FORMAT or stored_key != key:
            return None
        _, Unpickler = _pickler_classes()
        backend = jax.devices()[0].client
        unloaded, args_flat, no_kwargs = Unpickler(io.BytesIO(body), backend).load()
        return jax.stages.Compiled(unloaded.load(), [], in_tree.unflatten(args_flat), out_tree, no_kwargs=no_kwargs)
    except LookupError:
        return None  # JAX's entry is gone (evicted or cleared): compile again
    except Exception as err:  # noqa: BLE001 - any failure means: compile as without the store
        _warn_once("load", f"cannot load {path.name} ({type(err).__name__}: {err}); compiling")
        return None

# --- programs ------------------------------------------------------------------


class Program:
    """A jitted function whose executable may come from the store (see the
    module docstring). ``static`` is what the traced function closes over."""

    def __init__(self, name: str, jitted, static, *, compiler_options=None, donate_argnums=()):
        self.name, self.jitted, self.static = name, jitted, static
        self.compiler_options, self.donate_argnums = compiler_options, tuple(donate_argnums)
        self.loaded = None
        #: The deferred cache write of this program's compile, started by its second call.
        self.writing: _DeferredWrite | None = None

    def __getattr__(self, attr):  # trace, lower, _cache_size, ...: the jitted function's
        return getattr(self.jitted, attr)

    def __call__(self, *args):
        if self.writing is not None:
            self._count_call()
        compiled = self.loaded
        if compiled is not None:
            try:
                return compiled(*args)
            except TypeError:  # arguments it was not compiled for (checked before it runs)
                pass
        return self.jitted(*args)

    def _count_call(self):
        # The deferred cache write starts with the second call, when the first
        # one's caller has had its outputs: released as the first call
        # returned, the writer took the GIL while the caller still read them
        # (0.28 s of CPU and 1.7 s of wall on the first step, load 12).
        writing = self.writing
        if writing.called:
            self.writing = None
            writing.release()
        else:
            writing.called = True

    def key(self, args) -> str | None:
        """This program's key for arguments like ``args``, or ``None`` when the
        store is off or the key cannot be made (the program then compiles as
        without the store)."""
        if store_dir() is None or not _install_recorder():
            return None
        try:
            return program_key(self.name, self.static, args, compiler_options=self.compiler_options, donate_argnums=self.donate_argnums)
        except Exception:  # noqa: BLE001 - no key only costs a compile
            return None

    def stored(self, key: str | None) -> bool:
        """Whether the store has an entry (read or not) for ``key``."""
        directory = store_dir()
        return key is not None and directory is not None and _entry_path(directory, self.name, key).is_file()

    def load(self, key: str | None) -> bool:
        """Load this program's stored executable for ``key``; ``True`` on a hit."""
        directory = store_dir()
        if key is None or directory is None:
            return False
        compiled = load(directory, self.name, key)
        if compiled is not None:
            self.loaded = compiled
        return compiled is not None

    def compile(self, lowered, key: str | None, *, defer_write: bool = False):
        """``lowered.compile()``, stored under ``key`` when JAX's persistent
        cache read or wrote this compile's entry; with ``defer_write``, JAX's
        write of a fresh compile and the store's entry are written from the
        program's second call on, or at exit (see the module docstring)."""
        if key is None:
            return lowered.compile()
        _local.seen = seen = []
        _local.defer = defer_write and _plain_jax_cache() is not None
        try:
            compiled = lowered.compile()
        finally:
            _local.seen, _local.defer = None, False
        directory = store_dir()
        if len(seen) == 1 and seen[0][0] == "deferred":
            _, jax_key, args = seen[0]
            name = self.name

            def job():
                if _write_jax_entry(jax_key, *args) and directory is not None:
                    save(directory, name, key, compiled, jax_key)

            self.writing = _DeferredWrite(job)
        elif directory is not None and len(seen) == 1:
            save(directory, self.name, key, compiled, seen[0][1])
        return compiled

