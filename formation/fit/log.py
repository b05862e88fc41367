"""A lab's flight log: the CSV and Parquet layout ``formation fit`` reads.

Promises:

* :func:`read_log` reads a ``.csv`` or ``.parquet`` file in the layout of
  ``docs/fit.md`` ("Log format") into a :class:`FlightLog` of numpy arrays, or
  raises :class:`LogError` (a ``ValueError``) naming the file, the column, the
  row and the value of the first thing wrong.
* :func:`write_log` writes a :class:`FlightLog` in the same layout (by file
  suffix), so what it writes :func:`read_log` reads back exactly (CSV with
  ``repr`` precision).

The layout, one row per motion-capture sample (``docs/fit.md`` for the frames):
``t_s``; ``x_m``, ``y_m`` (or ``x_mm``, ``y_mm``); ``yaw_rad`` (or
``yaw_deg``); ``valve_1`` .. ``valve_N``; optionally ``pressure_bar``
(empty in rows without a pressure sample).
"""

from __future__ import annotations

import csv
import dataclasses
import math
import re
from pathlib import Path

import numpy as np

SUFFIXES = (".csv", ".parquet")
_VALVE = re.compile(r"^valve_([0-9]+)$")
#: Accepted spellings of each pose column and the factor to SI.
POSE_COLUMNS = {
    "x": (("x_m", 1.0), ("x_mm", 1e-3)),
    "y": (("y_m", 1.0), ("y_mm", 1e-3)),
    "yaw": (("yaw_rad", 1.0), ("yaw_deg", math.pi / 180.0)),
}
OPTIONAL_COLUMNS = ("pressure_bar",)


class LogError(ValueError):
    """A log file that does not follow the layout (names file, column, row, value)."""


@dataclasses.dataclass(frozen=True, eq=False)
class FlightLog:
    """One slider's recorded flight, ``T`` samples, ``N`` thrusters.

    Attributes:
        t_s: ``(T,)`` strictly increasing sample times, s.
        position_m: ``(T, 2)`` tracked origin (the geometric centre) in the
            table frame, m.
        yaw_rad: ``(T,)`` heading from table X to body X_B, counter-clockwise
            seen from above, rad, unwrapped (continuous).
        valves: ``(T, N)`` in ``[0, 1]``: the fraction of ``[t_i, t_{i+1})``
            that valve ``k`` was open (0/1 for sampled valve states). The last
            row's valves are not used.
        pressure_bar: ``(T,)`` tank pressure, bar, NaN in rows without a
            pressure sample (the sensor may be slower than motion capture), or None.
        source: the file it came from (for messages).
    """

    t_s: np.ndarray
    position_m: np.ndarray
    yaw_rad: np.ndarray
    valves: np.ndarray
    pressure_bar: np.ndarray | None = None
    source: str = "<memory>"

    @property
    def n_samples(self) -> int:
        return self.t_s.shape[0]

    @property
    def n_thrusters(self) -> int:
        return self.valves.shape[1]


def _read_columns(path: Path) -> dict[str, list]:
    if path.suffix == ".csv":
        with path.open(newline="", encoding="utf-8") as f:
            rows = list(csv.reader(row for row in f if not row.startswith("#")))
        if not rows:
            raise LogError(f"{path}: empty file (expected a header row)")
        header = [h.strip() for h in rows[0]]
        cols: dict[str, list] = {h: [] for h in header}
        if len(cols) != len(header):
            dup = next(h for h in header if header.count(h) > 1)
            raise LogError(f"{path}: column {dup!r} appears twice")
        for i, row in enumerate(rows[1:], start=2):
            if len(row) != len(header):
                raise LogError(f"{path}: line {i} has {len(row)} fields, the header has {len(header)}")
            for h, v in zip(header, row):
                cols[h].append(v)
        return cols
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path)
    except Exception as exc:  # pyarrow raises several types for a bad file
        raise LogError(f"{path}: not a readable Parquet file ({exc})") from None
    return {name: table.column(name).to_pylist() for name in table.column_names}


def _numbers(path: Path, name: str, raw: list, *, gaps: bool = False) -> np.ndarray:
    out = np.empty(len(raw), np.float64)
    for i, v in enumerate(raw):
        if gaps and (v is None or (isinstance(v, str) and not v.strip()) or (isinstance(v, float) and math.isnan(v))):
            out[i] = math.nan  # no sample of this sensor in this row
            continue
        try:
            out[i] = float(v)
        except (TypeError, ValueError):
            raise LogError(f"{path}: column {name!r}, row {i + 1}: {v!r} is not a number") from None
        if not math.isfinite(out[i]):
            raise LogError(f"{path}: column {name!r}, row {i + 1}: {v!r} is not finite")
    return out


def read_log(path: str | Path) -> FlightLog:
    """Read a flight log (``.csv`` or ``.parquet``; layout in ``docs/fit.md``).

    Raises:
        FileNotFoundError: no such file.
        LogError: anything that does not follow the layout.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no log file {str(path)!r}")
    if path.suffix not in SUFFIXES:
        raise LogError(f"{path}: unknown log format {path.suffix!r} (known: {', '.join(SUFFIXES)})")
    cols = _read_columns(path)
    if "t_s" not in cols:
        raise LogError(f"{path}: missing column 't_s' (columns: {', '.join(cols)})")
    t = _numbers(path, "t_s", cols["t_s"])
    if t.size < 2:
        raise LogError(f"{path}: {t.size} rows; a log needs at least 2")
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise LogError(f"{path}: column 't_s', row {i + 1}: {float(t[i])!r} is not after the previous time {float(t[i - 1])!r}")
    pose = {}
    for key, options in POSE_COLUMNS.items():
        found = [(n, f) for n, f in options if n in cols]
        if len(found) != 1:
            names = " or ".join(repr(n) for n, _ in options)
            why = "missing column" if not found else "give only one of the columns"
            raise LogError(f"{path}: {why} {names} (columns: {', '.join(cols)})")
        name, factor = found[0]
        pose[key] = _numbers(path, name, cols[name]) * factor
    valve_cols = sorted((int(m.group(1)), n) for n in cols if (m := _VALVE.match(n)))
    if not valve_cols:
        raise LogError(f"{path}: no valve columns (expected valve_1 .. valve_N)")
    numbers = [k for k, _ in valve_cols]
    if numbers != list(range(1, len(numbers) + 1)):
        missing = min(set(range(1, max(numbers) + 1)) - set(numbers))
        raise LogError(f"{path}: missing column 'valve_{missing}' (valve columns must be valve_1 .. valve_N)")
    valves = np.stack([_numbers(path, n, cols[n]) for _, n in valve_cols], axis=1)
    out = np.argwhere((valves < 0) | (valves > 1))
    if out.size:
        i, k = out[0]
        raise LogError(f"{path}: column 'valve_{k + 1}', row {i + 1}: {float(valves[i, k])!r} is outside [0, 1]")
    pressure = _numbers(path, "pressure_bar", cols["pressure_bar"], gaps=True) if "pressure_bar" in cols else None
    if pressure is not None and not np.any(np.isfinite(pressure)):
        raise LogError(f"{path}: column 'pressure_bar' has no values (leave the column out instead)")
    if pressure is not None and np.any(pressure < 0):
        i = int(np.flatnonzero(pressure < 0)[0])
        raise LogError(f"{path}: column 'pressure_bar', row {i + 1}: {float(pressure[i])!r} is negative")
    known = {"t_s", *OPTIONAL_COLUMNS, *(n for _, n in valve_cols), *(n for o in POSE_COLUMNS.values() for n, _ in o)}
    unknown = [c for c in cols if c not in known]
    if unknown:
        raise LogError(f"{path}: unknown column {unknown[0]!r} (layout: docs/fit.md)")
    return FlightLog(
        t_s=t,
        position_m=np.stack([pose["x"], pose["y"]], axis=1),
        # Motion capture exports the yaw wrapped to (-pi, pi]; the model's
        # heading is continuous, so unwrap it (samples must be < pi apart).
        yaw_rad=np.unwrap(pose["yaw"]),
        valves=valves,
        pressure_bar=pressure,
        source=str(path),
    )


def log_columns(log: FlightLog, *, wrap_yaw: bool = True) -> dict[str, np.ndarray]:
    """The layout's columns of ``log`` (yaw wrapped to ``(-pi, pi]`` as a
    motion-capture system exports it, unless ``wrap_yaw`` is False)."""
    yaw = np.angle(np.exp(1j * log.yaw_rad)) if wrap_yaw else log.yaw_rad
    cols = {"t_s": log.t_s, "x_m": log.position_m[:, 0], "y_m": log.position_m[:, 1], "yaw_rad": yaw}
    cols.update({f"valve_{k + 1}": log.valves[:, k] for k in range(log.n_thrusters)})
    if log.pressure_bar is not None:
        cols["pressure_bar"] = log.pressure_bar
    return cols


def write_log(log: FlightLog, path: str | Path) -> Path:
    """Write ``log`` as ``.csv`` or ``.parquet`` (by suffix) in the layout."""
    path = Path(path)
    if path.suffix not in SUFFIXES:
        raise LogError(f"{path}: unknown log format {path.suffix!r} (known: {', '.join(SUFFIXES)})")
    cols = log_columns(log)
    if path.suffix == ".csv":
        names = list(cols)
        with path.open("w", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            w.writerow(names)
            for i in range(log.n_samples):
                w.writerow(["" if math.isnan(cols[n][i]) else repr(float(cols[n][i])) for n in names])
    else:
        import pyarrow as pa
        import pyarrow.parquet as pq

        pq.write_table(pa.table({n: np.asarray(v, np.float64) for n, v in cols.items()}), path)
    return path
