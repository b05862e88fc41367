"""The physical parameters that can be differentiated and fitted, by name.

Promises:

* :data:`PARAMETERS` is the registry of every fittable leaf of
  :class:`~formation.params.SliderParams`: its name on the command line
  (``--fit mass,inertia``), where it lives, its unit, a typical size (the step
  of the normalised coordinate the solver works in) and whether it is one
  value per thruster. An unknown name raises ``KeyError`` listing the known ones.
* :func:`get` and :func:`set_` read and replace a parameter of one slider
  (unbatched), so ``jax.grad(lambda v: loss(set_(params, "mass", v)))`` is the
  gradient of any rollout loss with respect to it (``docs/fit.md``).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from formation.params import SliderParams


@dataclasses.dataclass(frozen=True)
class Parameter:
    """One fittable parameter.

    Attributes:
        name: command-line name.
        part: ``"platform"``, ``"thrusters"`` or ``"air"`` (the sub-pytree).
        field: the leaf of that part.
        unit: for reports.
        typical: step of the solver's normalised coordinate, in ``unit``
            (about the size of the expected error; absolute, so zero defaults work).
        per_thruster: one value per thruster (``(N,)``) rather than a scalar.
        size: fixed length of a vector parameter that is not per thruster (else 0).
        needs_pressure: only observable through the tank pressure (air use).
        doc: one line for ``docs/fit.md`` and ``--help``.
    """

    name: str
    part: str
    field: str
    unit: str
    typical: float
    per_thruster: bool = False
    size: int = 0
    needs_pressure: bool = False
    doc: str = ""

    def shape(self, n_thrusters: int) -> tuple[int, ...]:
        if self.per_thruster:
            return (n_thrusters,)
        return (self.size,) if self.size else ()


PARAMETERS: dict[str, Parameter] = {
    p.name: p
    for p in (
        Parameter("mass", "platform", "mass_kg", "kg", 0.1, doc="rigid-body mass"),
        Parameter("inertia", "platform", "inertia_kg_m2", "kg m^2", 0.05, doc="yaw moment of inertia"),
        Parameter("com_offset", "thrusters", "com_offset_m", "m", 0.01, size=2, doc="centre of mass from the geometric centre, body frame"),
        Parameter("thrust_scale", "thrusters", "thrust_scale", "", 0.05, per_thruster=True, doc="actual / nominal thrust per thruster"),
        Parameter("misalignment", "thrusters", "misalignment_rad", "rad", 0.02, per_thruster=True, doc="nozzle angle error per thruster"),
        Parameter("bearing_flow", "air", "bearing_flow_kg_s", "kg/s", 2e-5, needs_pressure=True, doc="mass flow of the air bearings"),
        Parameter("exhaust_velocity", "air", "exhaust_velocity_m_s", "m/s", 50.0, needs_pressure=True, doc="effective exhaust velocity of the nozzles"),
    )
}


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
