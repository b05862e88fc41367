"""Calibrate the bearing mass flow to the paper's initial trial (docs/air.md).

Bisects ``AirParams.bearing_flow_kg_s`` so that the simulated RC trial
(``formation.trial``: 200 bar gauge, one-valve-equivalent 30 % on-time) of the
isothermal default model grounds after 7 minutes, prints the value to put in
``formation/params.py``, and what the thermal model flies with it (and would
need, calibrated on its own).

    python docs/scripts/calibrate_air.py
"""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402

from formation import air as air_model  # noqa: E402
from formation.params import default_air, default_params  # noqa: E402
from formation.trial import TRIAL_FLIGHT_TIME_S, TRIAL_PRESSURE_BAR, TRIAL_VALVE_FRACTION, fly_trial  # noqa: E402


def _with(base, flow):
    return base.replace(air=base.air.replace(bearing_flow_kg_s=jnp.asarray(flow)))


def calibrate(base, iterations: int = 30) -> float:
    """The bearing flow, kg/s, at which ``base`` flies the trial for 7 minutes."""
    lo, hi = 0.0, 1.0e-3
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        t = fly_trial(_with(base, mid))["flight_time_s"]
        lo, hi = (mid, hi) if t > TRIAL_FLIGHT_TIME_S else (lo, mid)
    return 0.5 * (lo + hi)


def _report(name, params):
    out = fly_trial(params)
    flown = out["time_s"] <= out["flight_time_s"]
    used = out["air_used_kg"][flown][-1]
    steady = air_model.flight_time_s(params.air, TRIAL_PRESSURE_BAR, TRIAL_VALVE_FRACTION * 0.7)
    bearings = float(params.air.bearing_flow_kg_s) * out["flight_time_s"]
    print(
        f"{name}: bearing_flow_kg_s = {float(params.air.bearing_flow_kg_s):.5e}  trial {out['flight_time_s']:.2f} s,"
        f" air used {used:.4f} kg (bearings about {bearings:.4f} kg at their set point), steady-use {steady:.1f} s,"
        f" lowest tank temperature in flight {out['temperature_k'][flown].min():.1f} K"
    )


def main() -> None:
    iso = default_params(jnp.float64)
    flow = calibrate(iso)
    iso = _with(iso, flow)
    _report("isothermal (calibrated)", iso)
    thermal = iso.replace(air=default_air(jnp.float64, thermal=True).replace(bearing_flow_kg_s=jnp.asarray(flow)))
    _report("thermal, same constants", thermal)
    _report("thermal, calibrated on its own", _with(thermal, calibrate(thermal)))


if __name__ == "__main__":
    main()
