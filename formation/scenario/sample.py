"""Draw one dispersed run of a scenario: world parameters, initial state, gains.

:func:`sample` is jittable and ``vmap``-able over keys (the scenario is static
configuration). Each dispersed quantity is drawn from its own key,
``fold_in(key, crc32(field path))``, so editing one field of a file does not
change the draws of the others. The values drawn are returned by field path
(``RunParams.dispersion``), e.g. ``agents[1].pressure_bar``, so a Monte Carlo
sweep can store them next to the outcomes.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import zlib

import jax
import jax.numpy as jnp

from formation.params import (
    PlatformParams,
    SliderParams,
    Timing,
    default_air,
    paper_thrusters,
    PAPER_DIAMETER_M,
)
from formation.controllers import POLICIES
from formation.pytree import pytree_dataclass
from formation.scenario.dist import Dist, draw
from formation.scenario.faults import fault_fields, thruster_masks
from formation.scenario.schema import N_THRUSTERS, SENSING_NOISE_FIELDS, ControllerSpec, Scenario
from formation.world import default_world_params, initial_world_state


@dataclasses.dataclass(frozen=True)
class Plan:
    """Static wiring of a scenario's controllers.

    Attributes:
        controllers: the distinct controllers used anywhere (policy + gains).
        assignment: ``(P, A)`` index into ``controllers`` per phase and agent.
        output: ``"wrench"`` or ``"motion"`` (what the scenario's controllers command).
    """

    controllers: tuple[ControllerSpec, ...]
    assignment: tuple[tuple[int, ...], ...]
    output: str


@functools.lru_cache(maxsize=64)
def plan(scenario: Scenario) -> Plan:
    """The static controller plan of ``scenario``."""
    ctrls: list[ControllerSpec] = []
    assign = []
    for ph in scenario.phases:
        row = []
        for c in ph.controllers:
            if c not in ctrls:
                ctrls.append(c)
            row.append(ctrls.index(c))
        assign.append(tuple(row))
    kinds = {POLICIES[c.policy].output for c in ctrls if c.policy != "idle"}
    return Plan(controllers=tuple(ctrls), assignment=tuple(assign), output=kinds.pop() if kinds else "wrench")


@pytree_dataclass
class RunParams:
    """What a run needs beyond the world, as arrays.

    Attributes:
        gains: one dict of gain arrays per controller of :func:`plan`.
        dispersion: field path -> the value drawn for it (dispersed fields only,
            in file units: degrees, bar, mrad...).
    """

    gains: tuple
    dispersion: dict


def dispersed_fields(scenario: Scenario) -> tuple[tuple[str, Dist], ...]:
    """Every distribution field of the scenario, ``(path, dist)``, in file order."""
    out: list[tuple[str, Dist]] = [("table.tilt_mrad", scenario.table.tilt_mrad), ("table.tilt_azimuth_deg", scenario.table.tilt_azimuth_deg)]
    out += [(f"sensing.{f}", getattr(scenario.sensing, f)) for f in SENSING_NOISE_FIELDS]
    out.append(("disturbance.thrust_noise_std", scenario.disturbance.thrust_noise_std))
    for i, a in enumerate(scenario.agents):
        p = f"agents[{i}]"
        out += [(f"{p}.position_m[{k}]", a.position_m[k]) for k in range(2)]
        out.append((f"{p}.heading_deg", a.heading_deg))
        out += [(f"{p}.velocity_m_s[{k}]", a.velocity_m_s[k]) for k in range(2)]
        out += [(f"{p}.yaw_rate_deg_s", a.yaw_rate_deg_s), (f"{p}.pressure_bar", a.pressure_bar)]
        out += [(f"{p}.bearing_flow_kg_s", a.bearing_flow_kg_s), (f"{p}.exhaust_velocity_m_s", a.exhaust_velocity_m_s)]
        out += [(f"{p}.mass_kg", a.mass_kg), (f"{p}.inertia_kg_m2", a.inertia_kg_m2)]
        out += [(f"{p}.thrust_scale[{k}]", d) for k, d in enumerate(a.thrust_scale)]
        out += [(f"{p}.misalignment_deg[{k}]", d) for k, d in enumerate(a.misalignment_deg)]
        out += [(f"{p}.com_offset_mm[{k}]", a.com_offset_mm[k]) for k in range(2)]
        out += fault_fields(p, a.faults)
    return tuple(out)


def dispersion_names(scenario: Scenario) -> tuple[str, ...]:
    """Paths of the fields that are actually dispersed (keys of ``RunParams.dispersion``)."""
    return tuple(p for p, d in dispersed_fields(scenario) if d.dispersed)


def _draw_all(scenario: Scenario, key, dtype) -> dict:
    return {p: draw(d, jax.random.fold_in(key, zlib.crc32(p.encode()) & 0x7FFFFFFF), dtype) for p, d in dispersed_fields(scenario)}


def draw_values(scenario: Scenario, key, dtype=jnp.float32) -> dict:
    """The value of every dispersible field by path, as :func:`sample` draws
    them (``formation.env.params`` scales them before building the run)."""
    return _draw_all(scenario, key, dtype)


def slider_params(scenario: Scenario, values: dict, dtype) -> SliderParams:
    """``SliderParams`` with a leading agent axis from the drawn values."""
    timing = Timing(control_dt_s=scenario.control_dt_s)
    per = []
    for i, a in enumerate(scenario.agents):
        p = f"agents[{i}]"
        th = paper_thrusters(dtype)
        closed, opened, start = thruster_masks(a.stuck_closed, a.stuck_open, p, a.faults, values, dtype)
        th = th.replace(
            thrust_scale=jnp.stack([values[f"{p}.thrust_scale[{k}]"] for k in range(N_THRUSTERS)]),
            misalignment_rad=jnp.deg2rad(jnp.stack([values[f"{p}.misalignment_deg[{k}]"] for k in range(N_THRUSTERS)])),
            com_offset_m=1e-3 * jnp.stack([values[f"{p}.com_offset_mm[{k}]"] for k in range(2)]),
            stuck_closed=closed,
            stuck_open=opened,
            fault_start_s=start,
        )
        platform = PlatformParams(
            mass_kg=values[f"{p}.mass_kg"], inertia_kg_m2=values[f"{p}.inertia_kg_m2"], radius_m=jnp.asarray(PAPER_DIAMETER_M / 2, dtype)
        )
        air = default_air(dtype, thermal=scenario.air.thermal).replace(
            bearing_flow_kg_s=values[f"{p}.bearing_flow_kg_s"], exhaust_velocity_m_s=values[f"{p}.exhaust_velocity_m_s"]
        )
        per.append(SliderParams(platform=platform, thrusters=th, air=air, timing=timing))
    return jax.tree.map(lambda *xs: jnp.stack(xs), *per)


def world_params(scenario: Scenario, values: dict, dtype):
    """``formation.world.WorldParams`` of one run from the drawn values."""
    t, s, d = scenario.table, scenario.sensing, scenario.disturbance
    n = scenario.n_agents
    timing = Timing(control_dt_s=scenario.control_dt_s)
    rad = math.radians
    return default_world_params(
        n,
        dtype,
        slider=slider_params(scenario, values, dtype),
        edge_mode=t.edge,
        n_slots=s.slots if s.slots is not None else max(1, n - 1),
        command_delay_substeps=int(round(d.command_delay_s / timing.substep_dt_s)),
        size_m=t.size_m,
        edge_restitution=t.restitution,
        tilt_rad=values["table.tilt_mrad"] * 1e-3,
        tilt_azimuth_rad=jnp.deg2rad(values["table.tilt_azimuth_deg"]),
        contact_restitution=t.contact_restitution,
        range_m=s.range_m,
        fov_rad=rad(s.fov_deg),
        neighbour_position_std_m=values["sensing.neighbour_position_std_m"],
        neighbour_heading_std_rad=jnp.deg2rad(values["sensing.neighbour_heading_std_deg"]),
        neighbour_velocity_std_m_s=values["sensing.neighbour_velocity_std_m_s"],
        dropout_prob=values["sensing.dropout"],
        position_std_m=values["sensing.position_std_m"],
        heading_std_rad=jnp.deg2rad(values["sensing.heading_std_deg"]),
        velocity_std_m_s=values["sensing.velocity_std_m_s"],
        yaw_rate_std_rad_s=jnp.deg2rad(values["sensing.yaw_rate_std_deg_s"]),
        pressure_std_bar=values["sensing.pressure_std_bar"],
        thrust_noise_std=values["disturbance.thrust_noise_std"],
    )


def initial_states(scenario: Scenario, values: dict, dtype):
    """``(A, 6)`` initial states (body-frame velocities) and ``(A,)`` pressures."""
    rows, pressures = [], []
    for i in range(scenario.n_agents):
        p = f"agents[{i}]"
        theta = jnp.deg2rad(values[f"{p}.heading_deg"])
        vx, vy = values[f"{p}.velocity_m_s[0]"], values[f"{p}.velocity_m_s[1]"]
        c, s = jnp.cos(theta), jnp.sin(theta)
        rows.append(
            jnp.stack(
                [values[f"{p}.position_m[0]"], values[f"{p}.position_m[1]"], theta, c * vx + s * vy, -s * vx + c * vy, jnp.deg2rad(values[f"{p}.yaw_rate_deg_s"])]
            )
        )
        pressures.append(values[f"{p}.pressure_bar"])
    return jnp.stack(rows).astype(dtype), jnp.stack(pressures).astype(dtype)


def controller_gains(scenario: Scenario, dtype) -> tuple:
    """Gain arrays of every controller of :func:`plan` (in its order)."""
    info = {"control_dt_s": scenario.control_dt_s, "n_steps": scenario.n_steps, "dtype": dtype}
    return tuple(POLICIES[c.policy].arrays(c.gain_dict(), info) for c in plan(scenario).controllers)


def sample(scenario: Scenario, key, *, dtype=jnp.float32):
    """One dispersed run of ``scenario``.

    Args:
        scenario: a validated scenario (static).
        key: PRNG key of the run.
        dtype: float dtype of every leaf (float32 for rollouts).

    Returns:
        ``(world_params, world_state, run_params)``: a
        ``formation.world.WorldParams``, its initial ``WorldState`` and
        :class:`RunParams` (controller gains, dispersion values by field path).
    """
    values = _draw_all(scenario, key, dtype)
    wp = world_params(scenario, values, dtype)
    states, pressures = initial_states(scenario, values, dtype)
    ws = initial_world_state(wp, states, pressures)
    names = set(dispersion_names(scenario))
    run = RunParams(gains=controller_gains(scenario, dtype), dispersion={k: v for k, v in values.items() if k in names})
    return wp, ws, run
