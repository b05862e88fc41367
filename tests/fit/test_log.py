"""The flight-log layout's errors name the file, the column, the row and the value."""

import pytest

from formation.cli import main
from formation.fit import LogError, read_log

HEADER = "t_s,x_m,y_m,yaw_rad," + ",".join(f"valve_{k}" for k in range(1, 9))
ROW = "{t},2.0,2.0,0.1,0,1,0,0,0,0,0,0"


def _write(tmp_path, lines, name="log.csv"):
    p = tmp_path / name
    p.write_text("\n".join(lines) + "\n")
    return p


def test_a_good_log_reads_with_units_converted(tmp_path):
    header = HEADER.replace("x_m", "x_mm").replace("y_m", "y_mm").replace("yaw_rad", "yaw_deg") + ",pressure_bar"
    p = _write(tmp_path, ["# exported by a motion-capture system", header, "0.0,2000,1000,180,0,1,0,0,0,0,0,0,200", "0.01,2001,1000,-179,0,0,0,0,0,0,0,0,200"])
    log = read_log(p)
    assert log.position_m[1].tolist() == pytest.approx([2.001, 1.0])
    # -179 deg after 180 deg is a 1 deg turn, not a 359 deg one (unwrapped).
    assert log.yaw_rad[1] - log.yaw_rad[0] == pytest.approx(0.0174533, rel=1e-5)
    assert log.pressure_bar is not None and log.n_thrusters == 8


@pytest.mark.parametrize(
    "lines, message",
    [
        ([HEADER, ROW.format(t=0.0), ROW.format(t=0.0)], r"column 't_s', row 2: 0.0 is not after"),
        ([HEADER, ROW.format(t=0.0), ROW.format(t=0.01).replace("2.0", "abc", 1)], r"column 'x_m', row 2: 'abc' is not a number"),
        ([HEADER.replace(",valve_3", ",valve_9"), ROW.format(t=0.0), ROW.format(t=0.01)], r"missing column 'valve_3'"),
        ([HEADER.replace("yaw_rad", "heading"), ROW.format(t=0.0), ROW.format(t=0.01)], r"missing column 'yaw_rad' or 'yaw_deg'"),
        ([HEADER + ",temp", ROW.format(t=0.0) + ",1", ROW.format(t=0.01) + ",1"], r"unknown column 'temp'"),
        ([HEADER, ROW.format(t=0.0), ROW.format(t=0.01).replace(",1,", ",1.5,", 1)], r"column 'valve_2', row 2: 1.5 is outside \[0, 1\]"),
        ([HEADER, ROW.format(t=0.0)], r"1 rows; a log needs at least 2"),
    ],
)
def test_bad_logs_say_what_and_where(tmp_path, lines, message):
    p = _write(tmp_path, lines)
    with pytest.raises(LogError, match=message) as info:
        read_log(p)
    assert str(p) in str(info.value)


def test_cli_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    p = _write(tmp_path, [HEADER, ROW.format(t=0.0), ROW.format(t=0.0)])
    assert main(["fit", str(p)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "t_s" in err
    assert main(["fit", str(p), "--fit", "mass,wingspan"]) == 2
    assert "wingspan" in capsys.readouterr().err
