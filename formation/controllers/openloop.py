"""Open-loop commands: the paper's RC-style trial and its two-step ramp.

* ``rc_script`` (directed motions): fires the motions of ``sequence`` in turn,
  each for ``pulse_steps`` control steps, as often as needed to keep the
  one-valve-equivalent valve time at ``valve_fraction`` of the flight (paper,
  Sec. "Initial Test": thrusters on about 30 % of the time; ``docs/air.md``).
  The firing schedule is made in NumPy when the gains are prepared (a
  deficit accumulator: fire the next motion once the valve time owed covers
  it), so ``act`` is a table look-up by control step.
* ``ramp_wrench`` (body wrench): a piecewise-linear signal through
  ``(knots_s, values)``, the same on ``f_x``, ``f_y`` and ``tau`` scaled by
  ``scale`` (paper, Sec. "Model based Open Loop Simulation": "two-step ramp type
  input ... identical ... along the three channels"). Time is the phase time.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from formation.controllers.base import Gain, Policy
from formation.thrusters import DIRECTED_MOTIONS, MOTION_NAMES, NO_MOTION


def rc_schedule(sequence, valve_fraction: float, pulse_steps: int, n_steps: int, control_dt_s: float) -> np.ndarray:
    """``(n_steps,)`` int32 motion index per control step (6 = none).

    Valve time is counted as one-valve equivalent: a motion with ``k`` thrusters
    held for a control step costs ``k * control_dt_s``.
    """
    out = np.full((n_steps,), NO_MOTION, np.int32)
    owed = 0.0
    i, k = 0, 0
    while k < n_steps:
        name = sequence[i % len(sequence)]
        cost = len(DIRECTED_MOTIONS[name]) * control_dt_s * pulse_steps
        owed += valve_fraction * control_dt_s
        if owed >= cost:
            stop = min(k + pulse_steps, n_steps)
            out[k:stop] = MOTION_NAMES.index(name)
            # The pulse's own steps also accrue owed time.
            owed += valve_fraction * control_dt_s * (stop - k - 1) - cost
            k = stop
            i += 1
        else:
            k += 1
    return out


def _rc_prepare(gains, info):
    sched = rc_schedule(gains["sequence"], gains["valve_fraction"], int(gains["pulse_steps"]), info["n_steps"], info["control_dt_s"])
    return {"schedule": jnp.asarray(sched, jnp.int32)}


def rc_act(gains, obs, ctx):
    sched = gains["schedule"]
    k = jnp.clip(ctx.step, 0, sched.shape[0] - 1)
    return jnp.where(ctx.active, sched[k], NO_MOTION).astype(jnp.int32)


def _ramp_prepare(gains, info):
    dtype = info["dtype"]
    return {
        "knots_s": jnp.asarray(gains["knots_s"], dtype),
        "values": jnp.asarray(gains["values"], dtype),
        "scale": jnp.asarray(gains["scale"], dtype),
    }


def _ramp_validate(where, gains):
    knots, values = gains["knots_s"], gains["values"]
    if len(knots) < 2 or any(b <= a for a, b in zip(knots, knots[1:])):
        where.key("knots_s").fail(list(knots), "must be at least 2 strictly increasing times")
    if len(values) != len(knots):
        where.key("values").fail(list(values), f"must have one value per knot ({len(knots)})")


def ramp_act(gains, obs, ctx):
    s = jnp.interp(ctx.phase_time_s, gains["knots_s"], gains["values"], left=0.0, right=0.0)
    return jnp.where(ctx.active, s * gains["scale"], 0.0)


RC_SCRIPT = Policy(
    name="rc_script",
    output="motion",
    summary="the paper's RC trial: directed motions in turn at a one-valve-equivalent valve fraction",
    gains={
        "sequence": Gain(MOTION_NAMES, "motion names fired in turn", choices=MOTION_NAMES),
        "valve_fraction": Gain(0.30, "one-valve-equivalent valve time / flight time (paper: about 30 %)", lo=0.0, hi=1.0),
        "pulse_steps": Gain(1, "control steps each motion is held", lo=1),
    },
    act=rc_act,
    prepare=_rc_prepare,
)

RAMP_WRENCH = Policy(
    name="ramp_wrench",
    output="wrench",
    summary="the paper's open-loop two-step ramp, identical on f_x, f_y, tau",
    gains={
        "knots_s": Gain((0.0, 10.0, 20.0, 30.0, 40.0), "phase times of the knots, s (increasing)"),
        "values": Gain((0.0, 1.0, 0.0, -1.0, 0.0), "signal at the knots (zero outside)"),
        "scale": Gain((0.1, 0.1, 0.1), "per-channel scale: f_x (N), f_y (N), tau (N m)", length=3),
    },
    act=ramp_act,
    prepare=_ramp_prepare,
    validate=_ramp_validate,
)
