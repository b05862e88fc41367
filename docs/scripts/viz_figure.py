"""Figures of docs/visualization.md, made from a real recording.

    python docs/scripts/viz_figure.py [--out-dir docs/figures] [--rrd /tmp/viz_hexagon.rrd]

1. Flies run 0 (seed 0) of the six-slider hexagon scenario (``viz_scenario.py``)
   with ``formation.rollout.run_batch(..., record=True)`` and records it with
   ``formation.viz.record_rollout`` to ``--rrd``.
2. Reads the ``.rrd`` back (``formation.viz.read_recording``) and draws, with
   matplotlib, what the recording holds at ``--at`` seconds:
   ``viz_formation.png`` (table view + plots + event log). This is a
   re-rendering of the recorded data, not a viewer screenshot.
3. If ``xvfb-run`` is installed, takes a real screenshot of the rerun viewer
   (native viewer, software rendering) of the same run cut at ``--at`` seconds,
   with the time cursor at its end: ``viz_viewer.png``.
"""

from __future__ import annotations

import argparse
import dataclasses
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))


def fly():
    from viz_scenario import TEXT

    from formation import rollout
    from formation.scenario import loads

    scenario = loads(TEXT)
    out = rollout.run_batch(scenario, rollout.run_keys(0, 0, 1), record=True)
    return scenario, out


def truncate(tr, t_end: float):
    """The trajectory up to ``t_end`` (for a screenshot with the cursor there)."""
    k = int(np.searchsorted(tr.time_s, t_end + 1e-9))
    cut = {}
    for f in dataclasses.fields(tr):
        v = getattr(tr, f.name)
        if f.name in ("valve_open", "valve_fraction") and v is not None:
            cut[f.name] = v[:k]  # with the step starting at t_end: its arrows show then
        elif f.name == "metrics":
            cut[f.name] = {n: m[:k] for n, m in v.items()}
        elif f.name == "events":
            cut[f.name] = [e for e in v if e.time_s <= t_end]
        elif isinstance(v, np.ndarray) and v.shape[:1] == tr.time_s.shape:
            cut[f.name] = v[:k]
        else:
            cut[f.name] = v
    return dataclasses.replace(tr, **cut)


def draw(rrd: Path, at: float, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    from formation.viz import read_recording
    from formation.viz.entities import agent_colors

    rec = read_recording(rrd)
    names = sorted({e.split("/")[2] for e in rec.entity_paths if e.startswith("table/sliders/")})
    colors = agent_colors(len(names)) / 255.0
    fig = plt.figure(figsize=(13, 6.2), constrained_layout=True)
    grid = fig.add_gridspec(3, 2, width_ratios=[1.15, 1])
    ax = fig.add_subplot(grid[:, 0])
    outline = rec.static["table/edges"]["LineStrips2D:strips"].rows[0][0]
    ax.plot(outline[:, 0], outline[:, 1], color="0.4", lw=2)
    links = rec.series("table/links", "LineStrips2D:strips").latest_at(at)
    for seg in links if links is not None else []:
        ax.plot(seg[:, 0], seg[:, 1], color="tab:cyan", lw=0.6, alpha=0.5)
    slots = rec.entities.get("table/task/slots")
    if slots:
        xy = slots["Boxes2D:centers"].latest_at(at)
        if xy is not None and len(xy):
            ax.scatter(xy[:, 0], xy[:, 1], marker="+", s=80, color="tab:green", label="formation slots")
    zones = rec.entities.get("table/task/zones")
    if zones:
        for c, h in zip(zones["Ellipses2D:centers"].latest_at(at), zones["Ellipses2D:half_sizes"].latest_at(at)):
            ax.add_patch(Circle(c, h[0], fill=False, color="m", ls="--"))
    for name, color in zip(names, colors):
        base = f"table/sliders/{name}/"
        trail = rec.series(base + "trail", "LineStrips2D:strips").latest_at(at)
        if trail is not None and len(trail):
            ax.plot(trail[0][:, 0], trail[0][:, 1], color=color, lw=1, alpha=0.6)
        centre = rec.series(base + "body", "Ellipses2D:centers").latest_at(at)
        radius = rec.series(base + "body", "Ellipses2D:half_sizes").latest_at(at)
        if centre is None or not len(centre):
            continue
        ax.add_patch(Circle(centre[0], radius[0][0], fill=False, color=color, lw=2))
        head = rec.series(base + "heading", "Arrows2D:vectors").latest_at(at)[0]
        ax.plot(*np.stack([centre[0], centre[0] + head]).T, color=color, lw=2)
        ax.text(*centre[0], name, ha="center", va="center", fontsize=8, color=color)
        o = rec.series(base + "thrusters", "Arrows2D:origins").latest_at(at)
        v = rec.series(base + "thrusters", "Arrows2D:vectors").latest_at(at)
        if o is not None and len(o):
            ax.quiver(o[:, 0], o[:, 1], v[:, 0], v[:, 1], color="orangered", angles="xy", scale_units="xy",
                      scale=1, width=0.004, label=None)
    ax.set_aspect("equal")
    ax.set_xlim(-0.2, 4.2)
    ax.set_ylim(-0.2, 4.2)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"table at t = {at:.1f} s (exhaust arrows: thrusters firing in this step)")
    if slots:
        ax.legend(loc="upper right", fontsize=8)

    def series(ax, key, ylabel):
        for name, color in zip(names, colors):
            s = rec.entities.get(f"plots/{key}/{name}")
            if s:
                ax.plot(s["Scalars:scalars"].times, np.concatenate(s["Scalars:scalars"].rows), color=color, lw=1, label=name)
        ax.axvline(at, color="0.5", lw=0.8)
        ax.set_ylabel(ylabel)

    ax1 = fig.add_subplot(grid[0, 1])
    series(ax1, "pressure_bar", "tank pressure [bar]")
    ax1.legend(ncol=3, fontsize=7)
    ax2 = fig.add_subplot(grid[1, 1], sharex=ax1)
    metric = next((e for e in sorted(rec.entity_paths) if e.startswith("plots/") and "rms_error" in e), None)
    if metric:
        m = rec.series(metric, "Scalars:scalars")
        ax2.plot(m.times, np.concatenate(m.rows), color="k", lw=1.2, label=metric.split("/", 1)[1])
    series(ax2, "speed_m_s", "speed [m/s] / error [m]")
    ax2.legend(fontsize=7, loc="upper right")
    ax3 = fig.add_subplot(grid[2, 1])
    log = rec.series("events", "TextLog:text")
    lines = [f"{t:6.1f} s  {r[0]}" for t, r in zip(log.times, log.rows)][:12]
    ax3.axis("off")
    ax3.text(0, 1, "events (TextLog)\n" + "\n".join(lines), va="top", family="monospace", fontsize=7.5)
    ax1.set_title("plots and event log, read back from the .rrd")
    ax2.set_xlabel("sim_time [s]")
    fig.savefig(png, dpi=110)
    plt.close(fig)


def screenshot(png: Path, *files: Path) -> bool:
    """A real viewer screenshot of ``files`` (``.rrd``, ``.rbl``), native viewer
    under Xvfb with software rendering; False if impossible."""
    import rerun_cli

    rerun = Path(rerun_cli.__file__).with_name("rerun")
    if shutil.which("xvfb-run") is None or not rerun.exists():
        print("no xvfb-run or rerun binary: skipping the viewer screenshot")
        return False
    # A screen larger than the window keeps the (virtual) pointer off the views.
    cmd = ["xvfb-run", "-a", "-s", "-screen 0 3400x2000x24", str(rerun), "--window-size", "1600x900",
           "--screenshot-to", str(png), *map(str, files)]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    if result.returncode != 0 or not png.exists():
        print("viewer screenshot failed:\n" + result.stderr[-2000:])
        return False
    from PIL import Image

    with Image.open(png) as img:  # the viewer renders at 2x; halve it for the docs
        small = img.convert("RGB").resize((img.width // 2, img.height // 2), Image.LANCZOS)
    small.save(png, optimize=True)
    return True


def main() -> None:
    import rerun.blueprint as rrb

    from formation.viz import log_trajectory, open_recording, record
    from formation.viz.adapters import meta_from_scenario, trajectory_from_rollout
    from formation.viz.blueprint import run_layout
    from formation.viz.entities import TIMELINE
    from formation.viz.recorder import series_keys

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out-dir", default=str(HERE.parent / "figures"))
    ap.add_argument("--rrd", default="/tmp/viz_hexagon.rrd")
    ap.add_argument("--at", type=float, default=24.0, help="time shown, s")
    args = ap.parse_args()
    out_dir = Path(args.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)

    scenario, out = fly()
    print(f"flew {scenario.name}: success={bool(out['success'][0])}, phases end at {out['phase_end_s'][0]}")
    meta = meta_from_scenario(scenario)
    tr = trajectory_from_rollout(out, scenario, 0)
    rrd = Path(args.rrd)
    record(tr, meta, path=rrd, recording_id="viz_hexagon")
    draw(rrd, args.at, out_dir / "viz_formation.png")
    print(f"wrote {rrd} and {out_dir / 'viz_formation.png'}")

    # The viewer opens a file at its first time point; cut the run at --at and
    # let the time panel follow the data so the cursor lands there.
    cut = truncate(tr, args.at)
    layout = rrb.Blueprint(
        run_layout(meta, series=series_keys(cut)),
        rrb.TimePanel(timeline=TIMELINE, play_state="following"),
        collapse_panels=True,
    )
    shot_rrd = rrd.with_name(rrd.stem + ".cut.rrd")
    stream = open_recording(path=shot_rrd, recording_id="viz_hexagon_cut", blueprint=layout)
    log_trajectory(stream, cut, meta, close_thrusters=False)  # the last step's arrows stay
    stream.flush()
    stream.disconnect()
    if screenshot(out_dir / "viz_viewer.png", shot_rrd):
        print(f"wrote {out_dir / 'viz_viewer.png'}")


if __name__ == "__main__":
    main()
