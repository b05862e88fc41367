"""Trained actors as registered policies: ``trained`` (body wrench) and
``trained_motion`` (directed motions), each with one gain, ``path``.

Promises:

* ``path`` names an ``.npz`` in the :mod:`formation.controllers.weights` format
  (written by :func:`formation.env.ippo.save` or ``policies/train_sb3.py``): an absolute path, one relative to the working
  directory, or a file name in ``policies/trained/``.
* ``prepare`` loads the file once (outside traced code) into gain arrays;
  ``act`` rebuilds the agent's observation vector exactly as the env does
  (:func:`formation.controllers.observe.flatten`, clipped into the env's
  bounds by :func:`formation.controllers.observe.clip`) and runs the actor's mean action.
  ``trained`` scales it by the wrench reach stored in the file (newtons);
  ``trained_motion`` takes the argmax motion.
* ``validate`` fails a scenario whose file is missing or was trained in
  another action mode than the policy commands.
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp

from formation.controllers import observe, weights
from formation.controllers.base import Gain, Policy
from formation.thrusters import NO_MOTION

#: Where bundled trained parameters live: the ``policies/trained/`` data folder
#: beside the training scripts (``docs/policies.md``), not code.
TRAINED_DIR = Path(__file__).resolve().parents[2] / "policies" / "trained"
DEFAULT_FILE = "goto_v1_wrench.npz"


def resolve(path: str) -> Path:
    """The file a ``path`` gain names (see the module docstring)."""
    p = Path(path)
    if p.is_file():
        return p
    q = TRAINED_DIR / path
    if q.is_file():
        return q
    raise FileNotFoundError(f"no trained-policy file {path!r} (looked in the working directory and {TRAINED_DIR})")


def _prepare(gains: dict, info: dict) -> dict:
    actor, meta = weights.read(resolve(gains["path"]))
    dtype = info["dtype"]
    out = {f"actor/{i}/{k}": jnp.asarray(layer[k], jnp.float32) for i, layer in enumerate(actor) for k in ("w", "b")}
    out["wrench_reach"] = jnp.asarray(meta["wrench_reach"], dtype)
    out["table_size_m"] = jnp.asarray(meta["table_size_m"], dtype)
    out["duration_s"] = jnp.asarray(info["n_steps"] * info["control_dt_s"], dtype)
    return out


def _actor_out(gains, obs, ctx):
    one = lambda x: jnp.asarray(x)[None]  # noqa: E731
    o1 = jax.tree.map(one, obs)
    c1 = jax.tree.map(one, ctx)
    x = observe.flatten(o1, c1, gains["table_size_m"], gains["duration_s"], jnp.zeros((1,), bool))
    x = observe.clip(x, gains["table_size_m"])[0]  # the env's bounds (the file's nominal table)
    n = len([k for k in gains if k.startswith("actor/") and k.endswith("/w")])
    for i in range(n):
        x = x.astype(jnp.float32) @ gains[f"actor/{i}/w"] + gains[f"actor/{i}/b"]
        if i < n - 1:
            x = jnp.tanh(x)
    return x


def _act_wrench(gains, obs, ctx):
    a = jnp.clip(_actor_out(gains, obs, ctx), -1.0, 1.0)
    w = a.astype(gains["wrench_reach"].dtype) * gains["wrench_reach"]
    return jnp.where(ctx.active, w, 0.0)


def _act_motion(gains, obs, ctx):
    m = jnp.argmax(_actor_out(gains, obs, ctx)).astype(jnp.int32)
    return jnp.where(ctx.active, m, NO_MOTION)


def _validator(mode: str):
    def validate(where, gains):
        try:
            _, meta = weights.read(resolve(gains["path"]))
        except (FileNotFoundError, OSError, KeyError, ValueError) as exc:
            where.key("path").fail(gains["path"], f"cannot load a trained policy: {exc}")
        if meta["action_mode"] != mode:
            where.key("path").fail(gains["path"], f"was trained in the {meta['action_mode']!r} action mode, this policy needs {mode!r}")

    return validate


TRAINED = Policy(
    name="trained",
    output="wrench",
    summary="an actor trained on formation.env (wrench action mode), loaded from an .npz",
    gains={"path": Gain(DEFAULT_FILE, "the .npz of formation.env.ippo.save (absolute, relative, or in policies/trained/)")},
    act=_act_wrench,
    prepare=_prepare,
    validate=_validator("wrench"),
)

TRAINED_MOTION = Policy(
    name="trained_motion",
    output="motion",
    summary="an actor trained on formation.env (motion action mode), loaded from an .npz",
    gains={"path": Gain("goto_v1_motion.npz", "the .npz of formation.env.ippo.save, trained with action_mode='motion'")},
    act=_act_motion,
    prepare=_prepare,
    validate=_validator("motion"),
)
