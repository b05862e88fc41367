"""Dispersed scalars: a fixed number, ``uniform(a, b)``, ``normal(mu, sigma)`` or ``choice([v1, v2, ...])``.

A dispersible field of a scenario file accepts, interchangeably:

* a number: ``pressure_bar = 200.0`` (fixed);
* a string: ``pressure_bar = "uniform(195, 205)"``, ``"normal(200, 2)"`` or
  ``"choice([150, 175, 200])"`` (one of the values, equally likely);
* a one-key inline table: ``pressure_bar = { uniform = [195, 205] }``,
  ``{ normal = [200, 2] }`` or ``{ choice = [150, 175, 200] }``.

``normal`` is truncated at three standard deviations (resampling-free: JAX's
``truncated_normal``), so every distribution has a bounded *support*
(``[a, b]`` or ``[mu - 3 sigma, mu + 3 sigma]``) and range checks apply to the
whole support before anything runs. Draws are jittable and ``vmap``-able over
keys.
"""

from __future__ import annotations

import dataclasses
import re

import jax
import jax.numpy as jnp

from formation.errors import Where, check_range, number

#: Normal draws are truncated at this many standard deviations.
NORMAL_TRUNCATION_SIGMAS = 3.0

_CHOICE = re.compile(r"^\s*choice\s*\(\s*\[(?P<values>[^\[\]]*)\]\s*\)\s*$")
_CALL = re.compile(r"^\s*(uniform|normal)\s*\(\s*([^,()]+?)\s*,\s*([^,()]+?)\s*\)\s*$")


@dataclasses.dataclass(frozen=True)
class Fixed:
    """A constant."""

    value: float

    @property
    def support(self) -> tuple[float, float]:
        return (self.value, self.value)

    @property
    def nominal(self) -> float:
        return self.value

    @property
    def dispersed(self) -> bool:
        return False

    def __str__(self) -> str:
        return repr(self.value)


@dataclasses.dataclass(frozen=True)
class Uniform:
    """Uniform on ``[low, high]``."""

    low: float
    high: float

    @property
    def support(self) -> tuple[float, float]:
        return (self.low, self.high)

    @property
    def nominal(self) -> float:
        return 0.5 * (self.low + self.high)

    @property
    def dispersed(self) -> bool:
        return self.high > self.low

    def __str__(self) -> str:
        return f"uniform({self.low!r}, {self.high!r})"


@dataclasses.dataclass(frozen=True)
class Normal:
    """Normal with mean ``mean`` and std ``std``, truncated at 3 std."""

    mean: float
    std: float

    @property
    def support(self) -> tuple[float, float]:
        k = NORMAL_TRUNCATION_SIGMAS * self.std
        return (self.mean - k, self.mean + k)

    @property
    def nominal(self) -> float:
        return self.mean

    @property
    def dispersed(self) -> bool:
        return self.std > 0

    def __str__(self) -> str:
        return f"normal({self.mean!r}, {self.std!r})"


@dataclasses.dataclass(frozen=True)
class Choice:
    """One of ``values``, each with probability ``1 / len(values)``."""

    values: tuple[float, ...]

    @property
    def support(self) -> tuple[float, float]:
        return (min(self.values), max(self.values))

    @property
    def nominal(self) -> float:
        return self.values[0]

    @property
    def dispersed(self) -> bool:
        return len(set(self.values)) > 1

    def __str__(self) -> str:
        return f"choice([{', '.join(repr(v) for v in self.values)}])"


@dataclasses.dataclass(frozen=True)
class Bernoulli:
    """1 with probability ``p``, else 0 (whether a fault happens; not a file syntax:
    the fault tables' ``probability`` and ``stuck = "random"`` make it)."""

    p: float

    @property
    def support(self) -> tuple[float, float]:
        return (0.0 if self.p < 1 else 1.0, 1.0 if self.p > 0 else 0.0)

    @property
    def nominal(self) -> float:
        return self.p

    @property
    def dispersed(self) -> bool:
        return 0.0 < self.p < 1.0

    def __str__(self) -> str:
        return f"bernoulli({self.p!r})"


Dist = Fixed | Uniform | Normal | Choice | Bernoulli


def _parse_choice(where: Where, raw, items, *, lo, hi, lo_open, hi_open, scale) -> Choice:
    if not items:
        where.fail(raw, "choice([...]) needs at least one value")
    vals = tuple(float(v) for v in items)
    for v in vals:
        check_range(where, raw, v, lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open, what=f"choice value {v:g} ")
    return Choice(tuple(v * scale for v in vals))


def parse_dist(where: Where, raw, *, lo: float | None = None, hi: float | None = None,
               lo_open: bool = False, hi_open: bool = False, scale: float = 1.0) -> Dist:
    """Read a dispersible scalar and check its whole support against bounds.

    Args:
        where: position in the file (for errors).
        raw: the TOML value.
        lo, hi: bounds on every value the distribution can take (in file units).
        lo_open, hi_open: strict bounds.
        scale: multiply the parameters by this after the checks (unit
            conversion, e.g. degrees to radians).

    Returns:
        A :class:`Fixed`, :class:`Uniform`, :class:`Normal` or :class:`Choice` (in scaled units).
    """
    bounds = dict(lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open, scale=scale)
    if isinstance(raw, str) and _CHOICE.match(raw):
        text = _CHOICE.match(raw).group("values")
        items = [_float_arg(where, raw, t.strip()) for t in text.split(",") if t.strip()]
        return _parse_choice(where, raw, items, **bounds)
    if isinstance(raw, dict) and len(raw) == 1 and "choice" in raw:
        args = raw["choice"]
        if not isinstance(args, list):
            where.key("choice").fail(args, "must be an array of numbers")
        items = [number(where.key("choice").index(k), v) for k, v in enumerate(args)]
        return _parse_choice(where, raw, items, **bounds)
    if isinstance(raw, str):
        m = _CALL.match(raw)
        if not m:
            where.fail(raw, 'must be a number, "uniform(a, b)", "normal(mu, sigma)" or "choice([v1, v2, ...])"')
        kind, a, b = m.group(1), _float_arg(where, raw, m.group(2)), _float_arg(where, raw, m.group(3))
    elif isinstance(raw, dict):
        if len(raw) != 1 or next(iter(raw)) not in ("uniform", "normal"):
            where.fail(raw, "a distribution table must have exactly one key, uniform, normal or choice")
        kind, args = next(iter(raw.items()))
        if not isinstance(args, list) or len(args) != 2:
            where.key(kind).fail(args, "must be an array of two numbers")
        a = number(where.key(kind).index(0), args[0])
        b = number(where.key(kind).index(1), args[1])
    else:
        v = number(where, raw)
        check_range(where, raw, v, lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open)
        return Fixed(v * scale)
    if kind == "uniform":
        if b < a:
            where.fail(raw, f"uniform(a, b) needs a <= b, got a = {a!r}, b = {b!r}")
        dist: Dist = Uniform(a, b)
    else:
        if b < 0:
            where.fail(raw, f"normal(mu, sigma) needs sigma >= 0, got sigma = {b!r}")
        dist = Normal(a, b)
    s_lo, s_hi = dist.support
    support = f"support [{s_lo:g}, {s_hi:g}] "
    check_range(where, raw, s_lo, lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open, what=support)
    check_range(where, raw, s_hi, lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open, what=support)
    if scale != 1.0:
        dist = Uniform(a * scale, b * scale) if kind == "uniform" else Normal(a * scale, b * scale)
    return dist


def _float_arg(where: Where, raw: str, text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        where.fail(raw, f"{text!r} is not a number")
    if v != v or v in (float("inf"), float("-inf")):
        where.fail(raw, "distribution parameters must be finite")
    return v


def draw(dist: Dist, key: jax.Array, dtype) -> jnp.ndarray:
    """One value of ``dist`` (a scalar array of ``dtype``); jittable."""
    if isinstance(dist, Fixed):
        return jnp.asarray(dist.value, dtype)
    if isinstance(dist, Choice):
        i = jax.random.randint(key, (), 0, len(dist.values))
        return jnp.asarray(dist.values, dtype)[i]
    if isinstance(dist, Bernoulli):
        # u in [0, 1): p = 1 always gives 1, p = 0 never does.
        return (jax.random.uniform(key, (), dtype) < dist.p).astype(dtype)
    if isinstance(dist, Uniform):
        u = jax.random.uniform(key, (), dtype)
        return jnp.asarray(dist.low, dtype) + jnp.asarray(dist.high - dist.low, dtype) * u
    t = NORMAL_TRUNCATION_SIGMAS
    z = jax.random.truncated_normal(key, -t, t, (), dtype)
    return jnp.asarray(dist.mean, dtype) + jnp.asarray(dist.std, dtype) * z
