"""Docs that cannot drift: every shell command in ``docs/*.md`` and the README
is run, and the pages' other checkable claims are checked.

Rules (so that a new page is covered without editing this file):

* A command is a line of a fenced block labelled ``bash``/``sh``/``shell``, a
  ``$ `` line of a ``console`` block (the lines after it are its expected
  output: each must appear in what it prints), or a line of an unlabelled
  block that starts with a command word (``formation``, ``python``, ...).
  ``text`` blocks are transcripts and synopses, not run.
* ``formation ...`` runs as ``python -m formation.cli ...`` from this checkout;
  ``pip install ... && X`` runs ``X`` (installing is the environment's job);
  a sweep's ``--runs N`` is cut to :data:`DOC_RUNS` (small run counts, the same
  commands). Each page's commands run in order in one fresh directory, with
  no display.
* Expected output with ``error:`` means exit status 2; otherwise 0, or 1 for
  ``formation run`` (mission failed).
* :data:`NOT_RUN` lists the few commands that are not run, each with why; an
  entry that no page has any more fails the test.
* The default suite runs the commands that fly nothing (help, error
  examples); every command, flights included, is marked ``slow``
  (``python -m pytest -m slow``; ``.ci/run`` runs it after the README's).
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PAGES = sorted((REPO / "docs").glob("*.md")) + [REPO / "README.md"]
COMMAND_LANGS = ("bash", "sh", "shell")
COMMAND_WORDS = ("formation", "python", "pip", "mkdocs", "rerun", "ray")
#: Largest ``--runs`` a docs command flies here.
DOC_RUNS = 20
#: Seconds one docs command may take (a compile of docking_v1 is 70-85 s on 2 cores).
COMMAND_TIMEOUT_S = 900

#: Commands not run (prefix of the command as written -> why).
NOT_RUN = {
    "python -m pytest": "the test suite itself (the README's test command; it would recurse)",
    "rerun ": "opens the rerun viewer (a GUI or a web server)",
    "ray start": "starts nodes of a Ray cluster (machines this test does not have)",
    "formation sweep docking_v1 --runs 1000000 --chunk-size 2048 --backend ray --address head:6379":
        "needs the Ray cluster of the lines before",
    "python policies/train_ippo.py": "writes policies/trained/ (the shipped policy); tests/env/test_training.py trains",
    "python policies/train_sb3.py": "writes policies/trained/; tests/env/test_sb3.py runs Stable-Baselines3",
    "python policies/evaluate_trained.py": "rewrites the shipped figures policies/trained/*_eval.json (200 runs); tests/policies loads the actors",
}

_FENCE = re.compile(r"^```([\w-]*)[^\n]*\n(.*?)^```", re.S | re.M)


def doc_commands(page: Path) -> list[tuple[str, list[str]]]:
    """``(command, expected output lines)`` of a page, in order."""
    out: list[tuple[str, list[str]]] = []
    for m in _FENCE.finditer(page.read_text(encoding="utf-8")):
        lang, body = m.group(1), m.group(2)
        lines = body.replace("\\\n", " ").splitlines()
        if lang == "console":
            for line in lines:
                if line.startswith("$ "):
                    out.append((line[2:].strip(), []))
                elif line.strip() and out:
                    out[-1][1].append(line.strip())
            continue
        first = next((ln for ln in lines if ln.strip()), "")
        if lang in COMMAND_LANGS or (lang == "" and first.split(" ", 1)[0] in COMMAND_WORDS):
            for line in lines:
                tokens = shlex.split(line, comments=True)
                if tokens:
                    out.append((" ".join(t if t == "&&" else shlex.quote(t) for t in tokens), []))
    return out


def _skipped(command: str) -> str | None:
    if command.startswith("pip install") and " && " in command:
        command = command.split(" && ", 1)[1]
    for prefix, why in NOT_RUN.items():
        if command.startswith(prefix):
            return why
    if re.fullmatch(r"pip install [^&]*", command):
        return "installs packages (the environment's job)"
    return None


def _argv(command: str) -> list[str]:
    if " && " in command:
        first, rest = command.split(" && ", 1)
        assert first.startswith("pip install"), f"only `pip install ... && X` is chained in the docs: {command}"
        command = rest
    tokens = shlex.split(command)
    for i, t in enumerate(tokens[:-1]):
        if t == "--runs" and tokens[:2] == ["formation", "sweep"]:  # (view's --runs are ids)
            tokens[i + 1] = str(min(int(tokens[i + 1]), DOC_RUNS))
    if tokens[0] == "formation":
        return [sys.executable, "-m", "formation.cli", *tokens[1:]]
    if tokens[0] == "python":
        rest = [str(REPO / t) if i == 0 and (REPO / t).is_file() else t for i, t in enumerate(tokens[1:])]
        return [sys.executable, *rest]
    raise AssertionError(f"a docs command this test does not know how to run: {command}")


def _flies(command: str, expected: list[str]) -> bool:
    if any("error:" in line for line in expected):
        return False
    return not re.search(r"(^| )--(help|version)\b", command)


def _run_page(page: Path, tmp_path: Path, *, quick: bool) -> int:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET")}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["MPLBACKEND"] = "Agg"
    ran = 0
    for command, expected in doc_commands(page):
        if _skipped(command) or (quick and _flies(command, expected)):
            continue
        proc = subprocess.run(_argv(command), cwd=tmp_path, env=env, capture_output=True, text=True,
                              timeout=COMMAND_TIMEOUT_S)
        printed = " ".join((proc.stdout + proc.stderr).split())
        where = f"{page.relative_to(REPO)}: `{command}`"
        for line in expected:
            assert " ".join(line.split()) in printed, f"{where} did not print {line!r}; it printed:\n{printed[-3000:]}"
        allowed = {2} if any("error:" in ln for ln in expected) else ({0, 1} if command.startswith("formation run") else {0})
        assert proc.returncode in allowed, f"{where} exited {proc.returncode}:\n{proc.stderr[-3000:]}"
        if 2 in allowed:
            assert "Traceback" not in proc.stderr, where
        ran += 1
    return ran


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_docs_commands_that_fly_nothing(page, tmp_path):
    _run_page(page, tmp_path, quick=True)


@pytest.mark.slow
@pytest.mark.parametrize("page", [p for p in PAGES if doc_commands(p)], ids=lambda p: p.name)
def test_docs_commands(page, tmp_path):
    assert _run_page(page, tmp_path, quick=False) > 0 or all(_skipped(c) for c, _ in doc_commands(page))


def test_not_run_list_is_current():
    commands = [c.split(" && ", 1)[-1] for page in PAGES for c, _ in doc_commands(page)]
    for prefix in NOT_RUN:
        assert any(c.startswith(prefix) for c in commands), f"NOT_RUN entry {prefix!r} is in no page any more"


def test_readme_commands_are_run_and_the_test_command_is_not():
    readme = doc_commands(REPO / "README.md")
    assert any(c.startswith("pip install -e . && formation sweep docking_v1") for c, _ in readme)
    test_cmd = next(c for c, _ in readme if c.endswith("python -m pytest"))
    assert _skipped(test_cmd) == NOT_RUN["python -m pytest"]


def test_scenario_example_is_the_bundled_file():
    page = (REPO / "docs" / "scenarios.md").read_text(encoding="utf-8")
    assert '--8<-- "scenarios/docking_v1.toml"' in page
    for path in sorted((REPO / "scenarios").glob("*.toml")):
        assert f"| `{path.stem}` |" in page, f"bundled scenario {path.stem} is missing from docs/scenarios.md"


def test_docs_cite_only_what_the_repository_has():
    for page in PAGES:
        text = page.read_text(encoding="utf-8")
        for bad in ("DESIGN.md", "shared/seeds", "/work/", "/home/"):
            assert bad not in text, f"{page.name} cites {bad!r}, which is not in the repository"
        for target in re.findall(r"\]\(([^)#:]+\.md)", text):
            assert (page.parent / target).is_file(), f"{page.name} links to a missing page {target}"


def test_tested_versions_are_the_bounds_in_pyproject():
    """docs/index.md states the tested range of each API-sensitive dependency,
    and it is the range pyproject.toml allows (bounded above)."""
    from importlib.metadata import version

    deps = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]
    spec = {re.split(r"[<>=!~ \[]", d, maxsplit=1)[0]: d for d in deps}
    page = (REPO / "docs" / "index.md").read_text(encoding="utf-8")
    for name in ("jax", "rerun-sdk", "pettingzoo", "gymnasium", "ml_dtypes"):
        rng = spec[name][len(name):]
        assert "<" in rng, f"{name} has no upper bound in pyproject.toml"
        assert f"| `{name}` | `{rng}` |" in page, f"docs/index.md does not state {name}{rng}"
        installed = version(name)
        lo = re.search(r">=([\d.]+)", rng).group(1)
        hi = re.search(r"<([\d.]+)", rng).group(1)
        as_tuple = lambda v: tuple(int(x) for x in re.findall(r"\d+", v)[:3])  # noqa: E731
        assert as_tuple(lo) <= as_tuple(installed) < as_tuple(hi), f"installed {name} {installed} is outside {rng}"


def test_wide_code_blocks_wrap_on_the_site():
    config = (REPO / "mkdocs.yml").read_text(encoding="utf-8")
    assert "stylesheets/extra.css" in config
    css = (REPO / "docs" / "stylesheets" / "extra.css").read_text(encoding="utf-8")
    assert re.search(r"pre > code \{[^}]*white-space: pre-wrap", css)
