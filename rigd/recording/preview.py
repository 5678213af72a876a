"""The decimated preview channel: the run at 50 Hz for viewers that choke on more.

Lichtblick warns about topics above 60 Hz and runs out of memory on long dense
files; a plot of a whole run needs 50 points a second, not 500. The writer feeds
every cycle record to :class:`Preview`, which closes a window each 20 ms of the
run's time and returns its record: the window's last cycle with the extremes of
its angle, throttle, frame age and lateness beside it. It runs in the writer,
off the control path, and holds one window.
"""

from __future__ import annotations

from typing import Any, cast

from rigd.core.records import CycleRecord, PreviewRecord

WINDOW_NS = 20_000_000  # 50 Hz: under the 60 Hz viewers warn about


def _extend(lo: float | None, hi: float | None, v: float | None) -> tuple[Any, Any]:
    if v is None or v != v:  # no angle this cycle (or NaN): the window keeps its own
        return lo, hi
    return (v if lo is None or v < lo else lo), (v if hi is None or v > hi else hi)


class Preview:
    def __init__(self) -> None:
        self._window = -1
        self._reset()

    def _reset(self) -> None:
        self._last: CycleRecord | None = None
        self._last_ns = 0
        self._n = 0
        self._theta: tuple[float | None, float | None] = (None, None)
        self._u: tuple[float | None, float | None] = (None, None)
        self._age_max = 0.0
        self._late_max = 0.0

    def add(self, t_ns: int, record: CycleRecord) -> tuple[int, PreviewRecord] | None:
        """Take one cycle; the previous window's ``(t_ns, record)`` when this cycle opens
        a new window, else None."""
        window = t_ns // WINDOW_NS
        done = self.flush() if window != self._window else None
        self._window, self._last, self._last_ns = window, record, t_ns
        self._n += 1
        # .get: the writer must never fail on a record, whatever a caller left out
        self._theta = _extend(*self._theta, record.get("theta"))
        self._u = _extend(*self._u, record.get("u"))
        self._age_max = max(self._age_max, record.get("frame_age") or 0.0)
        self._late_max = max(self._late_max, record.get("late") or 0.0)
        return done

    def flush(self) -> tuple[int, PreviewRecord] | None:
        """The open window's record (at the end of the run), and a fresh window."""
        if self._last is None:
            return None
        out = cast(PreviewRecord, dict(self._last))
        out["cycles"] = self._n
        out["theta_min"], out["theta_max"] = self._theta
        out["u_min"], out["u_max"] = cast(tuple[float, float], self._u)
        out["frame_age_max"], out["late_max"] = self._age_max, self._late_max
        done = (self._last_ns, out)
        self._reset()
        return done
