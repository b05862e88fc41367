"""Environments over scenarios (``docs/env.md``).

* :class:`FormationEnv` -- the functional, batched env: ``reset(key) -> (obs,
  state)``, ``step(key, state, actions) -> (obs, state, rewards,
  terminations, truncations, info)``; jittable, ``vmap``-able; arrays with a
  leading agent axis. :class:`AutoReset` restarts finished episodes.
* :func:`parallel_env` -- the PettingZoo ``ParallelEnv`` adapter over one
  environment (NumPy dicts at the boundary).
* :class:`JaxMARLEnv` (needs ``jaxmarl``), :func:`torchrl_env` (needs
  ``torchrl``) -- the trainers' wrappers (``docs/env.md``, "Wrappers").
* :func:`env_names`, :func:`make_env`, :func:`register_pettingzoo` --
  versioned names (``docking_v1``, ...) and PettingZoo's registry.
* :func:`sync_dispatch` -- before JAX starts: run CPU programs on the
  calling thread (the adapter's step without a pool hand-off).

Imports are lazy: ``import formation.env`` does not pull in PettingZoo.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "ACTION_MODES": "formation.env.config",
    "EnvConfig": "formation.env.config",
    "RewardConfig": "formation.env.config",
    "make_config": "formation.env.config",
    "FormationEnv": "formation.env.functional",
    "AutoReset": "formation.env.autoreset",
    "EnvState": "formation.env.functional",
    "EnvParams": "formation.env.params",
    "default_params": "formation.env.params",
    "FormationParallelEnv": "formation.env.parallel",
    "parallel_env": "formation.env.parallel",
    "JaxMARLEnv": "formation.env.jaxmarl_env",
    "torchrl_env": "formation.env.torchrl_env",
    "env_names": "formation.env.registry",
    "make_env": "formation.env.registry",
    "register_pettingzoo": "formation.env.registry",
    "sync_dispatch": "formation.env.dispatch",
    "element_names": "formation.controllers.observe",
    "obs_size": "formation.controllers.observe",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'formation.env' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)


def __dir__():
    return __all__
