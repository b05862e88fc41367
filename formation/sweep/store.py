"""Results on disk: chunk parts written atomically, a manifest, and the final file.

Promises:

* A sweep writing ``results.parquet`` keeps its finished chunks in the sidecar
  directory ``results.parquet.parts/`` as ``runs_<start>_<stop>.parquet`` (run
  ids ``start <= i < stop``), each written to a temporary name and moved into
  place with :func:`os.replace`, so a crash or Ctrl-C never leaves a half file
  under a final name and loses no finished chunk.
* ``manifest.json`` in that directory records what the sweep *is* (scenario
  hash, run count, seed, dispersions, policy, ...) and the sha256 of every
  finished part (``"parts": {file name: sha256}``), rewritten atomically after
  each part. :meth:`Parts.open` with ``resume=True`` refuses parts whose
  manifest differs, naming the fields, and a manifest that is not JSON, naming
  the file.
* Before anything is flown, a resumed sweep checks every part against its
  checksum (:meth:`Parts.verify`): a part that is truncated, corrupt, edited or
  not in the manifest is deleted and its runs are flown again; leftover
  temporary files are removed.
* :meth:`Parts.assemble` checks the checksums once more, concatenates the
  parts in run order, checks that every run ``0 .. N-1`` is there exactly
  once, writes the final file atomically with the metadata below, and removes
  the sidecar directory.

Schema metadata of every file (bytes keys and values, as Parquet stores them):
``formation.version``, ``formation.scenario`` (the scenario's TOML text),
``formation.scenario_sha256``, ``formation.scenario_name``, ``formation.sweep``
(a JSON object of the sweep's arguments).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

MANIFEST = "manifest.json"
#: Columns that make a Parquet file a sweep's results.
REQUIRED_COLUMNS = ("run_id", "success")
#: Columns the summary table needs besides (``formation report``; docs/sweeps.md).
SUMMARY_COLUMNS = (*REQUIRED_COLUMNS, "time_to_success_s")
_PART = re.compile(r"^runs_(\d{8})_(\d{8})\.parquet$")


def sha256_text(text: str) -> str:
    """Hex sha256 of a text's UTF-8 bytes."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def parts_dir(out: str | os.PathLike) -> Path:
    """The sidecar directory of a results file: ``<out>.parts``."""
    out = Path(out)
    return out.with_name(out.name + ".parts")


def trajectories_path(out: str | os.PathLike) -> Path:
    """Where the recorded trajectories of ``out`` go: ``<stem>.trajectories.parquet``."""
    out = Path(out)
    return out.with_name(out.stem + ".trajectories.parquet")


def _tmp_name(path: Path) -> Path:
    return path.with_name(f".{path.name}.tmp-{os.getpid()}")


def atomic_write_bytes(data: bytes, path: str | os.PathLike) -> None:
    """Write ``data`` so that ``path`` is either absent, old, or complete."""
    path = Path(path)
    tmp = _tmp_name(path)
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def table_bytes(table: pa.Table) -> bytes:
    """A table as the bytes of a Parquet file."""
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    return sink.getvalue().to_pybytes()


def atomic_write_table(table: pa.Table, path: str | os.PathLike) -> str:
    """Write a Parquet file atomically (see :func:`atomic_write_bytes`); returns its sha256."""
    data = table_bytes(table)
    atomic_write_bytes(data, path)
    return hashlib.sha256(data).hexdigest()


def _atomic_write_text(text: str, path: Path) -> None:
    atomic_write_bytes(text.encode("utf-8"), path)


def check_out(out: str | os.PathLike) -> Path:
    """The results path, if a file can be written there (before anything is flown).

    Raises:
        ValueError: ``out`` is a directory.
        FileNotFoundError: its directory does not exist (it is not created).
    """
    out = Path(out)
    if out.is_dir():
        raise ValueError(f"--out {out} is a directory; give a file name, e.g. {out / 'results.parquet'}")
    if not out.parent.is_dir():
        raise FileNotFoundError(f"--out {out}: the directory {out.parent} does not exist (create it first)")
    return out


def read_manifest(path: Path) -> dict:
    """The manifest of a parts directory.

    Raises:
        ValueError: not a JSON object (naming the file).
    """
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path} is not valid JSON ({exc}); delete {path.parent} to start the sweep over") from None
    if not isinstance(data, dict) or "args" not in data:
        raise ValueError(f"{path} is not a sweep manifest (no \"args\"); delete {path.parent} to start the sweep over")
    return data


def metadata(manifest: dict) -> dict[bytes, bytes]:
    """Parquet schema metadata for a sweep described by ``manifest``."""
    return {
        b"formation.version": manifest["formation_version"].encode(),
        b"formation.scenario": manifest["scenario_text"].encode(),
        b"formation.scenario_sha256": manifest["scenario_sha256"].encode(),
        b"formation.scenario_name": manifest["scenario_name"].encode(),
        b"formation.sweep": json.dumps(manifest["args"], sort_keys=True).encode(),
    }


def columns_to_table(columns: dict[str, np.ndarray], meta: dict[bytes, bytes] | None = None) -> pa.Table:
    """A table from equal-length 1-D columns (strings, numbers, bools)."""
    table = pa.table({k: pa.array(np.asarray(v)) for k, v in columns.items()})
    return table.replace_schema_metadata(meta) if meta else table


class Parts:
    """The sidecar directory of one sweep."""

    def __init__(self, out: str | os.PathLike, manifest: dict):
        self.out = Path(out)
        self.dir = parts_dir(out)
        self.manifest = manifest

    @classmethod
    def open(cls, out: str | os.PathLike, manifest: dict, *, resume: bool) -> "Parts":
        """Create the parts directory, or (``resume``) reopen a matching one.

        Raises:
            ValueError: parts exist but ``resume`` is off, or ``resume`` is on and
                the recorded sweep differs (scenario hash or arguments).
            FileNotFoundError: ``resume`` with no parts directory.
        """
        parts = cls(out, manifest)
        mpath = parts.dir / MANIFEST
        if resume:
            if not mpath.exists():
                done = f"; {parts.out} is complete" if parts.out.exists() else ""
                raise FileNotFoundError(f"--resume: no interrupted sweep at {parts.dir} (nothing to resume{done})")
            old = read_manifest(mpath)
            problems = []
            if old.get("scenario_sha256") != manifest["scenario_sha256"]:
                problems.append(
                    f"scenario sha256 {manifest['scenario_sha256'][:12]}... differs from the "
                    f"interrupted sweep's {str(old.get('scenario_sha256'))[:12]}... (the scenario file changed)"
                )
            old_args, new_args = old.get("args", {}), manifest["args"]
            for key in sorted(set(old_args) | set(new_args)):
                if old_args.get(key) != new_args.get(key):
                    problems.append(f"{key}: interrupted sweep had {old_args.get(key)!r}, now {new_args.get(key)!r}")
            if problems:
                raise ValueError(f"--resume: {parts.dir} belongs to a different sweep: " + "; ".join(problems))
            parts.manifest = {**manifest, "parts": dict(old.get("parts") or {})}
            return parts
        if parts.dir.exists() and parts.done_ranges():
            raise ValueError(
                f"{parts.dir} holds the parts of an interrupted sweep; pass --resume to continue it, "
                "or delete the directory to start over"
            )
        parts.dir.mkdir(exist_ok=True)
        parts.manifest = {**manifest, "parts": {}}
        parts._save_manifest()
        return parts

    def _save_manifest(self) -> None:
        _atomic_write_text(json.dumps(self.manifest, indent=1, sort_keys=True), self.dir / MANIFEST)

    def verify(self) -> list[str]:
        """Delete every part whose bytes do not match the manifest's sha256 (and
        leftover temporary files), so their runs are flown again.

        Returns:
            One line per deleted part, naming it and why.
        """
        known = self.manifest.setdefault("parts", {})
        notes = []
        for p in sorted(self.dir.iterdir()):
            if p.name.startswith(".") and ".tmp-" in p.name:
                p.unlink()
                continue
            if not _PART.match(p.name):
                continue
            expected = known.get(p.name)
            actual = hashlib.sha256(p.read_bytes()).hexdigest()
            if expected != actual:
                why = "not in the manifest" if expected is None else "its sha256 differs from the manifest's (truncated, corrupt or edited)"
                notes.append(f"{p}: {why}; its runs are flown again")
                p.unlink()
                known.pop(p.name, None)
        for name in [n for n in known if not (self.dir / n).exists()]:
            known.pop(name)
        self._save_manifest()
        return notes

    def done_ranges(self) -> list[tuple[int, int]]:
        """``[start, stop)`` ranges of the finished parts, sorted."""
        out = []
        for p in self.dir.iterdir():
            m = _PART.match(p.name)
            if m:
                out.append((int(m.group(1)), int(m.group(2))))
        return sorted(out)

    def done_ids(self) -> np.ndarray:
        """Run ids already finished (sorted, unique)."""
        ranges = self.done_ranges()
        if not ranges:
            return np.zeros((0,), np.int64)
        return np.unique(np.concatenate([np.arange(a, b) for a, b in ranges]))

    def write(self, start: int, stop: int, columns: dict[str, np.ndarray]) -> Path:
        """Write the rows of runs ``start <= i < stop`` as one part, atomically."""
        ids = np.asarray(columns["run_id"])
        if not np.array_equal(ids, np.arange(start, stop)):
            raise ValueError(f"part [{start}, {stop}) holds run ids {ids[:3]}...")
        path = self.dir / f"runs_{start:08d}_{stop:08d}.parquet"
        digest = atomic_write_table(columns_to_table(columns, metadata(self.manifest)), path)
        # A part written but not yet in the manifest (a crash in between) is
        # not trusted on resume: it is flown again.
        self.manifest.setdefault("parts", {})[path.name] = digest
        self._save_manifest()
        return path

    def assemble(self, n_runs: int) -> pa.Table:
        """Join the parts into the final file (atomically) and remove the parts."""
        ranges = self.done_ranges()
        known = self.manifest.get("parts", {})
        tables = []
        for a, b in ranges:
            path = self.dir / f"runs_{a:08d}_{b:08d}.parquet"
            data = path.read_bytes()
            if hashlib.sha256(data).hexdigest() != known.get(path.name):
                raise ValueError(f"{path} changed while the sweep ran (sha256 differs from {self.dir / MANIFEST}); "
                                 "run the same command with --resume to fly its runs again")
            tables.append(pq.read_table(pa.BufferReader(data)))
        table = pa.concat_tables([t.replace_schema_metadata(None) for t in tables], promote_options="default")
        table = table.sort_by("run_id")
        ids = table.column("run_id").to_numpy()
        if not np.array_equal(ids, np.arange(n_runs)):
            missing = np.setdiff1d(np.arange(n_runs), ids)
            raise RuntimeError(f"parts in {self.dir} do not cover runs 0..{n_runs - 1} once (missing {missing[:5]})")
        table = table.replace_schema_metadata(metadata(self.manifest))
        atomic_write_table(table, self.out)
        shutil.rmtree(self.dir)
        return table


def read_results(path: str | os.PathLike, required: tuple[str, ...] = REQUIRED_COLUMNS
                 ) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """Read a results file.

    Args:
        path: a file written by ``formation sweep``.
        required: columns it must have (e.g. :data:`SUMMARY_COLUMNS`).

    Returns:
        ``(columns, meta)``: column name -> numpy array, and the schema metadata
        with the ``formation.`` prefix dropped (``version``, ``scenario``,
        ``scenario_sha256``, ``scenario_name``, ``sweep``).

    Raises:
        FileNotFoundError: no such file.
        ValueError: the file is not Parquet, or lacks a column of
            ``required`` (naming the file and the columns).
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no results file {path}")
    if path.is_dir():
        raise ValueError(f"{path} is a directory, not a results file (.parquet)")
    try:
        table = pq.read_table(path)
    except pa.ArrowInvalid as exc:
        raise ValueError(f"{path} is not a Parquet file: {exc}") from None
    except OSError as exc:
        raise ValueError(f"{path} cannot be read as Parquet: {exc}") from None
    raw = table.schema.metadata or {}
    meta = {k.decode()[len("formation."):]: v.decode() for k, v in raw.items() if k.startswith(b"formation.")}
    missing = [c for c in required if c not in table.column_names]
    if missing:
        raise ValueError(f"{path} is not a formation sweep result: no column {', '.join(missing)}")
    return table_columns(table), meta


def table_columns(table) -> dict:
    """Column name -> NumPy array of a sweep's Parquet table (strings as object arrays)."""
    columns = {}
    for name in table.column_names:
        col = table.column(name)
        if pa.types.is_string(col.type) or pa.types.is_large_string(col.type) or pa.types.is_dictionary(col.type):
            columns[name] = np.asarray(col.to_pylist(), dtype=object)
        else:
            columns[name] = col.to_numpy(zero_copy_only=False)
    return columns
