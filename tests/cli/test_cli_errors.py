"""The CLI's one error path: a user error is one line naming the argument or
file, exit status 2, no traceback, and nothing left on disk. None of these
tests flies a run (every error is found before that)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from formation import cli
from formation.cli import main

REPO = Path(__file__).resolve().parents[2]


def error_line(capsys) -> str:
    """The one line a user error prints (and check that it is one line, no traceback)."""
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


@pytest.mark.parametrize(
    "argv, names",
    [
        (["run", "goto_v1", "--seed", "18446744073709551616"], "argument --seed"),
        (["run", "goto_v1", "--seed", "-1"], "argument --seed"),
        (["run", "goto_v1", "--run", "-2"], "argument --run"),
        (["sweep", "goto_v1", "--out", "r.parquet", "--seed", str(2**32)], "argument --seed"),
        (["sweep", "goto_v1", "--out", "r.parquet", "--chunk-size", "0"], "argument --chunk-size"),
        (["sweep", "goto_v1", "--out", "r.parquet", "--chunk-size", "-3"], "argument --chunk-size"),
        (["sweep", "goto_v1", "--out", "r.parquet", "--runs", "0"], "argument --runs"),
        (["sweep", "goto_v1", "--out", "r.parquet", "--backend", "ray", "--num-cpus", "0"], "argument --num-cpus"),
        (["sweep", "goto_v1", "--out", "r.parquet", "--record-run", "x"], "argument --record-run"),
        (["view", "r.parquet", "--failed", "0"], "argument --failed"),
        (["trial", "--pressure-bar", "nan"], "argument --pressure-bar"),
        (["sweep", "goto_v1"], "--out"),  # required
    ],
)
def test_bad_arguments_are_one_line_naming_the_argument(argv, names, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == cli.EXIT_USER_ERROR
    line = error_line(capsys)
    assert line.startswith(f"formation {argv[0]}: error:") and names in line


def test_out_a_directory_or_with_a_missing_parent(tmp_path, capsys):
    for out, expect in ((tmp_path, "is a directory"), (tmp_path / "nope" / "r.parquet", str(tmp_path / "nope"))):
        with pytest.raises(SystemExit) as exc:
            main(["sweep", "goto_v1", "--runs", "3", "--out", str(out)])
        assert exc.value.code == 2
        line = error_line(capsys)
        assert "argument --out" in line and expect in line
    assert list(tmp_path.iterdir()) == []  # no parts directory, no parent made
    with pytest.raises(SystemExit):
        main(["run", "goto_v1", "--rerun", str(tmp_path / "nope" / "x.rrd")])
    assert "argument --rerun" in error_line(capsys)
    with pytest.raises(SystemExit):
        main(["report", "r.parquet", "--figures", str(tmp_path / "a" / "b")])
    assert "argument --figures" in error_line(capsys)


def test_library_checks_out_too(tmp_path):
    from formation.sweep.store import check_out

    with pytest.raises(ValueError, match="is a directory"):
        check_out(tmp_path)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        check_out(tmp_path / "nope" / "r.parquet")
    assert check_out(tmp_path / "r.parquet") == tmp_path / "r.parquet"


def test_report_names_the_missing_columns(tmp_path, capsys):
    from formation.sweep.store import atomic_write_table, columns_to_table

    path = tmp_path / "thin.parquet"
    atomic_write_table(columns_to_table({"run_id": np.arange(3), "success": np.ones(3, bool)}), path)
    assert main(["report", str(path)]) == 2
    line = error_line(capsys)
    assert str(path) in line and "time_to_success_s" in line
    (tmp_path / "bad.parquet").write_bytes(b"not parquet")
    assert main(["report", str(tmp_path / "bad.parquet")]) == 2
    assert "bad.parquet" in error_line(capsys)
    assert main(["report", str(tmp_path)]) == 2
    assert "is a directory" in error_line(capsys)


def test_garbled_manifest_names_the_file(tmp_path, capsys):
    out = tmp_path / "r.parquet"
    parts = tmp_path / "r.parquet.parts"
    parts.mkdir()
    (parts / "manifest.json").write_text('{"format": 2, "args": ')
    assert main(["sweep", "goto_v1", "--runs", "3", "--out", str(out), "--resume", "--quiet"]) == 2
    line = error_line(capsys)
    assert str(parts / "manifest.json") in line and "not valid JSON" in line
    (parts / "manifest.json").write_text(json.dumps([1, 2]))
    assert main(["sweep", "goto_v1", "--runs", "3", "--out", str(out), "--resume", "--quiet"]) == 2
    assert "not a sweep manifest" in error_line(capsys)


@pytest.mark.ray
def test_ray_address_with_nothing_listening_fails_fast(tmp_path, capsys):
    pytest.importorskip("ray")
    out = tmp_path / "r.parquet"
    argv = ["sweep", "goto_v1", "--runs", "3", "--out", str(out), "--backend", "ray",
            "--address", "127.0.0.1:1", "--connect-timeout", "2", "--quiet"]
    assert main(argv) == 2
    line = error_line(capsys)
    assert "--address 127.0.0.1:1" in line and "no Ray cluster answers" in line
    assert list(tmp_path.iterdir()) == []
    assert main(argv[:-5] + ["--address", "nohostport", "--quiet"]) == 2
    assert "expected host:port" in error_line(capsys)


def test_ray_init_that_hangs_is_cut_at_the_timeout():
    import threading

    from formation.sweep.backends import _init_with_timeout

    release = threading.Event()

    class HangingRay:
        def init(self, **kwargs):
            release.wait(30)

    try:
        with pytest.raises(ValueError, match="did not connect within 0.2 s"):
            _init_with_timeout(HangingRay(), 0.2, address="10.0.0.1:6379")
    finally:
        release.set()


def test_internal_error_is_status_3_with_a_traceback(monkeypatch, capsys):
    from formation.commands.bodies import openloop

    def broken(args):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(openloop, "run", broken)
    assert main(["openloop"]) == cli.EXIT_INTERNAL_ERROR
    err = capsys.readouterr().err
    assert "Traceback" in err and "internal error" in err


def test_help_has_no_markup_and_every_command_a_description(capsys):
    parser = cli.build_parser()
    text = parser.format_help()
    assert "``" not in text and "`" not in text
    sub = next(a for a in parser._actions if a.dest == "command")
    for name, p in sub.choices.items():
        assert p.description, f"formation {name} has no description"
        assert "``" not in p.format_help(), name


def test_exit_codes_documented():
    page = (REPO / "docs" / "cli.md").read_text()
    for code in (cli.EXIT_OK, cli.EXIT_MISSION_FAILED, cli.EXIT_USER_ERROR, cli.EXIT_INTERNAL_ERROR,
                 cli.EXIT_INTERRUPTED):
        assert re.search(rf"^\| `{code}` \|", page, re.M), f"exit status {code} is not in docs/cli.md"


def test_input_errors_stop_before_jax_is_imported(tmp_path):
    """A scenario that does not exist, an unknown ``--fit`` name and a Ray
    address with nothing behind it are found by the commands' checks
    (``formation.inputs``) before the body, and with it JAX, is imported:
    one child process runs the three and says what it imported."""
    script = (
        "import sys\n"
        "from formation.cli import main\n"
        "codes = [main(['run', 'no_such_v1']), main(['fit', 'flight.csv', '--fit', 'mass,wingspan']),\n"
        "         main(['sweep', 'goto_v1', '--runs', '3', '--backend', 'ray', '--address', '127.0.0.1:1',\n"
        "               '--connect-timeout', '2', '--out', 'g.parquet'])]\n"
        "print(codes, sorted(m for m in ('jax', 'jaxlib', 'ray', 'rerun') if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True, check=True,
                         env={**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])})
    assert out.stdout.strip() == "[2, 2, 2] []", out.stderr
    lines = out.stderr.splitlines()
    assert lines[0].startswith("formation run: error: no scenario file 'no_such_v1' and no bundled scenario")
    assert lines[1].startswith("formation fit: error: --fit 'wingspan': unknown parameter")
    assert lines[2].startswith("formation sweep: error: --address 127.0.0.1:1: no Ray cluster answers there")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "argv, body",
    [
        (["run", "goto_v1"], "run"),
        (["run", "goto_v1", "--rerun", "x.rrd"], "run_record"),
        (["run", "goto_v1", "--spawn"], "run_record"),
        (["sweep", "goto_v1", "--out", "r.parquet"], "sweep"),
        (["sweep", "goto_v1", "--out", "r.parquet", "--record-run", "0"], "sweep_record"),
    ],
)
def test_only_a_recording_body_imports_rerun(argv, body, monkeypatch, tmp_path):
    """``deferred`` picks the recording body only when the command records; the
    plain bodies import nothing of ``formation.viz`` (so not rerun)."""
    import ast
    import types

    import formation.commands as commands

    monkeypatch.chdir(tmp_path)
    args = cli.build_parser().parse_args(argv)
    picked = []
    monkeypatch.setattr(commands.importlib, "import_module",
                        lambda name: picked.append(name) or types.SimpleNamespace(run=lambda args: 0))
    assert args.func(args) == 0 and picked == [f"formation.commands.bodies.{body}"]
    source = REPO / "formation" / "commands" / "bodies" / f"{argv[0]}.py"
    imported = {n.module for n in ast.walk(ast.parse(source.read_text())) if isinstance(n, ast.ImportFrom)}
    assert not any(m.startswith("formation.viz") for m in imported if m), imported
