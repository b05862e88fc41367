"""The world's sections of a scenario file: ``[table]``, ``[sensing]``,
``[disturbance]`` and ``[[agents]]`` (``docs/scenarios.md``).

Promises: each ``parse_*`` validates one section completely and returns its
frozen spec, or raises :class:`~formation.errors.ScenarioError` naming the
file, the dotted field and the value. Agents' starts are checked to be on the
table and apart; their default controller is parsed by
:mod:`formation.scenario.controllers`.
"""

from __future__ import annotations

import math
import re
from typing import Any

from formation.errors import Where, array, boolean, check_table, integer, number, string
from formation.params import (
    AMBIENT_PRESSURE_BAR,
    CALIBRATED_BEARING_FLOW_KG_S,
    DEFAULT_EXHAUST_VELOCITY_M_S,
    PAPER_DIAMETER_M,
    PAPER_INERTIA_KG_M2,
    PAPER_MASS_KG,
    Timing,
)
from formation.scenario.controllers import parse_controller
from formation.scenario.dist import Dist, Fixed, parse_dist
from formation.scenario.faults import parse_faults
from formation.scenario.schema import N_THRUSTERS, AgentSpec, AirSpec, DisturbanceSpec, SensingSpec, TableSpec

#: The tank's rated pressure (paper, Sec. "Air Management System"), bar.
TANK_RATING_BAR = 300.0
#: Bounds on the air parameters of an agent (docs/scenarios.md): the bearing
#: flow up to 10 g/s (60 times the calibrated one), the exhaust velocity up to
#: 800 m/s (above the 767 m/s of an ideal expansion of 293 K air into vacuum).
MAX_BEARING_FLOW_KG_S = 1e-2
MAX_EXHAUST_VELOCITY_M_S = 800.0
#: Disc radius used for the on-table checks (the paper's 350 mm slider), m.
RADIUS_M = PAPER_DIAMETER_M / 2

_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-]*$")

TABLE_FIELDS = ("size_m", "edge", "restitution", "tilt_mrad", "tilt_azimuth_deg", "contact_restitution")
SENSING_FIELDS = tuple(f for f in SensingSpec.__dataclass_fields__)
DISTURBANCE_FIELDS = ("thrust_noise_std", "command_delay_s")
AGENT_FIELDS = (
    "name",
    "position_m",
    "heading_deg",
    "velocity_m_s",
    "yaw_rate_deg_s",
    "pressure_bar",
    "mass_kg",
    "inertia_kg_m2",
    "thrust_scale",
    "misalignment_deg",
    "com_offset_mm",
    "stuck_closed",
    "stuck_open",
    "faults",
    "bearing_flow_kg_s",
    "exhaust_velocity_m_s",
    "controller",
)
AIR_FIELDS = ("thermal",)

def _pair_numbers(where: Where, raw, **bounds) -> tuple[float, float]:
    array(where, raw, length=2)
    return (number(where.index(0), raw[0], **bounds), number(where.index(1), raw[1], **bounds))


def parse_table(w: Where, raw: Any) -> TableSpec:
    check_table(w, raw, TABLE_FIELDS)
    d = TableSpec()
    size = _pair_numbers(w.key("size_m"), raw["size_m"], lo=2 * RADIUS_M, lo_open=True) if "size_m" in raw else d.size_m
    return TableSpec(
        size_m=size,
        edge=string(w.key("edge"), raw.get("edge", d.edge), choices=("bumper", "drop")),
        restitution=number(w.key("restitution"), raw.get("restitution", d.restitution), lo=0.0, hi=1.0),
        tilt_mrad=parse_dist(w.key("tilt_mrad"), raw.get("tilt_mrad", 0.0), lo=0.0, hi=100.0),
        tilt_azimuth_deg=parse_dist(w.key("tilt_azimuth_deg"), raw.get("tilt_azimuth_deg", 0.0)),
        contact_restitution=number(w.key("contact_restitution"), raw.get("contact_restitution", d.contact_restitution), lo=0.0, hi=1.0),
    )


def parse_sensing(w: Where, raw: Any, n_agents: int) -> SensingSpec:
    check_table(w, raw, SENSING_FIELDS)
    d = SensingSpec()
    vals: dict[str, Any] = {}
    for f in SENSING_FIELDS:
        if f not in raw:
            continue
        if f == "slots":
            vals[f] = integer(w.key(f), raw[f], lo=1)
        elif f == "dropout":
            vals[f] = parse_dist(w.key(f), raw[f], lo=0.0, hi=1.0)
        elif f == "fov_deg":
            vals[f] = number(w.key(f), raw[f], lo=0.0, hi=360.0, lo_open=True)
        elif f == "range_m":
            vals[f] = number(w.key(f), raw[f], lo=0.0, lo_open=True)
        else:  # the noise stds (dispersible)
            vals[f] = parse_dist(w.key(f), raw[f], lo=0.0)
    out = SensingSpec(**{**{f: getattr(d, f) for f in SENSING_FIELDS}, **vals})
    return out


def parse_disturbance(w: Where, raw: Any) -> DisturbanceSpec:
    check_table(w, raw, DISTURBANCE_FIELDS)
    d = DisturbanceSpec()
    delay = number(w.key("command_delay_s"), raw.get("command_delay_s", d.command_delay_s), lo=0.0, hi=10.0)
    sub = Timing().substep_dt_s
    if abs(delay / sub - round(delay / sub)) > 1e-6:
        w.key("command_delay_s").fail(delay, f"must be a whole number of substeps ({sub:g} s)")
    return DisturbanceSpec(
        thrust_noise_std=parse_dist(w.key("thrust_noise_std"), raw.get("thrust_noise_std", d.thrust_noise_std.value), lo=0.0, hi=1.0),
        command_delay_s=delay,
    )


def _per_thruster(w: Where, raw, **bounds) -> tuple[Dist, ...]:
    """One value (broadcast; a distribution is drawn per thruster) or 8 values."""
    if isinstance(raw, list):
        array(w, raw, length=N_THRUSTERS)
        return tuple(parse_dist(w.index(k), v, **bounds) for k, v in enumerate(raw))
    d = parse_dist(w, raw, **bounds)
    return (d,) * N_THRUSTERS


def _thruster_numbers(w: Where, raw) -> tuple[int, ...]:
    array(w, raw)
    out = []
    for k, v in enumerate(raw):
        n = integer(w.index(k), v, lo=1, hi=N_THRUSTERS)
        if n in out:
            w.index(k).fail(v, "listed twice")
        out.append(n)
    return tuple(sorted(out))


def parse_agents(w: Where, raw: Any, table: TableSpec) -> tuple[AgentSpec, ...]:
    array(w, raw, min_length=1)
    agents = []
    names: list[str] = []
    for i, a in enumerate(raw):
        wa = w.index(i)
        check_table(wa, a, AGENT_FIELDS, required=("name", "position_m"))
        name = string(wa.key("name"), a["name"])
        if not _IDENT.match(name):
            wa.key("name").fail(name, "must be an identifier (letters, digits, _ and -)")
        if name in names:
            wa.key("name").fail(name, "duplicate agent name")
        names.append(name)
        wp = wa.key("position_m")
        array(wp, a["position_m"], length=2)
        pos = tuple(
            parse_dist(wp.index(k), a["position_m"][k], lo=RADIUS_M, hi=table.size_m[k] - RADIUS_M) for k in range(2)
        )
        wv = wa.key("velocity_m_s")
        vel_raw = a.get("velocity_m_s", [0.0, 0.0])
        array(wv, vel_raw, length=2)
        vel = tuple(parse_dist(wv.index(k), vel_raw[k], lo=-2.0, hi=2.0) for k in range(2))
        wc = wa.key("com_offset_mm")
        com_raw = a.get("com_offset_mm", [0.0, 0.0])
        array(wc, com_raw, length=2)
        com = tuple(parse_dist(wc.index(k), com_raw[k], lo=-100.0, hi=100.0) for k in range(2))
        closed = _thruster_numbers(wa.key("stuck_closed"), a.get("stuck_closed", []))
        opened = _thruster_numbers(wa.key("stuck_open"), a.get("stuck_open", []))
        both = set(closed) & set(opened)
        if both:
            wa.key("stuck_open").fail(a["stuck_open"], f"thruster {min(both)} is also stuck closed")
        agents.append(
            AgentSpec(
                name=name,
                position_m=pos,  # type: ignore[arg-type]
                heading_deg=parse_dist(wa.key("heading_deg"), a.get("heading_deg", 0.0), lo=-720.0, hi=720.0),
                velocity_m_s=vel,  # type: ignore[arg-type]
                yaw_rate_deg_s=parse_dist(wa.key("yaw_rate_deg_s"), a.get("yaw_rate_deg_s", 0.0), lo=-360.0, hi=360.0),
                pressure_bar=_pressure(wa.key("pressure_bar"), a.get("pressure_bar", 200.0)),
                bearing_flow_kg_s=parse_dist(wa.key("bearing_flow_kg_s"), a.get("bearing_flow_kg_s", CALIBRATED_BEARING_FLOW_KG_S),
                                             lo=0.0, hi=MAX_BEARING_FLOW_KG_S, lo_open=True),
                exhaust_velocity_m_s=parse_dist(wa.key("exhaust_velocity_m_s"), a.get("exhaust_velocity_m_s", DEFAULT_EXHAUST_VELOCITY_M_S),
                                                lo=0.0, hi=MAX_EXHAUST_VELOCITY_M_S, lo_open=True),
                mass_kg=parse_dist(wa.key("mass_kg"), a.get("mass_kg", PAPER_MASS_KG), lo=0.0, lo_open=True),
                inertia_kg_m2=parse_dist(wa.key("inertia_kg_m2"), a.get("inertia_kg_m2", PAPER_INERTIA_KG_M2), lo=0.0, lo_open=True),
                thrust_scale=_per_thruster(wa.key("thrust_scale"), a.get("thrust_scale", 1.0), lo=0.0, hi=2.0),
                misalignment_deg=_per_thruster(wa.key("misalignment_deg"), a.get("misalignment_deg", 0.0), lo=-45.0, hi=45.0),
                com_offset_mm=com,  # type: ignore[arg-type]
                stuck_closed=closed,
                stuck_open=opened,
                faults=parse_faults(wa.key("faults"), a.get("faults", [])),
                controller=parse_controller(wa.key("controller"), a.get("controller", "idle")),
            )
        )
    _check_overlap(w, raw, agents)
    return tuple(agents)


def _pressure(w: Where, raw) -> Dist:
    """The initial tank pressure: absolute, between ambient and the rating."""
    d = parse_dist(w, raw, lo=0.0, hi=TANK_RATING_BAR)
    low = d.support[0]
    if low < AMBIENT_PRESSURE_BAR:
        what = "" if isinstance(d, Fixed) else f"support [{low:g}, {d.support[1]:g}] "
        w.fail(raw, f"{what}must be >= {AMBIENT_PRESSURE_BAR:g} (bar absolute: a tank cannot start below the "
                    f"ambient {AMBIENT_PRESSURE_BAR:g} bar; an empty tank is {AMBIENT_PRESSURE_BAR:g})")
    return d


def parse_air(w: Where, raw: Any) -> AirSpec:
    """``[air]``: the air model's options shared by every slider."""
    check_table(w, raw, AIR_FIELDS)
    return AirSpec(thermal=boolean(w.key("thermal"), raw.get("thermal", AirSpec().thermal)))


def _check_overlap(w: Where, raw, agents) -> None:
    """No two agents may be able to start overlapping (support boxes apart)."""
    for i in range(len(agents)):
        for j in range(i + 1, len(agents)):
            gap2 = 0.0
            for k in range(2):
                lo_i, hi_i = agents[i].position_m[k].support
                lo_j, hi_j = agents[j].position_m[k].support
                g = max(lo_j - hi_i, lo_i - hi_j, 0.0)
                gap2 += g * g
            if math.sqrt(gap2) < 2 * RADIUS_M:
                w.index(j).key("position_m").fail(
                    raw[j]["position_m"],
                    f"can overlap agent {agents[i].name!r} at the start (centres must stay {2 * RADIUS_M:g} m apart)",
                )
