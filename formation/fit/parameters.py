"""The physical parameters that can be differentiated and fitted, by name.

Promises:

* :data:`PARAMETERS` is the registry of every fittable leaf of
  :class:`~formation.params.SliderParams`: its name on the command line
  (``--fit mass,inertia``), where it lives, its unit, a typical size (the step
  of the normalised coordinate the solver works in) and whether it is one
  value per thruster. An unknown name raises ``KeyError`` listing the known ones.
  The registry itself is :mod:`formation.inputs`'s (no JAX), so that
  ``formation fit --fit`` checks its names before JAX is imported.
* :func:`get` and :func:`set_` read and replace a parameter of one slider
  (unbatched), so ``jax.grad(lambda v: loss(set_(params, "mass", v)))`` is the
  gradient of any rollout loss with respect to it (``docs/fit.md``).
"""

from __future__ import annotations

import jax.numpy as jnp

from formation.inputs import PARAMETERS, Parameter
from formation.params import SliderParams

__all__ = ["PARAMETERS", "Parameter", "get", "lookup", "set_", "set_many"]


def lookup(name: str) -> Parameter:
    """The parameter called ``name``.

    Raises:
        KeyError: unknown name (the message lists the known ones).
    """
    try:
        return PARAMETERS[name]
    except KeyError:
        raise KeyError(f"unknown parameter {name!r} (known: {', '.join(PARAMETERS)})") from None


def get(params: SliderParams, name: str) -> jnp.ndarray:
    """The value of parameter ``name`` in ``params``."""
    p = lookup(name)
    return getattr(getattr(params, p.part), p.field)


def set_(params: SliderParams, name: str, value) -> SliderParams:
    """``params`` with parameter ``name`` replaced by ``value`` (same shape)."""
    p = lookup(name)
    part = getattr(params, p.part)
    old = getattr(part, p.field)
    value = jnp.asarray(value, old.dtype)
    if value.shape != old.shape:
        raise ValueError(f"parameter {name!r} has shape {old.shape}, got {value.shape}")
    return params.replace(**{p.part: part.replace(**{p.field: value})})


def set_many(params: SliderParams, values: dict) -> SliderParams:
    """``params`` with every ``name -> value`` of ``values`` replaced."""
    for name, value in values.items():
        params = set_(params, name, value)
    return params
