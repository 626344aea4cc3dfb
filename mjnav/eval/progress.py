"""Progress lines for long evaluations (eval, paper, transfer, bench): done of total, elapsed, ETA.

The first unit of work carries XLA's compilation, which can take longer than all the others together,
so it is timed apart: the ETA is the rate of the units *after* the first one times what is left, and
is not shown until a second unit has finished. Lines (not a redrawn bar) so that they read the same
in a terminal, a log file and a CI job.
"""

from __future__ import annotations

import time
from collections.abc import Callable

Emit = Callable[[str], None]


def _duration(s: float) -> str:
    if s < 90:
        return f"{s:.0f} s"
    if s < 5400:
        return f"{s / 60:.1f} min"
    return f"{s / 3600:.1f} h"


class Progress:
    """Report ``done`` of ``total`` units through ``emit`` (no-op when ``emit`` is None).

    Args:
      total: units of work (episodes, rows, timed runs), or with ``at_least`` the target count.
      unit: their name, for the line (``"episodes"``).
      label: what is running (``"eval swap x16"``).
      emit: where lines go (``print``), or None for silence (the library default).
      every_s: at most one line per this many seconds, besides the first and the last unit.
      clock: seconds (tests pass a fake one).
      at_least: ``total`` is a target to reach, not a fixed amount: the work comes in chunks, so
        more than ``total`` units may be collected. The line then says what was collected and what
        the target is (``260 agent-episodes collected, target at least 200``), never ``260/200``.
    """

    def __init__(
        self,
        total: int,
        unit: str,
        label: str,
        emit: Emit | None,
        every_s: float = 5.0,
        clock: Callable[[], float] = time.perf_counter,
        at_least: bool = False,
    ) -> None:
        self.total, self.unit, self.label, self.emit = int(total), unit, label, emit
        self.at_least = at_least
        self.every_s, self.clock = every_s, clock
        self.t0 = clock()
        self.first: tuple[float, int] | None = None  # (time, done) when the first unit finished
        self.last_emit = -float("inf")

    def eta(self, done: int) -> float | None:
        """Seconds left at the rate of the units after the first; None until it is known."""
        if self.first is None or done <= self.first[1]:
            return None
        t1, d1 = self.first
        rate = (done - d1) / max(self.clock() - t1, 1e-9)
        return max(self.total - done, 0) / rate

    def update(self, done: int, note: str = "", final: bool = False) -> str | None:
        """Record that ``done`` units are finished (``final``: the work stopped, done or not);
        returns the line emitted, if any."""
        now = self.clock()
        first = self.first is None
        if first:
            self.first = (now, done)
        last = final or done >= self.total
        if not (first or last or now - self.last_emit >= self.every_s):
            return None
        elapsed = now - self.t0
        count = (
            f"{done} {self.unit} collected, target at least {self.total}"
            if self.at_least
            else f"{done}/{self.total} {self.unit}"
        )
        parts = [f"{self.label}: {count}", f"{_duration(elapsed)}"]
        if first:
            parts[-1] += " (compile included)"
        eta = self.eta(done)
        if not last and eta is not None:
            parts.append(f"ETA {_duration(eta)}")
        if note:
            parts.append(note)
        line = ", ".join(parts)
        self.last_emit = now
        if self.emit is not None:
            self.emit(line)
        return line


__all__ = ["Emit", "Progress"]
