"""Task geometry over time, in NumPy, from a scenario's phases and the states.

What each task shows (the same formulas as the task modules, on host arrays):

* ``docking`` (``formation.tasks.docking``): the chaser's and the target's
  ports on their rims, ``p + r u(theta + port_angle)``; each arrow ends at the
  port and points the way the chaser must travel to dock (into the target's
  port, out along the chaser's port axis).
* ``formation`` (``formation.tasks.formation_keeping``): every participant's
  slot ``c(t) + R(phi(t)) o_i`` (frame ``"centre"`` or ``"leader"``).
* ``rendezvous`` (``formation.tasks.rendezvous``): a zone of ``radius_m``
  around the participants' current centroid (success needs every participant
  inside it, slow enough, for ``hold_s``).

Other tasks draw nothing. Absent items are NaN rows; the recorder drops them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from formation.tasks import paths


def _u(angle):
    return np.stack([np.cos(angle), np.sin(angle)], axis=-1)


def phase_time(time_s: np.ndarray, phase: np.ndarray) -> np.ndarray:
    """``(T,)`` time since the current phase started, s (from the phase index)."""
    start = np.empty_like(time_s)
    change = np.concatenate([[True], phase[1:] != phase[:-1]])
    idx = np.maximum.accumulate(np.where(change, np.arange(len(phase)), 0))
    start[:] = time_s[idx]
    return time_s - start


def task_geometry(
    phases: Sequence,
    time_s: np.ndarray,
    states: np.ndarray,
    phase: np.ndarray,
    radius_m: np.ndarray,
    agent_names: Sequence[str],
):
    """Ports, slots and zones of the active phase at every time.

    Args:
        phases: the scenario's ``PhaseSpec`` s (``task`` name and ``criteria``).
        time_s: ``(T,)``.
        states: ``(T, A, 6)``.
        phase: ``(T,)`` active phase index (``>= len(phases)``: finished).
        radius_m: ``(A,)`` disc radii.
        agent_names: ``A`` names (labels).

    Returns:
        ``(ports (T, 2, 3), slots (T, A, 2), zones (T, 1, 3), labels)`` with NaN
        rows where absent, ``labels = {"ports": (2,), "slots": (A,), "zones": (1,)}``.
    """
    T, A = states.shape[:2]
    ports = np.full((T, 2, 3), np.nan)
    slots = np.full((T, A, 2), np.nan)
    zones = np.full((T, 1, 3), np.nan)
    tp = phase_time(time_s, phase)
    radius_m = np.broadcast_to(np.asarray(radius_m, np.float64), (A,))
    for p, spec in enumerate(phases):
        rows = np.nonzero(phase == p)[0]
        if rows.size == 0:
            continue
        c = spec.criteria
        s = states[rows]
        if spec.task == "docking":
            nc = _u(s[:, c.chaser, 2] + c.chaser_port_rad)
            nt = _u(s[:, c.target, 2] + c.target_port_rad)
            port_c = s[:, c.chaser, :2] + radius_m[c.chaser] * nc
            port_t = s[:, c.target, :2] + radius_m[c.target] * nt
            ports[rows, 0, :2] = port_t
            ports[rows, 0, 2] = s[:, c.target, 2] + c.target_port_rad + np.pi
            ports[rows, 1, :2] = port_c
            ports[rows, 1, 2] = s[:, c.chaser, 2] + c.chaser_port_rad
        elif spec.task == "formation":
            t = tp[rows]
            if c.reference == "leader":
                centre = s[:, c.leader, :2]
                phi = s[:, c.leader, 2]  # the leader's heading is the frame's rotation
            elif c.path is not None:
                start = np.asarray([c.centre_m[0], c.centre_m[1], c.rotation_rad])
                frame = [paths.evaluate(c.path, start, tk) for tk in t]
                centre = np.asarray([f[0] for f in frame], np.float64)
                phi = np.asarray([f[3] for f in frame], np.float64)
            else:
                centre = np.asarray(c.centre_m)[None] + np.asarray(c.velocity_m_s)[None] * t[:, None]
                phi = c.rotation_rad + c.rotation_rate_rad_s * t
            o = np.asarray(c.offsets_m, np.float64)  # (A, 2)
            cph, sph = np.cos(phi)[:, None], np.sin(phi)[:, None]
            ro = np.stack([cph * o[None, :, 0] - sph * o[None, :, 1], sph * o[None, :, 0] + cph * o[None, :, 1]], axis=-1)
            d = centre[:, None, :] + ro
            for i in c.agents:
                if c.reference == "leader" and i == c.leader:
                    continue
                slots[rows, i] = d[:, i]
        elif spec.task == "rendezvous":
            members = list(c.agents)
            zones[rows, 0, :2] = s[:, members, :2].mean(axis=1)
            zones[rows, 0, 2] = c.radius_m
    labels = {
        "ports": ("target port", "chaser port"),
        "slots": tuple(f"slot {n}" for n in agent_names),  # (drawn unlabelled, in the agent's colour)
        "zones": ("rendezvous",),
    }
    return ports, slots, zones, labels
