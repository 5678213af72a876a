"""When the daemon tells systemd what (sd_notify), decided after each cycle.

:class:`Supervisor` is pure: after each cycle it says which messages are due;
:mod:`rigd.service.sdnotify` sends them.

- ``READY=1`` once: the port is open, valid frames arrived, and the state
  machine is still disarmed.
- ``STATUS=…`` when the state or the reason to wait changes, and once a second:
  ``RUN 90.0° u=0.11``, ``FAULT axis_tilt 14.2°``, ``WAIT irregular_motion: …``.
- ``WATCHDOG=1`` at half the ``WatchdogSec=`` interval, from the control path,
  and only while the cycles are on time and the frames fresh: a stalled loop or
  a dead link stops it, and systemd kills the service. Never from a timer of its
  own.
- ``STOPPING=1`` when a stop is requested.
"""

from __future__ import annotations

import math

from rigd.core.cycle import CycleSnapshot
from rigd.core.safety import State
from rigd.units import NS

STATUS_EVERY_NS = NS


class Supervisor:
    def __init__(self, watchdog_ns: int | None, stale_ns: int, period_ns: int) -> None:
        self.watchdog_ns = watchdog_ns
        self.stale_ns = stale_ns
        self.period_ns = period_ns
        self.ready = False
        self.stopping = False
        self._next_watchdog_ns = 0
        self._next_status_ns = 0
        self._state: State | None = None
        self._waiting = ""  # the code of the reason to wait last shown

    def after_cycle(
        self, snap: CycleSnapshot, now_ns: int, late_ns: int, stopping: bool
    ) -> list[str]:
        out: list[str] = []
        st = snap.state
        if not self.ready and snap.valid_frames > 0 and not st.armed:
            self.ready = True
            out.append("READY=1")
        if stopping and not self.stopping:
            self.stopping = True
            out.append("STOPPING=1")
        waiting = "" if snap.waiting is None else snap.waiting.code
        if st is not self._state or waiting != self._waiting or now_ns >= self._next_status_ns:
            self._state, self._waiting = st, waiting
            self._next_status_ns = now_ns + STATUS_EVERY_NS
            out.append("STATUS=" + status_line(snap))
        if self.watchdog_ns is not None and now_ns >= self._next_watchdog_ns:
            # The snapshot's age is at its cycle's time, which is now_ns here.
            fresh = snap.has_frame and snap.frame_age_ns < self.stale_ns
            if fresh and late_ns <= self.period_ns and snap.late_streak == 0:
                self._next_watchdog_ns = now_ns + self.watchdog_ns // 2
                out.append("WATCHDOG=1")
        return out


def status_line(snap: CycleSnapshot) -> str:
    """The state in one line, for ``systemctl status``."""
    st = snap.state
    theta = snap.theta_rad
    angle = f"{math.degrees(theta):.1f}°" if math.isfinite(theta) else "—"
    if st is State.FAULT and snap.fault is not None:
        return f"FAULT {snap.fault.code.value} {angle}"
    if snap.waiting is not None:
        return f"{st.value} {snap.waiting.line()}"
    return f"{st.value} {angle} u={snap.u:.2f}"
