"""How JAX launches the adapter's CPU programs: on a pool thread, or on the caller's.

Promises:

* :func:`sync_dispatch` switches JAX's CPU client to synchronous dispatch
  (JAX's ``jax_cpu_enable_async_dispatch`` set to False): every CPU program
  then runs on the thread that calls it, and the call returns when it has
  run. It takes effect only before JAX's CPU backend starts (JAX reads the
  option once, when it makes the client), and returns whether it did: False,
  and nothing changed, once any JAX computation or ``jax.devices()`` has run.
* Results are the same bits either way (the same executables; only the
  thread that runs them changes), and the executable store keys both alike.
* :func:`prefer_sync_for_envs`, which the PettingZoo adapter's constructor
  calls, turns synchronous dispatch on where JAX has not started yet, unless
  ``FORMATION_CPU_DISPATCH=async`` is set (``docs/env.md``, "How the adapter
  is fast"). Where JAX has started, nothing changes: a process that ran JAX
  first keeps the dispatch it chose.

Why: by default XLA:CPU's client hands each launch to its pool (async
dispatch), unless HLO cost analysis counts the program under 1,000 flops.
The adapter's step is far over that, so every ``ParallelEnv.step`` pays two
cross-thread wake-ups (the pool thread to run the program, the caller to
read its outputs) and the pool threads' spinning after it, more so on a
loaded machine. Its program already runs thunk after thunk on one thread
(no buffer over 512 bytes), so running it on the caller's thread costs
nothing. Async dispatch only helps a caller that queues work and does
something else before reading the results, which a PettingZoo loop does
not do (``docs/performance.md``, "The PettingZoo step").
"""

from __future__ import annotations

import os

import jax

#: JAX's option (``jax._src.xla_bridge``) read when the CPU client is made.
ASYNC_DISPATCH_OPTION = "jax_cpu_enable_async_dispatch"

#: ``async`` keeps JAX's default for a process that builds a PettingZoo env
#: first; ``sync`` (or unset) lets the adapter choose synchronous dispatch.
ENV_VAR = "FORMATION_CPU_DISPATCH"
CHOICES = ("sync", "async")


def backends_started() -> bool:
    """Whether JAX has made its backends (then the dispatch mode is fixed)."""
    from jax._src import xla_bridge  # private: JAX has no public test for it

    return xla_bridge.backends_are_initialized()


def sync_dispatch() -> bool:
    """Run JAX's CPU programs on the calling thread, for this process.

    Call it before the first JAX computation (before the first ``reset``).
    Returns True where it took effect (or synchronous dispatch was already
    on), False where JAX's backends had already started and nothing changed.
    """
    if backends_started():
        return not jax.config.read(ASYNC_DISPATCH_OPTION)
    jax.config.update(ASYNC_DISPATCH_OPTION, False)
    return True


def prefer_sync_for_envs() -> bool:
    """The PettingZoo adapter's default: synchronous dispatch if JAX has not
    started and ``$FORMATION_CPU_DISPATCH`` is not ``async``.

    Why a default: a PettingZoo step is synchronous by contract (it returns
    NumPy dicts, so nothing can overlap it), and a script usually builds its
    env before any other JAX work. At idle the step took 283 / 351 / 437 us
    (goto / docking / rendezvous, wrench) synchronous against 313 / 485 / 443
    us asynchronous, and 20-30 % less CPU (``docs/performance.md``, "The
    PettingZoo step"). Returns whether synchronous dispatch is on.
    """
    choice = os.environ.get(ENV_VAR, "sync").strip().lower() or "sync"
    if choice not in CHOICES:
        raise ValueError(f"{ENV_VAR}={os.environ[ENV_VAR]!r}: expected one of {', '.join(CHOICES)}")
    if choice == "async":
        return not jax.config.read(ASYNC_DISPATCH_OPTION)
    return sync_dispatch()
