"""TorchRL's ``PettingZooWrapper`` over the PettingZoo adapter (the path
BenchMARL takes; ``docs/env.md``, "Wrappers").

Needs the optional ``torchrl`` package (``pip install -e .[torchrl]``; the extra
pins the torchrl/tensordict pair that matches the project's torch).

Promises:

* :func:`torchrl_env` is ``torchrl.envs.PettingZooWrapper`` over
  :func:`formation.env.parallel_env`, with every slider in one group
  (``"sliders"``, parameter sharing as BenchMARL does it), the global state
  (``state()``) in the tensordict as ``"state"``, discrete motions as
  categorical actions, and PettingZoo's agent removal carried as masks
  (``use_mask=True``): an agent that has left gets a ``mask`` of False.
* It passes TorchRL's ``check_env_specs`` (``tests/env/test_torchrl.py``).
"""

from __future__ import annotations

from torchrl.envs import PettingZooWrapper

from formation.env.parallel import parallel_env

#: The one group every slider is in.
GROUP = "sliders"


def torchrl_env(scenario="rendezvous_v1", *, device="cpu", seed: int | None = None, **options) -> PettingZooWrapper:
    """A TorchRL env of a scenario.

    Args:
        scenario: a bundled name, a TOML path or a ``Scenario``.
        device: the tensordicts' device.
        seed: optional first seed.
        **options: :func:`formation.env.parallel_env` options (``action_mode``,
            ``max_steps``, ``max_cycles``, reward weights, ...).
    """
    penv = parallel_env(scenario=scenario, **options)
    env = PettingZooWrapper(
        env=penv,
        return_state=True,
        group_map={GROUP: list(penv.possible_agents)},
        categorical_actions=True,
        use_mask=True,
        device=device,
    )
    if seed is not None:
        env.set_seed(seed)
    return env
