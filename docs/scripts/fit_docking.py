"""Worked example of docs/fit.md: an open-loop docking manoeuvre found by gradient.

The per-step thruster commands of a 16 s flight are optimised through the
world's smooth actuation (``Timing(actuation="average")``) so that the slider
ends at the dock, at rest, with little air; then the same commands are flown
through the paper's real PWM to see what the rounding costs.

Run from the repository root: ``python docs/scripts/fit_docking.py`` (writes
``docs/figures/fit_docking.png`` and prints the numbers quoted in docs/fit.md).
"""

import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import optimistix as optx  # noqa: E402

from formation.params import Timing, default_params  # noqa: E402
from formation.world import default_world_params, initial_world_state, step  # noqa: E402

N_STEPS = 32  # 16 s of 0.5 s control steps
START = jnp.array([1.0, 1.2, 0.0, 0.0, 0.0, 0.0])
DOCK = jnp.array([3.0, 2.5, jnp.pi / 2])  # pose at the dock, at rest
# Residual scales: what "docked" means (1 cm, 0.02 rad, 1 cm/s, 0.01 rad/s), and
# the weight of the thrust (air) penalty per N of command.
POSE_TOL = jnp.array([0.01, 0.01, 0.02])
RATE_TOL = jnp.array([0.01, 0.01, 0.01])
THRUST_WEIGHT = 0.3
SPEED_SCALE = jnp.array([0.15, 0.15, 0.15])  # m/s, m/s, rad/s
RADIUS_M = 0.175  # the paper's slider
EDGE_CLEARANCE_M = 0.3  # keep the disc this far from every bumper
SUBSTEPS = 50


def world(actuation):
    slider = default_params(jnp.float64, timing=Timing(actuation=actuation))
    return default_world_params(1, jnp.float64, slider=slider, thrust_noise_std=0.0, trace_substeps=True)


SMOOTH, PWM = world("average"), world("pwm")


def fly(params, commands):
    ws = initial_world_state(params, START[None], 200.0)

    def body(ws, m):
        ws, ev = step(params, ws, m[None], key=jax.random.PRNGKey(0))
        return ws, ev.trace.state[:, 0]

    ws, path = jax.lax.scan(body, ws, commands)
    return ws.sliders.state[0], jnp.concatenate([START[None], path.reshape(-1, 6)])


def commands_of(logits):
    # A sigmoid keeps every command inside (0, 0.7 N), where the smooth
    # actuation's derivative is exact (the clip never engages).
    return 0.7 * jax.nn.sigmoid(logits)


def residual(logits, _):
    final, path = fly(SMOOTH, commands_of(logits))
    dpose = final[:3] - DOCK
    # The velocities at every control step over SPEED_SCALE (no overshoot), and
    # a clearance from the bumpers at every substep: a bounce is a contact,
    # where gradients stop being those of a smooth flight (docs/model.md), and
    # left free the optimiser uses the bumper as a brake.
    speeds = path[SUBSTEPS::SUBSTEPS, 3:] / SPEED_SCALE
    room = jnp.minimum(path[:, :2] - RADIUS_M, 4.0 - RADIUS_M - path[:, :2])
    clearance = jax.nn.relu(EDGE_CLEARANCE_M - room) / POSE_TOL[0]
    return jnp.concatenate(
        [dpose / POSE_TOL, final[3:] / RATE_TOL, speeds.ravel(), clearance.ravel(), jnp.sqrt(THRUST_WEIGHT) * commands_of(logits).ravel()]
    )


t0 = time.perf_counter()
logits0 = jnp.full((N_STEPS, 8), -3.0)  # start from almost nothing fired
sol = optx.least_squares(residual, optx.LevenbergMarquardt(rtol=1e-8, atol=1e-8), logits0, max_steps=200, throw=False)
elapsed = time.perf_counter() - t0
commands = commands_of(sol.value)
out = {}
for name, params in (("average", SMOOTH), ("pwm", PWM)):
    final, path = fly(params, commands)
    out[name] = (np.asarray(final), np.asarray(path))
    err = np.asarray(final[:3] - DOCK)
    print(f"{name:>7}: final position error {np.hypot(err[0], err[1]) * 100:.2f} cm, heading {err[2]:+.4f} rad, "
          f"speed {np.hypot(final[3], final[4]) * 100:.2f} cm/s, yaw rate {float(final[5]):+.4f} rad/s")  # fmt: skip
print(f"Levenberg-Marquardt: {int(sol.stats['num_steps'])} steps, {elapsed:.1f} s (with compile); "
      f"total impulse {float(commands.sum()) * 0.5:.2f} N s")  # fmt: skip

fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2), gridspec_kw={"width_ratios": [1, 1.4]})
for name, style in (("average", "-"), ("pwm", "--")):
    path = out[name][1]
    ax1.plot(path[:, 0], path[:, 1], style, label=f"flown with {name!r} actuation")
ax1.plot(*START[:2], "ko")
ax1.plot(*DOCK[:2], "k*", ms=12, label="dock")
ax1.set_xlim(0, 4)
ax1.set_ylim(0, 4)
ax1.set_aspect("equal")
ax1.set_xlabel("x, m")
ax1.set_ylabel("y, m")
ax1.legend(loc="upper left", fontsize=8)
im = ax2.imshow(np.asarray(commands).T, aspect="auto", origin="lower", extent=(0, N_STEPS * 0.5, 0.5, 8.5), cmap="viridis")
ax2.set_xlabel("time, s")
ax2.set_ylabel("thruster")
ax2.set_title("optimised commands, N")
fig.colorbar(im, ax=ax2)
fig.tight_layout()
fig.savefig("docs/figures/fit_docking.png", dpi=110)
