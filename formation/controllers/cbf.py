"""Collision avoidance: a control barrier function (CBF) safety filter on the commanded force.

Promises:

* :func:`gains` are the filter's gains (every controller that offers it has
  them; ``cbf = 0``, the default, leaves the command untouched bit for bit).
* :func:`filter_wrench` takes one agent's body wrench and the observation the
  controller acted on (the Kalman-filtered one when ``estimator = 1``) and
  returns the wrench whose force is the closest (least-squares) to the
  commanded one that satisfies one barrier constraint per visible neighbour;
  the torque is left alone. Only sensed neighbour information is used:
  relative position ``rho`` and relative velocity ``nu`` in the body axes.
* Where every constraint holds already (neighbours far apart or separating)
  the force comes back unchanged (exactly: the projection adds nothing).

The barrier, per pair ``(i, j)`` with ``p = p_i - p_j``, ``v = v_i - v_j``:
``h = |p|^2 - d^2`` (``d = cbf_distance_m``, centre to centre) is of relative
degree 2 in the accelerations (``h' = 2 p.v``, ``h'' = 2|v|^2 + 2 p.(a_i -
a_j)``), so the filter asks for the exponential CBF condition of Nguyen and
Sreenath (ACC 2016, "Exponential control barrier functions for enforcing high
relative-degree safety-critical constraints"): ``h'' + k1 h' + k0 h >= 0``
with both poles at ``-lambda`` (``k1 = 2 lambda``, ``k0 = lambda^2``,
``lambda = cbf_rate_1_s``), which keeps ``h >= 0`` when it starts so. Each
agent knows only its own acceleration; as in the reciprocal safety barrier
certificates of Wang, Ames and Egerstedt (IEEE T-RO 33(3), 2017) each takes
half of the pair's condition (``cbf_share = 0.5``; 1: all of it, for a
neighbour that may not do its part, such as one squeezed by others):

    2 p.a_i >= -s (2 |v|^2 + 2 k1 p.v + k0 h)        (s = cbf_share; the neighbour does the rest)

Dot products do not depend on the frame, so the condition is written in the
body axes with ``p = -rho``, ``v = -nu`` and ``a_i = f / m`` (the design
mass). A constraint ``n.a >= c`` with ``n = 2 p`` is a half plane of
accelerations; the force is projected onto their intersection with the disc
``|a| <= max_force_n / m`` by Dykstra's alternating projections (a fixed
number of passes, :data:`SWEEPS`; one neighbour within the limit: the closed
form ``a + max(0, c - n.a) n / |n|^2``), so the safe command is sought among
the forces the controller may ask; with the default rate and the
controllers' closing speeds (0.15 m/s, 0.3 m/s head-on) the largest braking
the filter asks is ``|v|^2 / (2 (|p| - d))`` at the start of its action, within
the 0.18 m/s^2 that 0.8 N gives (``docs/policies.md``, "Collision avoidance").
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from formation.controllers.base import Gain, clip_norm
from formation.params import PAPER_DIAMETER_M

#: Dykstra passes over the neighbour constraints (one is exact for one
#: neighbour; with several, each pass moves the force closer to the nearest
#: point of their intersection).
SWEEPS = 12

#: The default safety distance, centre to centre, m: two discs of the paper's
#: 350 mm diameter touch at 0.35 m; 10 cm of margin for 2-5 cm sensing noise.
DEFAULT_DISTANCE_M = PAPER_DIAMETER_M + 0.10


def gains() -> dict[str, Gain]:
    """The filter's gains (off by default: today's results stay as they are)."""
    return {
        "cbf": Gain(0.0, "1: CBF collision-avoidance filter on the commanded force (formation.controllers.cbf); 0: off", lo=0.0, hi=1.0),
        "cbf_distance_m": Gain(DEFAULT_DISTANCE_M, "safe centre-to-centre distance d of the barrier |p|^2 - d^2, m (contact at 0.35 m)", lo=0.0, lo_open=True),
        "cbf_share": Gain(0.5, "share of each pair's condition an agent takes: 0.5 reciprocal (the neighbour does the rest), 1 all of it", lo=0.0, lo_open=True, hi=1.0),
        "cbf_rate_1_s": Gain(1.0, "lambda: both poles of h'' + 2 lambda h' + lambda^2 h >= 0 at -lambda, 1/s", lo=0.0, lo_open=True),
    }


def constraints(g: dict, rho, nu, mask):
    """``(n, c)``, ``(K, 2)`` and ``(K,)``: the half planes ``n . a >= c`` of accelerations (body axes).

    ``rho``, ``nu``: ``(K, 2)`` neighbour position and velocity relative to self,
    body axes; ``mask``: ``(K,)`` which slots hold a neighbour (others give ``n = 0``,
    ``c = -1``: always satisfied).
    """
    lam = g["cbf_rate_1_s"]
    k1, k0 = 2.0 * lam, lam * lam
    p, v = -rho, -nu  # own minus neighbour
    h = jnp.sum(p * p, axis=-1) - g["cbf_distance_m"] ** 2
    pv = jnp.sum(p * v, axis=-1)
    vv = jnp.sum(v * v, axis=-1)
    n = 2.0 * p
    c = -g["cbf_share"] * (2.0 * vv + 2.0 * k1 * pv + k0 * h)
    return jnp.where(mask[:, None], n, 0.0), jnp.where(mask, c, -1.0)


def project(a, n, c, sweeps: int, a_max=None):
    """The point of ``{x : n_k . x >= c_k for all k}`` (and ``|x| <= a_max`` if given)
    nearest ``a``: Dykstra's alternating projections, ``sweeps`` passes over the sets.

    Inactive constraints add nothing, so ``a`` comes back exactly when it is feasible.
    With the disc, the last projection of each pass is onto it: the result is
    always within ``a_max`` (a half plane may then be missed where the sets do not meet).
    """
    n2 = jnp.maximum(jnp.sum(n * n, axis=-1), 1e-12)
    k_sets = n.shape[0]

    def half_plane(k, carry):
        x, corr = carry
        y = x + corr[k]
        step = jnp.maximum(0.0, c[k] - n[k] @ y) / n2[k]
        x2 = y + step * n[k]
        return x2, corr.at[k].set(y - x2)

    def sweep(_, carry):
        x, corr = jax.lax.fori_loop(0, k_sets, half_plane, carry)
        if a_max is None:
            return x, corr
        y = x + corr[k_sets]
        norm = jnp.sqrt(jnp.sum(y * y))
        # (a hair of slack: a command saturated at the limit is left as it is)
        x2 = jnp.where(norm > a_max * (1.0 + 1e-6), y * (a_max / jnp.maximum(norm, 1e-12)), y)
        return x2, corr.at[k_sets].set(y - x2)

    extra = 0 if a_max is None else 1
    x, _ = jax.lax.fori_loop(0, sweeps, sweep, (a, jnp.zeros((k_sets + extra, a.shape[0]), a.dtype)))
    return x


def filter_wrench(g: dict, obs, wrench):
    """The body wrench with its force made safe (``cbf = 1``) or unchanged (``cbf = 0``).

    Args:
        g: the controller's gains (with :func:`gains`' entries and ``mass_kg``, ``max_force_n``).
        obs: the observation the controller acted on (one agent; slots masked by ``neighbour_mask``).
        wrench: ``(3,)`` body ``[f_x, f_y, tau]``.

    Returns:
        ``(3,)`` body wrench.
    """
    n, c = constraints(g, obs.neighbour_position_m, obs.neighbour_velocity_m_s, obs.neighbour_mask)
    a = wrench[:2] / g["mass_kg"]
    a_safe = project(a, n, c, SWEEPS, g["max_force_n"] / g["mass_kg"])
    # Exactly the command where nothing was active (clip_norm is not exact at the limit).
    changed = jnp.any(a_safe != a)
    f = jnp.where(changed, clip_norm(g["mass_kg"] * a_safe, g["max_force_n"]), wrench[:2])
    safe = jnp.concatenate([f, wrench[2:]])
    return jnp.where(g["cbf"] > 0.5, safe, wrench)


def barrier(g: dict, rho):
    """``(K,)`` ``h = |rho|^2 - d^2`` (m^2): negative inside the safety distance (for tests and plots)."""
    return jnp.sum(rho * rho, axis=-1) - g["cbf_distance_m"] ** 2
