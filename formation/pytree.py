"""Frozen dataclasses that are JAX pytrees.

The project's convention (after MJX): a field is a pytree leaf iff it holds an
array; fields declared with ``static_field()`` are hashed into ``jit`` and may be
branched on with Python ``if``. Every class made here gets ``.replace(**changes)``.
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

import jax
import jax.numpy as jnp

T = TypeVar("T")

_STATIC = "formation_static"


def static_field(**kwargs: Any) -> Any:
    """A dataclass field that is static configuration (not a pytree leaf)."""
    metadata = dict(kwargs.pop("metadata", {}) or {})
    metadata[_STATIC] = True
    return dataclasses.field(metadata=metadata, **kwargs)


def pytree_dataclass(cls: type[T]) -> type[T]:
    """Make ``cls`` a frozen dataclass registered as a JAX pytree.

    Fields marked with :func:`static_field` become pytree metadata (part of the
    treedef, so they must be hashable); every other field is a child.
    """
    cls = dataclasses.dataclass(frozen=True)(cls)
    fields = dataclasses.fields(cls)
    data = [f.name for f in fields if not f.metadata.get(_STATIC, False)]
    meta = [f.name for f in fields if f.metadata.get(_STATIC, False)]
    jax.tree_util.register_dataclass(cls, data_fields=data, meta_fields=meta)

    def replace(self: T, **changes: Any) -> T:
        return dataclasses.replace(self, **changes)

    cls.replace = replace  # type: ignore[attr-defined]
    return cls


def where_tree(cond: Any, new: T, old: T) -> T:
    """``jnp.where(cond, new, old)`` leaf by leaf over two pytrees of one structure
    (``cond`` broadcasts against every leaf; a scalar selects whole trees)."""
    return jax.tree.map(lambda n, o: jnp.where(cond, n, o), new, old)
