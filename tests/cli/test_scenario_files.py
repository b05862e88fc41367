"""Scenario files the loader cannot read as they are: each error names the
file (and the line or field), through the library and through the CLI."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from formation.cli import main
from formation.scenario import ScenarioError, load

REPO = Path(__file__).resolve().parents[2]
GOTO = (REPO / "scenarios" / "goto_v1.toml").read_text(encoding="utf-8")


def cli_error(argv, capsys) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    return err


def test_utf16_file_is_named(tmp_path, capsys):
    path = tmp_path / "wide_v1.toml"
    path.write_text(GOTO, encoding="utf-16")
    with pytest.raises(ScenarioError, match="is UTF-16 text"):
        load(path)
    err = cli_error(["run", str(path)], capsys)
    assert str(path) in err and "UTF-8" in err
    err = cli_error(["sweep", str(path), "--runs", "2", "--out", str(tmp_path / "r.parquet")], capsys)
    assert str(path) in err and "UTF-16" in err


def test_non_utf8_bytes_name_the_file_and_line(tmp_path):
    path = tmp_path / "latin_v1.toml"
    path.write_bytes(GOTO.replace("One slider", "Un planeur \xe9").encode("latin-1"))
    with pytest.raises(ScenarioError, match=r"latin_v1.toml: is not UTF-8 text \(byte 0xe9 on line 6\)"):
        load(path)


def test_utf8_byte_order_mark_is_accepted(tmp_path):
    path = tmp_path / "bom_v1.toml"
    path.write_bytes(b"\xef\xbb\xbf" + GOTO.encode("utf-8"))
    assert load(path).name == "goto_v1"


def test_a_5000_digit_integer_names_the_line_and_key(tmp_path, capsys):
    path = tmp_path / "long_v1.toml"
    path.write_text(GOTO.replace("pressure_bar = 200.0", "pressure_bar = " + "9" * 5000))
    line = GOTO[: GOTO.index("pressure_bar = 200.0")].count("\n") + 1
    with pytest.raises(ScenarioError, match=rf"long_v1.toml: line {line}: pressure_bar = <an integer of 5000 digits>"):
        load(path)
    err = cli_error(["sweep", str(path), "--runs", "2", "--out", str(tmp_path / "r.parquet")], capsys)
    assert "long_v1.toml" in err and f"line {line}" in err


@pytest.mark.parametrize("value, shown, rule", [("1e300", "1e+300", "is too large for float32"),
                                                ("1e-300", "1e-300", "is too small for float32")])
def test_numbers_float32_cannot_hold_are_refused(tmp_path, capsys, value, shown, rule):
    path = tmp_path / "heavy_v1.toml"
    path.write_text(GOTO.replace("pressure_bar = 200.0", f"pressure_bar = 200.0\nmass_kg = {value}"))
    with pytest.raises(ScenarioError, match=rf"agents\[0\].mass_kg = {re.escape(shown)}: {rule}"):
        load(path)
    assert rule in cli_error(["run", str(path)], capsys)
    err = cli_error(["sweep", "goto_v1", "--runs", "2", "--vary", f"agents.s1.mass_kg={value}",
                     "--out", str(tmp_path / "r.parquet")], capsys)
    assert "--vary" in err and rule in err
