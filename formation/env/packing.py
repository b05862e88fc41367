"""Pack a pytree into one flat buffer per dtype, and back.

Why: a jitted call costs a few microseconds per argument leaf on the CPU, and
an :class:`~formation.env.EnvState` has about 60 leaves. The PettingZoo
adapter keeps its state packed (3 buffers) between steps, so its per-step
dispatch costs about as much as a handful of arrays. Exact: values are copied,
never cast.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp


class Packer:
    """Static layout of one pytree structure (shapes and dtypes of an example).

    ``pack(tree) -> tuple of 1-D arrays`` (one per dtype, in a fixed order) and
    ``unpack(buffers) -> tree`` are traceable and inverse to each other.
    """

    def __init__(self, example) -> None:
        leaves, self.treedef = jax.tree.flatten(example)
        self.shapes = [tuple(jnp.shape(x)) for x in leaves]
        self.dtypes = [jnp.dtype(x.dtype) for x in leaves]
        self.kinds = sorted({str(d) for d in self.dtypes})
        self.slots = []  # (group, start, size) per leaf
        sizes = {k: 0 for k in self.kinds}
        for shape, dtype in zip(self.shapes, self.dtypes):
            k = str(dtype)
            n = math.prod(shape)
            self.slots.append((self.kinds.index(k), sizes[k], n))
            sizes[k] += n

    def groups(self, tree) -> list[list]:
        """The leaves of ``tree`` by buffer, in the order :meth:`pack` lays
        them out (traced or host values alike)."""
        groups = [[] for _ in self.kinds]
        for leaf, (g, _, _) in zip(jax.tree.leaves(tree), self.slots):
            groups[g].append(leaf)
        return groups

    def pack(self, tree) -> tuple:
        return tuple(jnp.concatenate([jnp.ravel(x) for x in parts]) if parts else jnp.zeros((0,)) for parts in self.groups(tree))

    def unpack(self, buffers):
        leaves = [
            buffers[g][start : start + n].reshape(shape) if n else jnp.zeros(shape, dtype)
            for (g, start, n), shape, dtype in zip(self.slots, self.shapes, self.dtypes)
        ]
        return jax.tree.unflatten(self.treedef, leaves)
