"""Shape aliases for the public API, written with jaxtyping (``docs/architecture.md``).

Promises:

* Every alias names its axes with the letters the docstrings use, spelled out:
  ``agents`` (``A``), ``thrusters`` (``N``), ``obs`` (``D``, the flat
  observation size), ``phases`` (``P``), ``steps`` (``T``), ``runs`` (``R``).
  A leading ``*batch`` is left to the caller's ``vmap`` (functions are written
  for one environment, one run).
* ``Float`` aliases accept float32 and float64 (float32 is the production
  setting); ``Int`` and ``Bool`` say the dtype kind.
* The aliases are annotations (documentation that tools and readers check), not
  runtime checks: nothing here is traced or costs anything under ``jit``.
  ``isinstance(x, alias)`` checks an array's dtype kind and rank (the tests
  check the env's and the rollout's outputs this way).

This module is part of the core layer and imports nothing of the project, so
every layer may use it.
"""

from __future__ import annotations

from jaxtyping import Array, Bool, Float, Int, Shaped, UInt32

#: A PRNG key as the project makes them (``jax.random.PRNGKey``: two uint32).
Key = UInt32[Array, "2"]
#: One float (a time, a sum).
Scalar = Float[Array, ""]
#: One float per agent (rewards, pressures, air used).
PerAgent = Float[Array, "agents"]
#: One flag per agent (terminated, truncated, grounded, lost).
AgentFlags = Bool[Array, "agents"]
#: One integer per agent (directed-motion indices, counts).
AgentInts = Int[Array, "agents"]
#: Body wrench per agent ``[f_x (N), f_y (N), tau (N m)]``.
Wrench = Float[Array, "agents 3"]
#: Thruster magnitude per agent and thruster, N (or a valve fraction 0..1).
Magnitudes = Float[Array, "agents thrusters"]
#: Slider states ``[x, y, theta, v_x, v_y, r]`` per agent (body-frame velocities).
SliderStates = Float[Array, "agents 6"]
#: Flat per-agent observation vectors (``formation.controllers.observe``).
Observations = Float[Array, "agents obs"]
#: An action per agent in any action mode: ``(A, 3)`` wrench (float), ``(A, N)``
#: duty (float), ``(A,)`` motion index (int) (``docs/env.md``).
Actions = Shaped[Array, "agents *action"]
#: One value per phase of a scenario.
PerPhase = Float[Array, "phases"]
#: A PRNG key per run (:func:`formation.rollout.run_keys`).
RunKeys = UInt32[Array, "runs 2"]

__all__ = [
    "Actions",
    "AgentFlags",
    "AgentInts",
    "Key",
    "Magnitudes",
    "Observations",
    "PerAgent",
    "PerPhase",
    "RunKeys",
    "Scalar",
    "SliderStates",
    "Wrench",
]
