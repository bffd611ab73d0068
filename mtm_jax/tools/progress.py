"""Progress of long work, one rule for every command.

On a terminal (stderr is a TTY) a tqdm bar; otherwise (a redirected log, CI) plain lines,
one every ``every_s`` seconds and one when the phase ends, so that logs stay readable::

    lasa_generalization: 128/21000 queries (1%), 12 s, the first part included compiling (no estimate yet)
    lasa_generalization: 8400/21000 queries (40%), 22 s, about 18 s left
    lasa_generalization: 21000/21000 queries in 40.1 s

The time left is estimated from the work done after the first :meth:`Progress.update`
(the first chunk of a sweep includes its compilation) and leaves out the units that were
only skipped (:meth:`Progress.skip`: finished chunks reused).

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
        self._timed = 0
        self._first: tuple[float, int] | None = None  # (time, units) at the first work done
        self.t0 = time.perf_counter()
        self._last = self.t0
        self._bar = None
        if self.mode == "bar":
            from tqdm.auto import tqdm

            self._bar = tqdm(total=self.total, desc=desc, unit=unit, file=self.stream,
                             postfix="compiling")

    def update(self, n: int = 1) -> None:
        """``n`` units done by work: the time left is estimated from these, after the first
        (which includes compiling: a first chunk can take 1000x the others)."""
        self._timed += n
        if self._first is None:
            self._first = (time.perf_counter(), self._timed)
            if self._bar is not None:
                self._bar.set_postfix_str("")
        self._advance(n)

    def skip(self, n: int = 1) -> None:
        """``n`` units done without work (e.g. finished chunks reused): not in the rate."""
        self._advance(n)

    def _advance(self, n: int) -> None:
        self.n += n
        if self._bar is not None:
            self._bar.update(n)
            return
        now = time.perf_counter()
        if self.mode == "lines" and now - self._last >= self.every_s and self.n < self.total:
            self._last = now
            pct = 100.0 * self.n / self.total if self.total else 100.0
            self._line(f"{self.n}/{self.total} {self.units} ({pct:.0f}%), "
                       f"{now - self.t0:.0f} s, {self._left(now)}")

    def _left(self, now: float) -> str:
        """The time left, from the rate since the first unit of work was done."""
        if self._first is None:
            return "compiling (no estimate yet)"
        t_first, n_first = self._first
        if self._timed <= n_first or now <= t_first:
            return "the first part included compiling (no estimate yet)"
        rate = (self._timed - n_first) / (now - t_first)
        return f"about {(self.total - self.n) / rate:.0f} s left"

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
