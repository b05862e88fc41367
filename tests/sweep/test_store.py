"""Parts on disk without flying: checksums in the manifest, checked before a
resume flies anything; atomic writes; a garbled manifest named."""

from __future__ import annotations

import json

import numpy as np
import pytest

from formation.sweep.store import MANIFEST, Parts, atomic_write_bytes, read_manifest

MANIFEST_DOC = {"format": 2, "formation_version": "0", "scenario_name": "x_v1", "scenario_text": "",
                "scenario_sha256": "0" * 64, "args": {"runs": 12, "seed": 0}}


def columns(start, stop):
    ids = np.arange(start, stop)
    return {"run_id": ids, "success": ids % 2 == 0, "time_to_success_s": ids * 1.0}


def three_parts(out):
    parts = Parts.open(out, MANIFEST_DOC, resume=False)
    for a in (0, 4, 8):
        parts.write(a, a + 4, columns(a, a + 4))
    return parts


def test_parts_carry_checksums_and_assemble(tmp_path):
    out = tmp_path / "r.parquet"
    parts = three_parts(out)
    recorded = read_manifest(parts.dir / MANIFEST)["parts"]
    assert sorted(recorded) == [f"runs_{a:08d}_{a + 4:08d}.parquet" for a in (0, 4, 8)]
    assert Parts.open(out, MANIFEST_DOC, resume=True).verify() == []
    table = Parts.open(out, MANIFEST_DOC, resume=True).assemble(12)
    assert table.column("run_id").to_pylist() == list(range(12)) and not parts.dir.exists()


def test_bad_parts_are_deleted_before_flying(tmp_path):
    import pyarrow.parquet as pq

    out = tmp_path / "r.parquet"
    parts = three_parts(out)
    p0, p4, p8 = (parts.dir / f"runs_{a:08d}_{a + 4:08d}.parquet" for a in (0, 4, 8))
    p0.write_bytes(p0.read_bytes()[:50])  # truncated
    pq.write_table(pq.read_table(p4), p4, compression="gzip")  # same values, other bytes
    (parts.dir / "runs_00000012_00000016.parquet").write_bytes(p8.read_bytes())  # not in the manifest
    (parts.dir / ".runs_00000000_00000004.parquet.tmp-99").write_bytes(b"half")  # a crash mid-write
    again = Parts.open(out, MANIFEST_DOC, resume=True)
    notes = again.verify()
    assert len(notes) == 3 and all("flown again" in n for n in notes)
    assert [p.name for p in sorted(again.dir.iterdir())] == [MANIFEST, p8.name]
    assert again.done_ranges() == [(8, 12)]
    assert sorted(read_manifest(again.dir / MANIFEST)["parts"]) == [p8.name]


def test_tampered_after_the_check_is_refused_at_assembly(tmp_path):
    out = tmp_path / "r.parquet"
    parts = three_parts(out)
    p4 = parts.dir / "runs_00000004_00000008.parquet"
    p4.write_bytes(p4.read_bytes() + b"x")
    with pytest.raises(ValueError, match="runs_00000004_00000008.parquet changed"):
        parts.assemble(12)
    assert not out.exists()


def test_garbled_manifest_names_the_file(tmp_path):
    out = tmp_path / "r.parquet"
    three_parts(out)
    path = tmp_path / "r.parquet.parts" / MANIFEST
    path.write_text(json.dumps(MANIFEST_DOC)[:30])
    with pytest.raises(ValueError, match=f"{path} is not valid JSON"):
        Parts.open(out, MANIFEST_DOC, resume=True)
    path.write_bytes(b"\xff\xfe garbage")
    with pytest.raises(ValueError, match="is not valid JSON"):
        Parts.open(out, MANIFEST_DOC, resume=True)


def test_atomic_write_leaves_nothing_on_failure(tmp_path, monkeypatch):
    import os

    target = tmp_path / "f.bin"
    target.write_bytes(b"old")

    def fail(*args):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(OSError):
        atomic_write_bytes(b"new", target)
    assert target.read_bytes() == b"old" and [p.name for p in tmp_path.iterdir()] == ["f.bin"]
