"""The substep loops of a world control step (one environment; ``vmap``
over environments): what one substep hands the next, the contacts and edges
between substeps, and the two loops :func:`formation.world.step.step`
chooses between.

Promises:

* :func:`full_substeps`: every substep, the sliders' own physics
  (:func:`formation.slider.flight_substep`), the docking weld, the contact
  work when some pair is within reach or touching
  (:func:`formation.world.broadphase.when_any`), then the edges.
* :func:`free_substeps`: the sliders' own physics only, for a control step
  that :func:`formation.world.freeflight.free_flight` clears (bit for bit
  the full loop's result there); below ``SWEEP_MIN_AGENTS`` it records each
  pair's closest approach as the full loop's contact gate does.
* Both take ``plain`` (static): the loop without the grounding and freezing
  selects, for a step without grounded or lost sliders
  (:func:`formation.world.plain.plain_or_masked`).
* Both return, beside the carry, the step's per-valve sums over its
  substeps (``valve_open_sum``, ``supply_open_sum``, ``(A, N)``) and, with
  ``trace_substeps``, the fired valves ``valve_open`` ``(S, A, N)`` and the states.
* Both sum the step's per-substep drive (:func:`formation.slider.drive_sums`)
  from the per-valve weights they are handed, so that the weights arrive
  computed (``docs/performance.md``, "Third pass").
* A :class:`~formation.world.valves.ValvePattern`'s drive is
  :func:`formation.world.valves.whole_drive`'s (a repeating pattern's first
  period, repeated: the whole pattern's drive bit for bit).
* The valves come as the ``(S, A, N)`` pattern after faults (bare, or in a
  :class:`~formation.world.valves.ValvePattern`), or as a
  :class:`~formation.world.valves.ValveCommand` (``substep_chunk > 0``, no command delay): then each
  block of ``substep_chunk`` substeps expands its own rows of the same pattern
  (:func:`formation.pwm.block_pattern`, faults from their onsets), so no
  buffer of the program holds all ``S`` substeps' valves. The states are
  those of the pattern's loop bit for bit (``"pwm"``: each drive term is a
  weight times 0 or 1); the per-valve sums are added block by block.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from formation import slider as slider_model
from formation.pytree import pytree_dataclass
from formation.world import broadphase, latch
from formation.world import valves as valves_mod
from formation.world.contact import bumper_edges_xy, drop_edges_xy, edge_touches, pair_dist2
from formation.world.params import WorldParams


@pytree_dataclass
class WorldCarry:
    """What one substep of the world hands the next (one environment).

    Attributes:
        flight: :class:`formation.slider.FlightCarry` of the ``A`` sliders.
        lost: ``(A,)`` bool.
        contact: ``(A, A)`` bool, pairs that exchanged an impulse so far this step.
        n_contact: ``(A,)`` int32 contact impulses so far this step.
        touching: ``(A, A)`` bool, touching at the end of the substep.
        pair_events: ``(A, A)`` int32, touches begun so far this step.
        impact: ``(A, A)`` largest approach speed of a touch begun this step, m/s.
        min_dist2: ``(A, A)`` smallest squared centre distance this step, m^2
            (tables below ``SWEEP_MIN_AGENTS``; ``inf`` above, see :func:`step`).
        edge: ``(A,)`` bool, bounced off an edge so far this step.
        n_edge: ``(A,)`` int32 edge impulses so far this step.
        edge_touching: ``(A,)`` bool, touching an edge at the end of the substep.
        n_edge_events: ``(A,)`` int32 edge touches begun so far this step.
        used_kg: ``(A,)`` air drawn so far this step, kg.
    """

    flight: slider_model.FlightCarry
    lost: jnp.ndarray
    contact: jnp.ndarray
    n_contact: jnp.ndarray
    touching: jnp.ndarray
    pair_events: jnp.ndarray
    impact: jnp.ndarray
    min_dist2: jnp.ndarray
    edge: jnp.ndarray
    n_edge: jnp.ndarray
    edge_touching: jnp.ndarray
    n_edge_events: jnp.ndarray
    used_kg: jnp.ndarray


def _weld_branch(kin, consts):
    return latch.weld(kin, *consts), jnp.zeros((), bool)


def _interactions(params: WorldParams, kin, grounded, carry: WorldCarry, group, in_use=None):
    """Contacts (and their events), then edges, on the inertial positions and
    velocities of ``kin``. ``in_use`` (scalar bool or None): False for an
    environment whose step the caller will discard (:func:`full_substeps`),
    whose contact gate then counts as closed.

    Returns ``(kin, lost, carry)``: the carry's contact and edge records
    updated (not its flight, lost or air).
    """
    a = params.n_agents
    radius = params.slider.platform.radius_m
    lost = carry.lost
    active = ~lost
    x, y, vx, vy = kin.x, kin.y, kin.vx, kin.vy
    contact, n_contact, touching, pair_events, impact = carry.contact, carry.n_contact, carry.touching, carry.pair_events, carry.impact
    min_dist2 = carry.min_dist2
    if a > 1:
        w = jnp.where(grounded, 0.0, 1.0 / params.slider.platform.mass_kg)
        consts = (radius, w, params.contact_restitution, active, group)
        # The contact work (and the (A, A) bookkeeping) only when some pair
        # is within reach or still touching: exactly a no-op otherwise; under
        # vmap it runs for the batch if any environment needs it. Latched
        # pairs (one group) are neither.
        near, dist2, band = broadphase.gate(x, y, radius, active, group)
        if dist2 is not None:
            # The gate's distances give the closest approach for free.
            both = active[:, None] & active[None, :] & (group[:, None] != group[None, :])
            min_dist2 = jnp.where(both, jnp.minimum(min_dist2, dist2), min_dist2)
        # The touches (events, approach speeds) and impulses: the gate's
        # sorted band (large tables) goes along.
        branch = functools.partial(broadphase.contact_branch, params.contact_passes)
        state = (x, y, vx, vy, contact, n_contact, touching, pair_events, impact)
        consts = consts if band is None else (*consts, band)
        state, _ = broadphase.when_any(_in_use(near | jnp.any(touching), in_use), branch, state, consts)
        x, y, vx, vy, contact, n_contact, touching, pair_events, impact = state
    # Edges last: whatever RK4 and the contact corrections did, every disc
    # ends the substep inside the table (bumper) or is lost (drop).
    size = params.table.size_m
    x_in, y_in = x, y
    if params.edge_mode == "bumper":
        edge_touching, edge_began = edge_touches(x, y, radius, size, active, carry.edge_touching)
        x, y, vx, vy, hit_edge = bumper_edges_xy(x, y, vx, vy, radius, size, params.table.edge_restitution, active)
        lost_after = lost
    else:
        x, y, vx, vy, hit_edge = drop_edges_xy(x, y, vx, vy, size, active)
        edge_touching, edge_began = hit_edge, hit_edge  # lost at once: one event
        lost_after = lost | hit_edge
    # A clamped coordinate is exactly the edge: its compensation is cleared.
    kin = kin.replace(
        x=x, y=y, vx=vx, vy=vy,
        x_lo=jnp.where(x == x_in, kin.x_lo, 0.0),
        y_lo=jnp.where(y == y_in, kin.y_lo, 0.0),
    )  # fmt: skip
    carry = carry.replace(
        contact=contact,
        n_contact=n_contact,
        touching=touching,
        pair_events=pair_events,
        impact=impact,
        min_dist2=min_dist2,
        edge=carry.edge | hit_edge,
        n_edge=carry.n_edge + hit_edge.astype(jnp.int32),
        edge_touching=edge_touching,
        n_edge_events=carry.n_edge_events + edge_began.astype(jnp.int32),
    )
    return kin, lost_after, carry


def _check_chunk(s: int, chunk: int) -> None:
    """``substep_chunk`` must divide the control step's ``S`` substeps."""
    if s % chunk:
        raise ValueError(f"substep_chunk {chunk} must divide the {s} substeps of a control step")


def _scan(one, init, xs, chunk: int):
    """``lax.scan(one, init, xs)`` over the ``S`` substeps, or (``0 < chunk < S``,
    ``WorldParams.substep_chunk``) nested scans over ``S / chunk`` blocks of
    ``chunk`` substeps: the same body in the same order, so the same result
    bit for bit. Why: XLA:CPU runs a loop body on the calling thread, thunk
    after thunk, only when every buffer it touches is at most 512 bytes; the
    per-substep rows of the ``(S, A)`` inputs and outputs are sliced from
    buffers of ``S x A`` values, which blocks make small (``docs/performance.md``,
    "The PettingZoo step")."""
    s = jax.tree.leaves(xs)[0].shape[0]
    if not 0 < chunk < s:
        return jax.lax.scan(one, init, xs)
    _check_chunk(s, chunk)
    blocks = jax.tree.map(lambda x: x.reshape((s // chunk, chunk) + x.shape[1:]), xs)
    carry, ys = jax.lax.scan(lambda c, b: jax.lax.scan(one, c, b), init, blocks)
    return carry, jax.tree.map(lambda y: y.reshape((s,) + y.shape[2:]), ys)


def _indexed(drive):
    """The loop's inputs: each substep's drive and its unbatched index (the
    flight substep's buffered stages branch on it, ``formation.buffered``)."""
    return drive, jnp.arange(jax.tree.leaves(drive)[0].shape[0], dtype=jnp.int32)


def _loop(one, init, valves, drive, params: WorldParams, coef, thrust_per_open):
    """The substep loop of ``one`` over a control step, and the step's
    per-valve sums (:func:`~formation.world.valves.pattern_sums`). ``valves``: the ``(S, A, N)``
    pattern (``drive``: :func:`~formation.world.valves.whole_drive`, then :func:`_scan`), or a
    :class:`~formation.world.valves.ValveCommand`: then each block of ``substep_chunk`` substeps
    builds its rows of the pattern and of the drive (``(chunk, A)`` rows,
    under XLA:CPU's 512-byte sequential limit at up to four sliders), runs
    them and adds its sums; the blocks run in a ``lax.scan`` over their index
    (nothing ``(S, ...)`` goes in or out of it but the trace)."""
    dtype, trace = coef.dtype, params.trace_substeps
    if not isinstance(valves, valves_mod.ValveCommand):
        # Under vmap the drive comes substep-major (formation.world.valves:
        # the loop's turn of its input to (S, E, A) cancels the drive's).
        carry, ys = _scan(one, init, _indexed(drive), params.substep_chunk)
        is_open = valves.is_open if isinstance(valves, valves_mod.ValvePattern) else valves
        return carry, valves_mod.pattern_sums(is_open, ys, dtype, trace)
    s, chunk = params.slider.timing.substeps_per_control, params.substep_chunk
    _check_chunk(s, chunk)

    def block(carry, first):
        index = first + jnp.arange(chunk, dtype=jnp.int32)
        columns = valves_mod.block_columns(params, valves, index)
        carry, ys = jax.lax.scan(one, carry, (valves_mod.column_drive(columns, coef, thrust_per_open), index))
        return carry, valves_mod.column_sums(columns, ys, dtype, trace)

    if chunk == s:
        return block(init, jnp.zeros((), jnp.int32))

    def blocks(c, first):
        carry, total = c
        carry, ys = block(carry, first)
        total = {k: total[k] + ys.pop(k) for k in total}
        return (carry, total), ys

    zero = jnp.zeros(valves.command.shape, dtype)
    (carry, total), ys = jax.lax.scan(blocks, (init, {"valve_open_sum": zero, "supply_open_sum": zero}), jnp.arange(0, s, chunk, dtype=jnp.int32))
    ys = jax.tree.map(lambda y: y.reshape((s,) + y.shape[2:]), ys)
    return carry, dict(ys, **total)


def _in_use(pred, in_use):
    """``pred``, or False where the environment's step is discarded."""
    return pred if in_use is None else pred & in_use


def full_substeps(operand, consts, plain: bool = False):
    """The substep loop with contacts, edges and latches (``lax.scan``).

    ``in_use`` (the last of ``consts``, scalar bool or None): False for an
    environment whose step the caller discards (:func:`formation.world.step`'s
    ``in_use``). Its contact and weld gates count as closed, so under ``vmap``
    it neither opens them for the batch nor is gathered; its own result is
    then not the model's (it is discarded). The others' results are the same
    bit for bit: each gate's work is exact whichever members it runs on.

    ``plain`` (static): without the selects that hold grounded sliders at
    rest and freeze lost ones, for a step in which there are none
    (:mod:`formation.world.plain` checks that afterwards).
    """
    init, valves = operand
    params, body, group, latch_root, latch_offset, coef, thrust_per_open, in_use = consts
    drive = valves_mod.whole_drive(valves, coef, thrust_per_open, params)
    sp = params.slider
    a = params.n_agents

    def one(carry: WorldCarry, xs):
        xs, index = xs
        alive = ~carry.lost  # at the substep's start
        flight, supply, used = slider_model.flight_substep(
            sp, body, carry.flight, xs, active=None if plain else ~carry.lost, index=index, hold=not plain
        )
        if a > 1:
            # The weld (docking latches), right after the flight substep; only
            # when some slider is latched (under vmap: some environment's).
            weld_consts = (
                latch_root, latch_offset, sp.platform.mass_kg, sp.platform.inertia_kg_m2,
                flight.grounded, ~carry.lost,
            )  # fmt: skip
            # Its predicate holds for a whole step or not at all: no compaction.
            kin, _ = broadphase.when_any(
                _in_use(jnp.any(latch_root >= 0), in_use), _weld_branch, flight.kin, weld_consts, compact=False
            )
            flight = flight.replace(kin=kin)
        kin, lost, carry = _interactions(params, flight.kin, flight.grounded, carry, group, in_use)
        carry = carry.replace(flight=flight.replace(kin=kin), lost=lost, used_kg=carry.used_kg + used)
        ys = {"supply": supply, "alive": alive}
        if params.trace_substeps:
            ys["state"] = slider_model.state_of(kin)[0]
        return carry, ys

    return _loop(one, init, valves, drive, params, coef, thrust_per_open)


def free_substeps(operand, consts, plain: bool = False):
    """The substep loop of a control step that :func:`free_flight` clears:
    the sliders' own physics, and (below ``SWEEP_MIN_AGENTS``) each pair's
    closest approach as the full loop's contact gate records it. ``plain``
    as in :func:`full_substeps`."""
    init, valves = operand
    params, body, group, _, _, coef, thrust_per_open, _ = consts
    drive = valves_mod.whole_drive(valves, coef, thrust_per_open, params)
    sp = params.slider
    a = params.n_agents
    track = 1 < a < broadphase.SWEEP_MIN_AGENTS
    active = ~init.lost  # no slider is lost in a free step
    both = active[:, None] & active[None, :] & (group[:, None] != group[None, :])

    def one(carry: WorldCarry, xs):
        xs, index = xs
        flight, supply, used = slider_model.flight_substep(
            sp, body, carry.flight, xs, active=None if plain else active, index=index, hold=not plain
        )
        carry = carry.replace(flight=flight, used_kg=carry.used_kg + used)
        if track:
            # As the full loop's contact gate records it (the same expression).
            dist2 = pair_dist2(flight.kin.x, flight.kin.y)
            carry = carry.replace(min_dist2=jnp.where(both, jnp.minimum(carry.min_dist2, dist2), carry.min_dist2))
        ys = {"supply": supply, "alive": active}
        if params.trace_substeps:
            ys["state"] = slider_model.state_of(flight.kin)[0]
        return carry, ys

    return _loop(one, init, valves, drive, params, coef, thrust_per_open)
