"""The thrusters' nozzles at a supply pressure: their flow over the set point's.

Promises (model in ``docs/air.md``; DESIGN "Air"):

* Every function here takes the nozzles' *supply* (stagnation) pressure, bar
  absolute, the thruster regulator's output (``formation.air.thruster_supply_bar``
  of the tank pressure), and returns the thrust and mass flux of an ideal
  converging nozzle (``formation.gas.nozzle``) over their values at the set
  point, ``(thrust_ratio, flux_ratio)``.
* :func:`ratios` is the nozzle; :func:`choked_ratios` its choked side, the same
  values bit for bit where every nozzle is choked; :func:`gated_ratios` the
  substep's form: the same values as :func:`ratios` (to 2 ulps), evaluating the
  unchoked flow only when some nozzle of a large ``vmap`` batch needs it, and
  the plain nozzle's derivatives.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from formation import gas
from formation.params import AirParams


def ratios(supply_bar, air: AirParams):
    """Thrust and mass flux of the nozzles at ``supply_bar`` over their values
    at the set point (one nozzle evaluation for both)."""
    pa, g = air.ambient_pressure_bar, air.heat_capacity_ratio
    thrust, flux = gas.nozzle(supply_bar, pa, g)
    thrust_set, flux_set = gas.nozzle(pa + air.thruster_set_bar_gauge, pa, g)
    return thrust / thrust_set, flux / flux_set


def choked_ratios(supply_bar, air: AirParams):
    """:func:`ratios` where every nozzle is choked: the same values there bit
    for bit (``formation.gas.nozzle_choked``), without the unchoked flow's
    power, log and square root."""
    pa, g = air.ambient_pressure_bar, air.heat_capacity_ratio
    thrust, flux = gas.nozzle_choked(supply_bar, pa, g)
    thrust_set, flux_set = gas.nozzle(pa + air.thruster_set_bar_gauge, pa, g)
    return thrust / thrust_set, flux / flux_set


#: Smallest batch (sliders, all environments together) whose substep gates the
#: nozzle's unchoked flow (:func:`gated_ratios`): below it the branch (a
#: reduction, a conditional and their thunks in every substep) costs about
#: what the power saves. DESIGN: measured in CPU time, one process, alternated
#: (docs/performance.md, "The world step"): the world at 4,096 x 4 sliders
#: 1.10-1.23x, 1,024 x 4 1.07x, 500 x 4 even, a 1,000-run chunk of the
#: docking sweep (2,000 sliders) 0.96x.
GATE_MIN_SLIDERS = 4096


@jax.custom_jvp
def gated_ratios(supply_bar, air: AirParams):
    """:func:`ratios` of a substep's new supply. A tank above about twice
    ambient feeds choked nozzles (their flow linear in the supply), so under
    ``vmap`` over a batch of at least :data:`GATE_MIN_SLIDERS` sliders the
    unchoked flow (a power of the pressure ratio, in every substep the
    costliest air physics) is evaluated only when some nozzle of the batch is
    unchoked: a branch for the whole batch, the same values either way
    (derivatives: the plain nozzle's)."""

    @jax.custom_batching.custom_vmap
    def gated(supply_bar, air):
        return ratios(supply_bar, air)

    @gated.def_vmap
    def _rule(axis_size, in_batched, supply_bar, air):
        # The supply goes in batched (broadcast if it is not), the air
        # parameters as they come.
        p = supply_bar if in_batched[0] else jnp.broadcast_to(supply_bar, (axis_size, *jnp.shape(supply_bar)))
        axes = (0, jax.tree.map(lambda b: 0 if b else None, in_batched[1]))
        full = jax.vmap(ratios, in_axes=axes, axis_size=axis_size)
        choked = jax.vmap(choked_ratios, in_axes=axes, axis_size=axis_size)
        if p.size < GATE_MIN_SLIDERS:
            out = full(p, air)
        else:
            all_choked = jnp.all(gas.is_choked(p, air.ambient_pressure_bar, air.heat_capacity_ratio))
            out = jax.lax.cond(all_choked, choked, full, p, air)
        return out, (True, True)

    return gated(supply_bar, air)


@gated_ratios.defjvp
def _gated_ratios_jvp(primals, tangents):
    return jax.jvp(ratios, primals, tangents)
