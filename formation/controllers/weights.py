"""The trained-actor file format (``.npz``), read by the ``trained`` controllers
and written by the trainers (:func:`formation.env.ippo.save`,
``policies/train_sb3.py``).

Promises:

* A file holds ``actor/<i>/w`` and ``actor/<i>/b`` (float32, layer ``i`` of a
  tanh MLP whose last layer is linear) and ``meta``, a JSON string with at
  least ``format`` (:data:`FORMAT`), ``action_mode``, ``obs_size``,
  ``n_slots``, ``n_layers``, ``table_size_m`` and ``wrench_reach``
  (``docs/env.md``).
* :func:`read` returns exactly what :func:`write` was given.
"""

from __future__ import annotations

import json

import numpy as np

#: Version of the file layout written by :func:`write`.
FORMAT = 1


def write(path, actor: list[dict], meta: dict) -> None:
    """Write actor layers (``[{"w": (I, O), "b": (O,)}, ...]``) and ``meta`` to ``path``."""
    arrays = {}
    for i, layer in enumerate(actor):
        arrays[f"actor/{i}/w"] = np.asarray(layer["w"], np.float32)
        arrays[f"actor/{i}/b"] = np.asarray(layer["b"], np.float32)
    arrays["meta"] = np.asarray(json.dumps({"format": FORMAT, **meta, "n_layers": len(actor)}))
    np.savez(path, **arrays)


def read(path) -> tuple[list[dict], dict]:
    """Read a file written by :func:`write`: ``(actor layers, meta)``."""
    with np.load(path, allow_pickle=False) as f:
        meta = json.loads(str(f["meta"]))
        actor = [{"w": np.asarray(f[f"actor/{i}/w"]), "b": np.asarray(f[f"actor/{i}/b"])} for i in range(meta["n_layers"])]
    return actor, meta
