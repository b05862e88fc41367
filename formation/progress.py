"""Words on stderr during every long wait (compiles, recordings, re-flown runs).

Promises:

* :func:`status_line` is a context manager that says what is being waited
  for. On a terminal it redraws ``label ... 12 s`` with a spinner twice a
  second until the block ends, then ``label: 14.2 s``; elsewhere (a pipe, a
  log file, a test) it writes ``label ...`` when the block starts and
  ``label: 14.2 s`` when it ends, one line each, so logs stay readable.
* :meth:`Status.set` changes the label while the block runs (e.g. from
  ``compiling`` to ``flying``).
* ``enabled=False`` makes it silent. Nothing here imports the rest of the
  package (any layer may use it).
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time
from typing import IO, Iterator

#: Redraw period of the spinner on a terminal, s.
REDRAW_S = 0.5
_FRAMES = "|/-\\"


class Status:
    """A label on stderr with the time since it was shown (see :func:`status_line`)."""

    def __init__(self, label: str, *, file: IO[str] | None = None, enabled: bool = True):
        self.label = label
        self.file = file if file is not None else sys.stderr
        self.enabled = enabled
        self.tty = bool(getattr(self.file, "isatty", lambda: False)())
        self.t0 = time.perf_counter()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        #: Seconds between start and stop (``None`` while running).
        self.elapsed: float | None = None

    def start(self) -> "Status":
        """Show the label and start the clock."""
        self.t0 = time.perf_counter()
        if not self.enabled:
            return self
        if self.tty:
            self._thread = threading.Thread(target=self._spin, daemon=True)
            self._thread.start()
        else:
            print(f"{self.label} ...", file=self.file, flush=True)
        return self

    def set(self, label: str) -> None:
        """Show a new label (the clock keeps running on a terminal; elsewhere a new line)."""
        with self._lock:
            if self.enabled and not self.tty and label != self.label:
                print(f"{label} ...", file=self.file, flush=True)
            self.label = label

    def _spin(self) -> None:
        k = 0
        while True:  # draw first, so even a short wait shows its line once
            with self._lock:
                line = f"\r{_FRAMES[k % len(_FRAMES)]} {self.label} ... {time.perf_counter() - self.t0:.0f} s"
                self.file.write(line + "\x1b[K")
                self.file.flush()
            k += 1
            if self._stop.wait(REDRAW_S):
                return

    def stop(self, ok: bool = True) -> float:
        """End the line (once; later calls do nothing); returns the seconds it was shown."""
        if self.elapsed is not None:
            return self.elapsed
        elapsed = self.elapsed = time.perf_counter() - self.t0
        if self._thread is not None:
            self._stop.set()
            self._thread.join()
            self.file.write("\r\x1b[K")
        if self.enabled:
            end = f"{elapsed:.1f} s" if ok else f"stopped after {elapsed:.1f} s"
            print(f"{self.label}: {end}", file=self.file, flush=True)
        return elapsed


@contextlib.contextmanager
def status_line(label: str, *, file: IO[str] | None = None, enabled: bool = True) -> Iterator[Status]:
    """Show ``label`` with the elapsed time while the block runs (module docstring)."""
    status = Status(label, file=file, enabled=enabled).start()
    ok = False
    try:
        yield status
        ok = True
    finally:
        status.stop(ok)
