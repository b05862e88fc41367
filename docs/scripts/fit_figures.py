"""Figures of docs/fit.md: the residuals of a fit and why a spin-up pins the inertia.

Run from the repository root: ``python docs/scripts/fit_figures.py``
(writes ``docs/figures/fit_residuals.png`` and ``docs/figures/fit_inertia_spinup.png``
and prints the numbers quoted in docs/fit.md).
"""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from formation.fit import Prior, fit, report, synthetic  # noqa: E402
from formation.params import PAPER_DIAMETER_M, PAPER_MASS_KG, default_params  # noqa: E402

FIG = "docs/figures"
base = default_params(jnp.float64)

# 1. The identification flight of tests/fit (seed 1, 28 s) with sensing noise.
truth = synthetic.perturbed(base, seed=1)
log = synthetic.synthesize(truth, synthetic.identification(base, 56, seed=1), position_std_m=0.005, yaw_std_rad=0.01, seed=1)
result = fit(log, base, ("mass", "inertia", "thrust_scale"), priors=(Prior("mass", float(truth.platform.mass_kg), 0.002),))
print(report.table(result, truth))
report.residual_figure(result, f"{FIG}/fit_residuals.png", title="28 s synthetic identification flight, 5 mm / 0.01 rad noise")

# 2. A spin-up: the counter-clockwise set (T2, T3, T6, T7) fully open, 0.392 N m.
disc = 0.5 * PAPER_MASS_KG * (PAPER_DIAMETER_M / 2) ** 2
rows = []
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.8))
for inertia, label in ((1.092, "paper, 1.092 kg m$^2$"), (disc, f"uniform disc, {disc:.3f} kg m$^2$")):
    p = base.replace(platform=base.platform.replace(inertia_kg_m2=jnp.asarray(inertia)))
    spin = synthetic.synthesize(p, synthetic.spin_up(p, 4, 0)[:4], centring=False)
    ax1.plot(spin.t_s, spin.yaw_rad, label=label)
ax1.set_xlabel("time, s")
ax1.set_ylabel("heading, rad")
ax1.set_title("2 s spin-up, 0.392 N m")
ax1.legend()
# 1-sigma of the inertia fitted from one spin-up of length T (and its spin-down),
# heading noise 0.01 rad, position 5 mm, everything else known.
durations = (1, 2, 3, 4)
for n_steps in durations:
    commands = synthetic.spin_up(base, n_steps, 2)
    sig = []
    for seed in range(3):
        lg = synthetic.synthesize(truth, commands, position_std_m=0.005, yaw_std_rad=0.01, seed=seed, centring=False)
        r = fit(lg, truth.replace(platform=truth.platform.replace(inertia_kg_m2=base.platform.inertia_kg_m2)), ("inertia",), horizon=lg.n_samples)
        sig.append(float(r.std["inertia"]))
        rows.append((n_steps * 0.5, seed, float(r.estimate["inertia"]), float(r.std["inertia"])))
    ax2.plot(n_steps * 0.5, 100 * np.mean(sig) / float(truth.platform.inertia_kg_m2), "o", color="C0")
ax2.set_xlabel("spin-up duration, s (then 1 s coast and as long spinning down)")
ax2.set_ylabel("1-sigma of the fitted inertia, %")
ax2.set_title("one spin-up, 0.01 rad heading noise")
ax2.set_ylim(bottom=0)
fig.tight_layout()
fig.savefig(f"{FIG}/fit_inertia_spinup.png", dpi=110)
print(f"true inertia {float(truth.platform.inertia_kg_m2):.4f}")
for row in rows:
    print("spin-up %.1f s seed %d: inertia %.4f +- %.4f" % row)
