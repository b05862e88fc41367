"""Pulse-width modulation of on/off thrusters (paper, Sec. "Model based Open Loop
Simulation": one PWM unit per thruster at 10 Hz), and its smooth average.

Promises:

* ``timing.actuation == "pwm"`` (the paper's hardware): a magnitude command
  ``T_k*`` in ``[0, T_max]`` becomes, in every PWM period, an opening from the
  start of the period for ``T_k*/T_max`` of it, rounded to the substep (the
  10 ms quantum). Openings shorter than the minimum on-time round to zero or up
  to the minimum on-time, whichever is nearer. The command is held (zero-order
  hold) for the whole control step, so every period repeats the same pattern.
  The pattern is boolean; its derivative in the command is zero (rounding).
* ``timing.actuation == "average"``: every valve is "open" by the fraction
  ``clip(T_k*/T_max, 0, 1)`` in every substep, i.e. it delivers the PWM
  period's average thrust continuously, without rounding or minimum on-time.
  The pattern is a float in ``[0, 1]``, differentiable in the command inside
  ``(0, T_max)`` (``docs/model.md``, "Actuation and gradients").
* :func:`control_pattern` gives either pattern for every substep of a control
  step; :func:`control_command` is what it expands (the on-substeps, or the
  duty) and :func:`block_pattern` expands it at any substeps of the step, the
  same values (a block of substeps needs no ``(S, ..., N)`` pattern);
  :func:`apply_faults` applies stuck valves to either, from each
  fault's onset (:func:`faults_begun`: a fault acts in the substeps that start
  at or after its ``fault_start_s``, to half a substep).
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from formation.params import Timing


def on_substeps(magnitude_n: jnp.ndarray, max_thrust_n: jnp.ndarray, timing: Timing) -> jnp.ndarray:
    """Substeps each thruster is open per PWM period.

    Args:
        magnitude_n: ``(..., N)`` commanded thrust magnitudes, N (clipped to
            ``[0, max_thrust_n]``; NaN counts as 0).
        max_thrust_n: ``(..., N)`` full thrust, N.
        timing: the static time grid.

    Returns:
        ``(..., N)`` int32 on-substeps in ``[0, substeps_per_period]``.
    """
    period = timing.substeps_per_period
    n = jnp.round(duty(magnitude_n, max_thrust_n) * period)
    m = timing.min_on_substeps
    if m > 1:
        n = jnp.where((n > 0) & (n < m), jnp.where(n >= 0.5 * m, m, 0), n)
    return n.astype(jnp.int32)


def duty(magnitude_n: Float[Array, "*b n"], max_thrust_n: Float[Array, "*b n"]) -> Float[Array, "*b n"]:
    """Commanded fraction of full thrust, ``clip(T*/T_max, 0, 1)`` (NaN counts as 0)."""
    return jnp.clip(jnp.nan_to_num(magnitude_n / max_thrust_n, nan=0.0), 0.0, 1.0)


def valve_open(on: jnp.ndarray, substep_index: jnp.ndarray, timing: Timing) -> jnp.ndarray:
    """Whether each valve is open at a substep of the control step.

    Args:
        on: ``(..., N)`` on-substeps per period (from :func:`on_substeps`).
        substep_index: index of the substep within the control step.
        timing: the static time grid.

    Returns:
        ``(..., N)`` bool.
    """
    return (substep_index % timing.substeps_per_period) < on


def control_command(magnitude_n: Float[Array, "*b n"], max_thrust_n: Float[Array, "*b n"], timing: Timing) -> Int[Array, "*b n"] | Float[Array, "*b n"]:
    """What :func:`control_pattern` expands over the substeps: the ``(..., N)``
    int32 on-substeps per period (``"pwm"``, :func:`on_substeps`) or the open
    fraction (``"average"``, :func:`duty`)."""
    if timing.actuation == "average":
        return duty(magnitude_n, max_thrust_n)
    return on_substeps(magnitude_n, max_thrust_n, timing)


def block_pattern(command: Int[Array, "*b n"] | Float[Array, "*b n"], substep_index: Int[Array, "k"], timing: Timing) -> Bool[Array, "k *b n"] | Float[Array, "k *b n"]:
    """The rows of :func:`control_pattern` at some substeps of the control step.

    Args:
        command: ``(..., N)`` from :func:`control_command`.
        substep_index: ``(K,)`` int32 indices of substeps within the control step.
        timing: the static time grid.

    Returns:
        ``(K, ..., N)``: bool valve states (``"pwm"``) or the open fraction
        (``"average"``), equal to those rows of :func:`control_pattern`.
    """
    k = substep_index.shape[0]
    if timing.actuation == "average":
        return jnp.broadcast_to(command, (k,) + command.shape)
    index = substep_index.reshape((k,) + (1,) * command.ndim)
    return valve_open(command[None], index, timing)


def control_pattern(
    magnitude_n: Float[Array, "*b n"], max_thrust_n: Float[Array, "*b n"], timing: Timing
) -> Bool[Array, "s *b n"] | Float[Array, "s *b n"]:
    """The valves over every substep of one control step, before faults.

    Args:
        magnitude_n: ``(..., N)`` commanded thrust magnitudes, N.
        max_thrust_n: ``(..., N)`` full thrust, N.
        timing: the static time grid; ``timing.actuation`` picks the form.

    Returns:
        ``(S, ..., N)`` with ``S = timing.substeps_per_control``: bool valve
        states (``"pwm"``) or the float open fraction in ``[0, 1]``
        (``"average"``, the same in every substep).
    """
    command = control_command(magnitude_n, max_thrust_n, timing)
    return block_pattern(command, jnp.arange(timing.substeps_per_control, dtype=jnp.int32), timing)


def faults_begun(fault_start_s: jnp.ndarray, time_s: jnp.ndarray, timing: Timing, substep_index: jnp.ndarray | None = None) -> jnp.ndarray:
    """Whether each thruster's fault has begun, in every substep of a control step.

    Args:
        fault_start_s: ``(..., N)`` onset of each thruster's fault, s.
        time_s: the control step's start time, s (scalar).
        timing: the static time grid.
        substep_index: optional ``(K,)`` int32 substeps of the step (as
            :func:`block_pattern`); ``None``: all ``S`` of them.

    Returns:
        ``(S, ..., N)`` (or ``(K, ..., N)``) bool: substep ``j`` starts at
        ``time_s + j dt`` at or after the onset (half a substep of tolerance,
        so an onset on the grid is not shifted by float drift in the clock).
    """
    if substep_index is None:
        j = jnp.arange(timing.substeps_per_control, dtype=fault_start_s.dtype)
    else:
        j = substep_index.astype(fault_start_s.dtype)
    j = j.reshape(j.shape + (1,) * fault_start_s.ndim)
    t = jnp.asarray(time_s, fault_start_s.dtype) + j * timing.substep_dt_s
    return t >= fault_start_s[None] - 0.5 * timing.substep_dt_s


def apply_faults(open_: jnp.ndarray, stuck_closed: jnp.ndarray, stuck_open: jnp.ndarray, begun: jnp.ndarray | None = None) -> jnp.ndarray:
    """Valve state after faults: stuck-open wins over stuck-closed.

    ``open_`` is a bool pattern or a float open fraction (``"average"``
    actuation); a stuck-open valve is then fully open (1), a stuck-closed one
    shut (0). ``begun`` (broadcast against ``open_``, e.g. from
    :func:`faults_begun`) limits the faults to where they have begun; ``None``:
    everywhere (a fault from t = 0).
    """
    if begun is not None:
        stuck_closed, stuck_open = stuck_closed & begun, stuck_open & begun
    if open_.dtype == jnp.bool_:
        return (open_ & ~stuck_closed) | stuck_open
    return jnp.where(stuck_open, 1.0, jnp.where(stuck_closed, 0.0, open_)).astype(open_.dtype)
