"""The import layers of ``pyproject.toml`` hold (``docs/architecture.md``).

Runs import-linter's contracts on this checkout, so the README's test command
enforces them: a module that imports a layer above its own fails here, naming
the import chain.
"""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Function-local imports of the project that may stay: each guards an optional
#: dependency or the CLI's start-up (docs/architecture.md, "Imports").
ALLOWED_LOCAL = {
    "formation/__init__.py": "formation.parallel_env imports PettingZoo on use",
    "formation/env/registry.py": "make_env imports PettingZoo on use",
    "formation/env/live.py": "render_mode='human' imports formation.viz (rerun) on use",
    "formation/viz/sweep_record.py": "the recording is skipped when rerun is missing",
}
_LOCAL = re.compile(r"^\s+(from (formation|policies)[. ]|import (formation|policies))")


def test_import_contracts_are_kept(monkeypatch):
    lint = pytest.importorskip("importlinter.cli")
    monkeypatch.chdir(ROOT)  # analyse this checkout's packages
    assert lint.lint_imports(config_filename=str(ROOT / "pyproject.toml"), no_cache=True, no_logo=True) == 0


def test_function_local_project_imports_only_where_guarded():
    found = {}
    for base in ("formation", "policies"):
        for p in sorted((ROOT / base).rglob("*.py")):
            rel = p.relative_to(ROOT).as_posix()
            if rel in ALLOWED_LOCAL:
                continue
            hits = [i + 1 for i, line in enumerate(p.read_text(encoding="utf-8").splitlines()) if _LOCAL.match(line)]
            if hits:
                found[rel] = hits
    assert not found, f"function-local project imports outside the allowed guards: {found}"
