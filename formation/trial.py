"""A scenario-free reproduction of the paper's initial trial (Sec. "Initial Test").

The trial: tank at 200 bar (gauge, as a tank gauge reads it: 201.325 bar
absolute, the tank convention of ``formation.air``), bearings on throughout, the slider flown by RC in
the directed motions of the paper's table, "thrusters on about 30 % of the
flight", about 7 minutes of flight. We read "30 %" as the summed valve-open
time of all thrusters being 30 % of the flight (one valve open 30 % of the time
on average); ``docs/air.md`` explains why the other readings cannot be flown on
a 1.2 L tank.

The RC profile cycles through the six directed motions in slots of
``slot_steps`` control steps, commanding the slot's motion for the first
``on_steps`` of them. With 80-step slots and 9 on-steps the mean valve
fraction over a cycle is ``9/80 * (4*2 + 2*4)/6 = 0.30``.

The flight ends when the slider grounds: the tank falls below the lift
threshold (``AirParams.lift_min_bar_gauge`` over ambient); the flown profile
goes on after it, to show the tank floored at ambient.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from formation import air as air_model
from formation.params import SliderParams, default_params
from formation.slider import control_step, initial_slider
from formation.thrusters import MOTION_NAMES, directed_motion_command

TRIAL_FILL_BAR_GAUGE = 200.0  # Paper, Sec. "Initial Test": filled to 200 bar (a tank gauge)
TRIAL_PRESSURE_BAR = TRIAL_FILL_BAR_GAUGE + 1.01325  # the same, absolute (formation.air's tank convention)
TRIAL_FLIGHT_TIME_S = 7 * 60.0  # Paper: "about 7 minutes of flight time"
TRIAL_VALVE_FRACTION = 0.30  # Paper: "on-time ... 30 % of the entire flight time"


def rc_motion(step: jnp.ndarray, slot_steps: int = 80, on_steps: int = 9) -> jnp.ndarray:
    """The directed-motion index commanded at a control step (6 = none)."""
    slot = step // slot_steps
    motion = slot % len(MOTION_NAMES)
    return jnp.where(step % slot_steps < on_steps, motion, len(MOTION_NAMES))


def fly_trial(params: SliderParams | None = None, pressure_bar: float = TRIAL_PRESSURE_BAR, max_time_s: float = 600.0):
    """Fly the RC profile from rest until the slider grounds (or ``max_time_s``).

    The table is unbounded here (no edges): the trial measures air, not
    position. Runs under ``jit``.

    Args:
        params: the slider (default: the paper's, float32).
        pressure_bar: initial tank pressure, bar absolute (default: the
            paper's 200 bar gauge).
        max_time_s: simulated time limit.

    Returns:
        dict of NumPy arrays per control step: ``time_s``, ``pressure_bar``
        (absolute), ``temperature_k`` (tank gas), ``air_used_kg`` (cumulative), ``open_valves`` (mean number of open
        valves over the step), ``grounded``, ``grounded_at_s``; and ``flight_time_s``, the first time the
        slider was grounded (``nan`` if it never grounded).
    """
    params = params or default_params()
    steps = int(round(max_time_s / params.timing.control_dt_s))
    out = _fly(params, jnp.asarray(pressure_bar, params.dtype), steps)
    out = {k: np.asarray(v) for k, v in out.items()}
    grounded = out["grounded"]
    idx = int(np.argmax(grounded)) if grounded.any() else -1
    # Interpolated within the step in which the tank passed the bearing set point.
    out["flight_time_s"] = float(out["grounded_at_s"][idx]) if idx >= 0 else float("nan")
    return out


def _fly(params, pressure_bar, steps):
    s0 = initial_slider(jnp.zeros(6, params.dtype), pressure_bar, params)
    m0 = air_model.tank_mass_kg(s0.air)
    dt = params.timing.control_dt_s

    def body(s, k):
        cmd = directed_motion_command(rc_motion(k), params.thrusters)
        new, trace = control_step(params, s, cmd)
        row = {
            "time_s": (k + 1) * dt,
            "pressure_bar": air_model.tank_pressure_bar(new.air),
            "temperature_k": new.air.temperature_k,
            "air_used_kg": m0 - air_model.tank_mass_kg(new.air),
            "open_valves": jnp.sum(trace.valve_open_s) / dt,
            "grounded": new.grounded,
            "grounded_at_s": grounded_at_s(params, s, new, k * dt),
        }
        return new, row

    _, rows = jax.lax.scan(body, s0, jnp.arange(steps))
    return rows


def grounded_at_s(params, before, after, start_s):
    """When, within a control step, the tank passed the lift threshold.

    Interpolated linearly in the tank pressure over the step (nearly linear
    within 0.5 s), then rounded up to the substep.
    """
    air = params.air
    p0 = air_model.tank_pressure_bar(before.air)
    p1 = air_model.tank_pressure_bar(after.air)
    p_lift = air.ambient_pressure_bar + air.lift_min_bar_gauge
    frac = jnp.clip((p0 - p_lift) / jnp.maximum(p0 - p1, 1e-30), 0.0, 1.0)
    sub = params.timing.substep_dt_s
    t = start_s + jnp.ceil(frac * params.timing.control_dt_s / sub) * sub
    return jnp.where(before.grounded, start_s, t)


_fly = jax.jit(_fly, static_argnums=(2,))
