"""Words during every wait: the status line, on a terminal and in a log."""

from __future__ import annotations

import io

import pytest

from formation.progress import status_line


class Terminal(io.StringIO):
    def isatty(self):
        return True


def test_log_gets_one_line_at_the_start_and_one_at_the_end():
    log = io.StringIO()
    with status_line("compiling", file=log) as st:
        st.set("flying")
    lines = log.getvalue().splitlines()
    assert lines[0] == "compiling ..." and lines[1] == "flying ..."
    assert lines[2].startswith("flying: ") and lines[2].endswith(" s")
    assert st.elapsed is not None and st.stop() == st.elapsed  # stopping twice is harmless


def test_terminal_line_is_redrawn_and_ended():
    tty = Terminal()
    with status_line("compiling", file=tty):
        pass
    text = tty.getvalue()
    assert "\r| compiling ... 0 s" in text  # the spinner drew at least once
    assert text.rstrip().endswith("s") and "compiling: " in text


def test_failure_is_said_and_disabled_is_silent():
    log = io.StringIO()
    with pytest.raises(RuntimeError):
        with status_line("recording", file=log):
            raise RuntimeError("x")
    assert "recording: stopped after" in log.getvalue()
    quiet = io.StringIO()
    with status_line("x", file=quiet, enabled=False):
        pass
    assert quiet.getvalue() == ""
