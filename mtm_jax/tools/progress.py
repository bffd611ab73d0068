"""Progress of long work, one rule for every command.

On a terminal (stderr is a TTY) a tqdm bar; otherwise (a redirected log, CI) plain lines,
one every ``every_s`` seconds and one when the phase ends, so that logs stay readable::

    lasa_generalization: 8400/21000 queries (40%), 16 s, about 24 s left
    lasa_generalization: 21000/21000 queries in 40.1 s

Each phase of a command (solving, writing outputs and figures) has its own
:class:`Progress`. ``mode`` selects: ``"auto"`` (the rule above), ``"bar"``, ``"lines"``
or ``"off"``; the boolean ``True``/``False`` mean ``"bar"``/``"off"``.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Interrupted(KeyboardInterrupt):
    """Ctrl-C, with what was kept: ``message`` tells the user what a rerun will do."""

    def __init__(self, message: str):
        super().__init__(message)
        self.message = message


def resolve_mode(mode, stream: TextIO | None = None) -> str:
    """``"bar"``, ``"lines"`` or ``"off"`` from a mode, a bool or None (= auto)."""
    if mode is None or mode == "auto":
        stream = sys.stderr if stream is None else stream
        return "bar" if getattr(stream, "isatty", lambda: False)() else "lines"
    if mode is True:
        return "bar"
    if mode is False:
        return "off"
    if mode not in ("bar", "lines", "off"):
        raise ValueError(f"progress: expected 'auto', 'bar', 'lines', 'off' or a bool, got {mode!r}")
    return mode


class Progress:
    """Progress of one phase.

    Args:
        total: units of work in the phase.
        desc: the label (e.g. the sweep's name, ``"figures"``).
        unit: the unit's name (``"query"``; plural by adding ``s`` or as given in ``units``).
        mode: see the module docstring.
        every_s: seconds between plain lines.
        stream: where to write (default stderr).
    """

    def __init__(self, total: int, desc: str, unit: str, *, mode=None, every_s: float = 10.0,
                 stream: TextIO | None = None, units: str | None = None):
        self.stream = sys.stderr if stream is None else stream
        self.mode = resolve_mode(mode, self.stream)
        self.total, self.desc, self.every_s = int(total), desc, every_s
        self.units = units or (unit[:-1] + "ies" if unit.endswith("y") else unit + "s")
        self.n = 0
        self.t0 = time.perf_counter()
        self._last = self.t0
        self._bar = None
        if self.mode == "bar":
            from tqdm.auto import tqdm

            self._bar = tqdm(total=self.total, desc=desc, unit=unit, file=self.stream)

    def update(self, n: int = 1) -> None:
        self.n += n
        if self._bar is not None:
            self._bar.update(n)
            return
        now = time.perf_counter()
        if self.mode == "lines" and now - self._last >= self.every_s and self.n < self.total:
            self._last = now
            elapsed = now - self.t0
            left = elapsed * (self.total - self.n) / self.n if self.n else float("nan")
            pct = 100.0 * self.n / self.total if self.total else 100.0
            self._line(f"{self.n}/{self.total} {self.units} ({pct:.0f}%), {elapsed:.0f} s, "
                       f"about {left:.0f} s left")

    def _line(self, text: str) -> None:
        print(f"{self.desc}: {text}", file=self.stream, flush=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        elif self.mode == "lines" and self.total:
            self._line(f"{self.n}/{self.total} {self.units} in "
                       f"{time.perf_counter() - self.t0:.1f} s")
        self.mode = "off"

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        elif exc[0] is None:
            self.close()
        self.mode = "off"


__all__ = ["Interrupted", "Progress", "resolve_mode"]
