"""Versioned environment names and their PettingZoo registration.

Promises:

* Every bundled scenario ``<name>_v<k>`` (``scenarios/*.toml``) is an
  environment of the same name: ``make_env("docking_v1")`` is
  ``parallel_env(scenario="docking_v1")``. The version is the scenario's: a
  scenario file that changes meaning gets a new version, and so does its env.
* :func:`register_pettingzoo` registers each as ``formation/<name>`` in
  PettingZoo's parallel registry (PettingZoo 1.27 has
  ``pettingzoo.register``; it normalizes ``_v1`` to ``-v1``), so
  ``pettingzoo.make("parallel", "formation/docking_v1", action_mode="motion")``
  works. It does nothing on a PettingZoo without a registry.
"""

from __future__ import annotations

import warnings

from formation.scenario import bundled_names

NAMESPACE = "formation"
ENTRY_POINT = "formation.env.parallel:parallel_env"


def env_names() -> tuple[str, ...]:
    """The versioned names of the bundled environments."""
    return bundled_names()


def make_env(name: str, **options):
    """The PettingZoo parallel env of a versioned name (or any scenario path)."""
    from formation.env.parallel import parallel_env  # PettingZoo, imported on use

    return parallel_env(scenario=name, **options)


def register_pettingzoo() -> tuple[str, ...]:
    """Register every bundled environment with PettingZoo; returns the ids
    (empty if this PettingZoo has no ``register``)."""
    try:
        from pettingzoo import register
    except ImportError:
        return ()
    ids = []
    for name in env_names():
        env_id = f"{NAMESPACE}/{name}"
        with warnings.catch_warnings():  # re-registering the same spec warns "Overriding"
            warnings.simplefilter("ignore")
            register("parallel", env_id, entry_point=ENTRY_POINT, kwargs={"scenario": name})
        ids.append(env_id)
    return tuple(ids)
