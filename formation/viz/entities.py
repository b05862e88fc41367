"""The entity tree of a recording and its colours, in one place.

Every path is under a *root*: ``""`` for a single run, ``"run_0005"`` (say)
when several runs share one recording. ``docs/visualization.md`` draws the tree.

    <root>/table                        Transform3D (static): mirrors Y so it points up
    <root>/table/edges                  LineStrips2D (static)
    <root>/table/task/ports             Arrows2D   docking ports, per phase
    <root>/table/task/slots             Boxes2D    formation slots, per phase
    <root>/table/task/zones             Ellipses2D rendezvous zones, per phase
    <root>/table/links                  LineStrips2D sensing links
    <root>/table/contacts               Points2D   contact events (impact speed) and latches so far
    <root>/table/sliders/<name>/body        Ellipses2D disc
    <root>/table/sliders/<name>/centre      Points2D   centre + name label
    <root>/table/sliders/<name>/heading     Arrows2D   centre -> rim along X_B
    <root>/table/sliders/<name>/trail       LineStrips2D last ``trail_s`` seconds
    <root>/table/sliders/<name>/thrusters   Arrows2D   firing nozzles, exhaust direction
    <root>/plots/<series>/<name>        Scalars (pressure_bar, air_used_g, speed_m_s,
                                        yaw_rate_deg_s, and each metric)
    <root>/events                       TextLog
"""

from __future__ import annotations

import numpy as np

#: The one timeline of every recording: simulated time, a duration in seconds.
TIMELINE = "sim_time"

#: Colours of the event markers on the table (RGBA): a contact event, a latch.
CONTACT_COLOR = (230, 60, 40, 255)
LATCH_COLOR = (40, 160, 90, 255)

#: Per-agent series always plotted (when the trajectory has the data).
BASE_SERIES = ("pressure_bar", "air_used_g", "speed_m_s", "yaw_rate_deg_s")

#: Plot titles of the base series.
SERIES_TITLES = {
    "pressure_bar": "tank pressure [bar]",
    "air_used_g": "air used [g]",
    "speed_m_s": "speed [m/s]",
    "yaw_rate_deg_s": "yaw rate [deg/s]",
}

# Okabe-Ito, then a few more: distinguishable, colour-blind safe for the first 8.
_PALETTE = np.array(
    [
        [0, 114, 178],
        [230, 159, 0],
        [0, 158, 115],
        [204, 121, 167],
        [86, 180, 233],
        [213, 94, 0],
        [240, 228, 66],
        [160, 160, 160],
        [148, 103, 189],
        [140, 86, 75],
    ],
    np.uint8,
)
TABLE_COLOR = np.array([200, 200, 200], np.uint8)
THRUSTER_COLOR = np.array([255, 80, 40], np.uint8)
LINK_COLOR = np.array([120, 200, 255, 140], np.uint8)
LINK_ONE_WAY_COLOR = np.array([120, 200, 255, 60], np.uint8)
PORT_COLOR = np.array([255, 215, 0], np.uint8)
SLOT_COLOR = np.array([180, 255, 180], np.uint8)
ZONE_COLOR = np.array([255, 120, 255], np.uint8)


def agent_colors(n: int) -> np.ndarray:
    """``(n, 3)`` uint8 colours, one per agent (cycling past 10)."""
    return _PALETTE[np.arange(n) % len(_PALETTE)]


def join(*parts: str) -> str:
    """Entity path from parts, skipping empty ones (``join("", "table")`` -> ``"table"``)."""
    return "/".join(p.strip("/") for p in parts if p and p.strip("/"))


class Paths:
    """Entity paths under one root."""

    def __init__(self, root: str = "") -> None:
        self.root = root.strip("/")

    def __call__(self, *parts: str) -> str:
        return join(self.root, *parts)

    @property
    def table(self) -> str:
        return self("table")

    def slider(self, name: str, part: str) -> str:
        return self("table", "sliders", name, part)

    def series(self, series: str, name: str | None = None) -> str:
        return self("plots", series, name or "")

    @property
    def events(self) -> str:
        return self("events")

    @property
    def contacts(self) -> str:
        return self("table", "contacts")
