"""Pack a pytree into one flat buffer per dtype, and back.

Why: a jitted call costs a few microseconds per argument leaf on the CPU, and
an :class:`~formation.env.EnvState` has about 60 leaves. The PettingZoo
adapter keeps its state packed (a few buffers of at most 512 bytes each,
so that XLA:CPU can run its step on one thread: ``formation.env.kernels``)
between steps, so its per-step
dispatch costs about as much as a handful of arrays. Exact: values are
copied, never cast.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp


class Packer:
    """Static layout of one pytree structure (shapes and dtypes of an example).

    ``pack(tree) -> tuple of 1-D arrays`` (one per dtype, in a fixed order;
    with ``max_bytes``, as many per dtype as keep each buffer within that
    size, filled in tree order, a leaf never split and one larger than the
    limit alone) and ``unpack(buffers) -> tree`` are traceable and inverse
    to each other.
    """

    def __init__(self, example, max_bytes: int | None = None) -> None:
        leaves, self.treedef = jax.tree.flatten(example)
        self.shapes = [tuple(jnp.shape(x)) for x in leaves]
        self.dtypes = [jnp.dtype(x.dtype) for x in leaves]
        self.kinds = sorted({str(d) for d in self.dtypes})
        self.slots = []  # (buffer, start, size) per leaf
        self.buffer_kinds: list[str] = []  # the dtype of each buffer
        sizes: list[int] = []
        current = {}  # dtype -> the buffer leaves of that dtype go to now
        for shape, dtype in zip(self.shapes, self.dtypes):
            k = str(dtype)
            n = math.prod(shape)
            b = current.get(k)
            oversize = max_bytes is not None and n * dtype.itemsize > max_bytes
            if b is None or oversize or (max_bytes is not None and (sizes[b] + n) * dtype.itemsize > max_bytes):
                b = len(sizes)
                sizes.append(0)
                self.buffer_kinds.append(k)
                if not oversize:  # a leaf larger than the limit gets a buffer of its own
                    current[k] = b
            self.slots.append((b, sizes[b], n))
            sizes[b] += n
        # Buffers in a fixed order: by dtype, then as opened.
        order = sorted(range(len(sizes)), key=lambda b: (self.kinds.index(self.buffer_kinds[b]), b))
        rank = {b: i for i, b in enumerate(order)}
        self.slots = [(rank[b], start, n) for b, start, n in self.slots]
        self.buffer_kinds = [self.buffer_kinds[b] for b in order]

    def groups(self, tree) -> list[list]:
        """The leaves of ``tree`` by buffer, in the order :meth:`pack` lays
        them out (traced or host values alike)."""
        groups = [[] for _ in self.buffer_kinds]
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
