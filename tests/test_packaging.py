"""The wheel ships the bundled scenarios: built from a copy of the source tree
(so the checkout gets no build/ directory), offline, without dependencies.
``.ci/run`` goes further: it installs the wheel in a fresh venv and flies a
bundled scenario from another directory."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SOURCES = ("formation", "policies", "scenarios", "setup.py", "pyproject.toml", "README.md", "MANIFEST.in")


def test_wheel_carries_every_bundled_scenario(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    for name in SOURCES:
        path = REPO / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(path, src / name)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
                    "-w", str(tmp_path / "dist"), str(src)], check=True, capture_output=True)
    (wheel,) = (tmp_path / "dist").glob("formation-*.whl")
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        bundled = sorted((REPO / "scenarios").glob("*.toml"))
        assert bundled
        for path in bundled:
            inside = f"formation/scenarios/{path.name}"
            assert inside in names, f"{path.name} is not in the wheel"
            assert z.read(inside) == path.read_bytes()
        assert "policies/trained/goto_v1_wrench.npz" in names


def test_editable_checkout_reads_scenarios_in_place():
    from formation.scenario import SCENARIO_DIR, bundled_names

    assert SCENARIO_DIR == REPO / "scenarios"
    assert set(bundled_names()) == {p.stem for p in (REPO / "scenarios").glob("*.toml")}
