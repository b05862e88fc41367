"""Figure of the simulated initial trial: docs/figures/air_trial.png.

The isothermal default in float32 and float64, and the thermal model (same
constants) in float64: tank pressure, air used, tank temperature.

    python docs/scripts/air_figure.py
"""

from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from formation import air as air_model  # noqa: E402
from formation.params import default_air, default_params  # noqa: E402
from formation.trial import TRIAL_PRESSURE_BAR, fly_trial  # noqa: E402

OUT = Path(__file__).resolve().parents[1] / "figures" / "air_trial.png"


def main() -> None:
    runs = {
        "isothermal float64": (fly_trial(default_params(jnp.float64)), "-"),
        "isothermal float32": (fly_trial(default_params(jnp.float32)), "--"),
        "thermal float64": (fly_trial(default_params(jnp.float64).replace(air=default_air(jnp.float64, thermal=True))), "-"),
    }
    air = default_air(jnp.float64)
    usable_g = 1000 * float(air_model.usable_mass_kg(TRIAL_PRESSURE_BAR, air))
    fig, ax = plt.subplots(1, 3, figsize=(15, 4), constrained_layout=True)
    for name, (o, ls) in runs.items():
        label = f"{name}: grounds at {o['flight_time_s']:.1f} s"
        ax[0].plot(o["time_s"], o["pressure_bar"], ls, label=label)
        ax[1].plot(o["time_s"], 1000 * o["air_used_kg"], ls, label=name)
        ax[2].plot(o["time_s"], o["temperature_k"], ls, label=name)
    for a in ax:
        a.axvline(420, color="grey", lw=0.8, ls=":")
    pa = float(air.ambient_pressure_bar)
    ax[0].axhline(pa + 7, color="tab:red", lw=0.8, ls=":", label="thruster set point 7 bar gauge")
    ax[0].axhline(pa + 5, color="tab:purple", lw=0.8, ls=":", label="bearing set point 5 bar gauge")
    ax[0].axhline(pa, color="k", lw=0.8, ls=":", label="ambient")
    ax[1].axhline(usable_g, color="k", lw=0.8, ls=":", label=f"usable {usable_g:.1f} g")
    ax[0].set(xlabel="t [s]", ylabel="tank pressure [bar abs]", yscale="log", title="initial trial: 200 bar gauge, 30 % valve time")
    ax[1].set(xlabel="t [s]", ylabel="air used [g]")
    ax[2].set(xlabel="t [s]", ylabel="tank gas temperature [K]")
    for a in ax:
        a.legend(fontsize=8)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(OUT, dpi=110)
    print(f"wrote {OUT}")
    for name, (o, _) in runs.items():
        flown = o["time_s"] <= o["flight_time_s"]
        print(f"{name}: flight {o['flight_time_s']:.2f} s, air used at grounding {o['air_used_kg'][flown][-1]:.4f} kg,"
              f" lowest tank temperature in flight {o['temperature_k'][flown].min():.1f} K")


if __name__ == "__main__":
    main()
