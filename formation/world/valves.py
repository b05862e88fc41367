"""A control step's valves as the substep loops read them: the command
before its expansion (:class:`ValveCommand`), the whole pattern and whether
it repeats (:class:`ValvePattern`), each substep's drive from them, and the
step's per-valve sums (split out of :mod:`formation.world.substeps`).

Promises:

* :func:`whole_drive`: the drive of every substep of a whole ``(S, A, N)``
  pattern, :func:`formation.slider.drive_sums` bit for bit; a
  :class:`ValvePattern` that repeats every PWM period has its first
  period's drive summed (from its command, valve by valve) and repeated
  (one branch per batch under ``vmap``: the whole pattern's sums if any
  table's pattern does not repeat); under ``vmap`` the batch's drive is
  computed substep-major, so that the substep loop reads contiguous rows.
* :func:`block_columns`, :func:`column_drive`, :func:`column_sums`: a block
  of substeps' rows of the pattern, valve by valve, its drive and its sums,
  the same products and sums in the same order as the whole pattern's.
* :func:`pattern_sums`: the step's per-valve sums over its substeps.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from formation import pwm
from formation import slider as slider_model
from formation.pytree import pytree_dataclass
from formation.world import broadphase
from formation.world.params import WorldParams


@pytree_dataclass
class ValveCommand:
    """A control step's valve command, before its expansion over the substeps.

    Attributes:
        command: ``(A, N)`` :func:`formation.pwm.control_command` (int32
            on-substeps per period, or the open fraction).
        time_s: scalar, the step's start time, s (fault onsets).
    """

    command: jnp.ndarray
    time_s: jnp.ndarray


@pytree_dataclass
class ValvePattern:
    """A control step's whole valve pattern, and whether it repeats.

    Attributes:
        is_open: ``(S, A, N)`` valves after faults (bool, or open fractions).
        periodic: scalar bool: every row equals the row one PWM period
            earlier (no command delay, and no stuck valve whose fault begins
            inside the step), so the drive of the first period's rows, repeated,
            is the drive of every substep (:func:`whole_drive`).
        command: ``(A, N)`` the :func:`formation.pwm.control_command` the
            pattern expands (:func:`whole_drive` builds the first period's
            rows from it, :func:`block_columns`).
        time_s: scalar, the step's start time, s (fault onsets).
    """

    is_open: jnp.ndarray
    periodic: jnp.ndarray
    command: jnp.ndarray
    time_s: jnp.ndarray


def block_columns(params: WorldParams, valves: ValveCommand, index) -> list:
    """Valve by valve, the ``(K, A)`` states after faults at the substeps
    ``index`` ``(K,)``: the columns of those rows of
    :func:`formation.world.step.step`'s full pattern. One array per valve:
    a ``(K, A, N)`` block, read by the drive's and the sums' consumers, is a
    buffer XLA materializes (800 bytes at 25 x 4 x 8)."""
    th, timing = params.slider.thrusters, params.slider.timing
    columns = []
    for k in range(valves.command.shape[-1]):
        pattern = pwm.block_pattern(valves.command[..., k], index, timing)
        begun = pwm.faults_begun(th.fault_start_s[..., k], valves.time_s, timing, index)
        columns.append(pwm.apply_faults(pattern, th.stuck_closed[..., k], th.stuck_open[..., k], begun))
    return columns


def column_drive(columns: list, coef, thrust_per_open) -> slider_model.Drive:
    """:func:`formation.slider.drive_sums` of a pattern given valve by valve
    (``(K, A)`` columns): the same products and sums in the same order."""
    open_f = [c.astype(thrust_per_open.dtype) for c in columns]

    def open_sum(weight):
        total = open_f[0] * weight[..., 0]
        for k in range(1, len(open_f)):
            total = total + open_f[k] * weight[..., k]
        return total

    return slider_model.Drive(fx=open_sum(coef[..., 0, :]), fy=open_sum(coef[..., 1, :]), tau=open_sum(coef[..., 2, :]), thrust_n=open_sum(thrust_per_open))


def column_sums(columns: list, ys, dtype, trace: bool):
    """:func:`pattern_sums` of a pattern given valve by valve: each valve's
    sums over the block's substeps, stacked to ``(A, N)``."""
    alive, supply = ys.pop("alive"), ys.pop("supply")
    masked = [jnp.where(alive, c, jnp.zeros_like(c)) for c in columns]
    ys = dict(
        ys,
        valve_open_sum=jnp.stack([jnp.sum(m, axis=0, dtype=dtype) for m in masked], axis=-1),
        supply_open_sum=jnp.stack([jnp.sum(c.astype(dtype) * supply, axis=0) for c in columns], axis=-1),
    )
    if trace:
        ys["valve_open"] = jnp.stack(masked, axis=-1)
    return ys


def _pattern_drive(operand, consts):
    is_open, _ = operand
    return slider_model.drive_sums(is_open, *consts)


def _period_drive(operand, consts):
    """:func:`_pattern_drive` of a pattern that repeats every period: the
    first period's rows (summed before the branch, its operand: fused into
    the repetition XLA CPU summed them again for every substep), repeated
    as whole blocks (as a tile, a broadcast, it computed each element's
    source index). The same products and sums of the same values, so the
    same bits."""
    is_open, rows = operand
    repeats = is_open.shape[0] // jax.tree.leaves(rows)[0].shape[0]
    return jax.tree.map(lambda r: jnp.concatenate([r] * repeats, axis=0), rows)


def whole_drive(valves, coef, thrust_per_open, params: WorldParams):
    """The drive of every substep at once, for a whole ``(S, A, N)`` pattern
    (``None`` for a :class:`ValveCommand`: its blocks build their own). A
    :class:`ValvePattern` that repeats has its first period's drive repeated
    (one branch per batch under ``vmap``, the whole pattern's if any table's
    does not repeat): summed over all ``S`` rows, the four drive sums read
    the ``(E, S, A, N)`` pattern in 8 strided columns each and were 12-15 %
    of a 4,096 x 4 world step (docs/performance.md, "The world step")."""
    if isinstance(valves, ValveCommand):
        return None
    if not isinstance(valves, ValvePattern):
        return _drive(valves, None, None, coef, thrust_per_open)
    period = params.slider.timing.substeps_per_period
    # The first period's rows from the command, valve by valve (contiguous
    # (A,) operands; the same bits as drive_sums of the pattern's rows): from
    # the (S, A, N) pattern each of the four sums read 8 strided columns
    # (docs/performance.md, "The world step": 1.04x).
    command = ValveCommand(command=valves.command, time_s=valves.time_s)
    rows = column_drive(block_columns(params, command, jnp.arange(period, dtype=jnp.int32)), coef, thrust_per_open)
    return _drive(valves.is_open, valves.periodic, rows, coef, thrust_per_open)


def _plain_drive(is_open, periodic, rows, coef, thrust_per_open):
    """:func:`whole_drive`'s drive: the pattern's sums (``periodic`` None),
    or the repeated period's rows where the batch's patterns repeat. The
    batch's branch is the pattern's sums if any table's pattern does not
    repeat (``broadphase.batch_cond`` runs its first branch for the batch
    when any member's predicate holds, so that branch must be right for
    every member: the sums are, the period's rows are not)."""
    if periodic is None:
        return slider_model.drive_sums(is_open, coef, thrust_per_open)
    return broadphase.batch_cond(~periodic, _pattern_drive, _period_drive, (is_open, rows), (coef, thrust_per_open))


@jax.custom_jvp
def _drive(is_open, periodic, rows, coef, thrust_per_open):
    """:func:`_plain_drive`, laid out substep-major under ``vmap``: the
    batch's ``(E, S, A)`` drive is computed as ``(S, E, A)`` arrays (the
    period's rows turned once, ``(P, E, A)``, then repeated; or the sums of
    the turned pattern) and handed out turned back, so that the substep
    loop's own turn of its input to ``(S, E, A)`` cancels it and each
    substep reads a contiguous row. Summed in the ``(E, S, A)`` layout, the
    drive went through four transposing copies of all ``S`` rows a step (5.5
    % of a 4,096 x 4 world step; ``docs/performance.md``). The same values,
    bit for bit (the same products and sums); derivatives are the plain
    call's."""

    @jax.custom_batching.custom_vmap
    def drive(is_open, periodic, rows, coef, thrust_per_open):
        return _plain_drive(is_open, periodic, rows, coef, thrust_per_open)

    @drive.def_vmap
    def _rule(axis_size, in_batched, is_open, periodic, rows, coef, thrust_per_open):
        args = (is_open, periodic, rows, coef, thrust_per_open)
        is_open, periodic, rows, coef, thrust_per_open = broadphase.with_batch_axis(args, tuple(in_batched), axis_size)

        # The plain branches on the turned operands, (S, E, ...) and (P, E, A);
        # the pattern is turned inside its branch, which alone reads it.
        turn = functools.partial(jax.tree.map, lambda x: jnp.swapaxes(x, 0, 1))

        def pattern(operand, consts):
            return _pattern_drive((turn(operand[0]), None), consts)

        def period(operand, consts):
            return _period_drive(turn(operand), consts)

        operand, consts = (is_open, rows), (coef, thrust_per_open)
        if periodic is None:
            out = pattern(operand, consts)
        else:
            # One branch for the batch, as _plain_drive's batch_cond.
            out = jax.lax.cond(jnp.all(periodic), period, pattern, operand, consts)
        out = turn(out)
        return out, jax.tree.map(lambda _: True, out)

    return drive(is_open, periodic, rows, coef, thrust_per_open)


@_drive.defjvp
def _drive_jvp(primals, tangents):
    return jax.jvp(_plain_drive, primals, tangents)


def pattern_sums(is_open, ys, dtype, trace: bool):
    """The step's per-valve sums over its substeps, ``(A, N)`` each: the
    substeps each valve was open in while its slider was not lost, and the
    open substeps weighted by the supply factor; with ``trace``
    (``trace_substeps``) also that ``(S, A, N)`` pattern of the valves that
    fired (``valve_open``). Summed here, where the pattern is the branch's
    operand (read from memory): outside the branch XLA CPU re-evaluated the
    command's PWM for every substep in each consumer (docs/performance.md,
    "Sweeps")."""
    alive, supply = ys.pop("alive"), ys.pop("supply")
    valve_open = jnp.where(alive[:, :, None], is_open, jnp.zeros_like(is_open))
    open_f = is_open.astype(dtype)
    ys = dict(ys, valve_open_sum=jnp.sum(valve_open, axis=0, dtype=dtype), supply_open_sum=jnp.sum(open_f * supply[..., None], axis=0))
    if trace:
        ys["valve_open"] = valve_open
    return ys
