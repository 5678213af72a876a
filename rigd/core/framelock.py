"""The loop locked to the device's clock: a delay-locked loop on the frames' arrival.

The MCU's crystal and the host's clock are independent: 100 ppm apart, the phase
between the device's frames and fixed host deadlines walks through a whole period
every 10 000 periods, and the frame's age when a cycle uses it saw-tooths from
zero to a period. A second-order DLL (F. Adriaensen, "Using a DLL to filter
time", 2005; JACK2 filters sound-card interrupts with it) turns the jittery
arrival times into the device's period and the expected time of its next frame.

Each frame gives the error ``e = arrival − expected``; the expected time moves on
by ``b·e + period`` and the period by ``c·e``, with ``ω = 2π·B·T``, ``b = √2·ω``,
``c = ω²`` (critically damped, bandwidth B). The frame's sequence number (else its
MCU time) says how many periods it is after the last one, so a lost frame is
coasted over, not mistaken for a late one, and a frame a soft-timed device sampled
late is not mistaken for a repeat. Frames far off the prediction (a host stall, a burst)
do not move it; a run of them, or no frame for a while, unlocks it, and the loop
falls back to the nominal rate until it locks again.

Pure: the cycle feeds it each valid orientation frame's arrival and MCU time,
and replay, which feeds the same, re-computes it exactly.
"""

from __future__ import annotations

import math
from collections import deque
from typing import NamedTuple

from rigd.core.protocol import US_WRAP, us_elapsed
from rigd.core.records import LockStats
from rigd.units import NS

MAX_COAST_PERIODS = 50  # the longest gap in the frames coasted over, not restarted on
LOCK_AFTER = 50  # frames within the tolerance before the lock is trusted
UNLOCK_AFTER = 20  # consecutive frames off the prediction that unlock it
MARGIN_WINDOW = 400  # residuals the margin is taken from (2 s at 200 Hz)
ANCHOR_AFTER = 300  # frames into the lock when the rate's anchor is taken
PPM_AFTER = 200  # periods after the lock before its rate is reported from the anchor
MAX_LATE_US = 500_000  # the latest a frame is sampled after its schedule (a long pause)


class LockView(NamedTuple):
    """What the loop schedules by, and what the log and ``rigd ctl`` show."""

    locked: bool
    next_ns: int  # the next frame's expected arrival (0 before any frame)
    next_seq: int | None  # its sequence number (None: the frames carry none)
    period_ns: float  # the device's frame period on the host's clock
    margin_ns: int  # how long after the expected arrival the deadline is
    ppm: float  # the device's clock against the host's: + runs fast
    coasted: int  # lost frames coasted over, in all


class FrameLock:
    def __init__(
        self,
        period_ns: int,
        bandwidth_hz: float = 0.5,
        min_margin_ns: int = 200_000,
    ) -> None:
        self.nominal_ns = period_ns
        omega = 2 * math.pi * bandwidth_hz * period_ns / NS
        self._b, self._c = math.sqrt(2) * omega, omega * omega
        self.min_margin_ns = min_margin_ns
        self._next: float | None = None  # expected arrival of the next frame, ns
        self._period = float(period_ns)
        # The clock's rate as reported (ppm) is the device's periods over the filtered
        # host time since the lock was trusted: the loop's own period estimate moves
        # by tens of ppm with 100 µs of jitter, harmless over a period, noisy as a number.
        self._periods = 0  # device periods since the last restart
        self._anchor: tuple[float, int] | None = None  # (expected arrival, periods) at lock
        # The MCU time the last frame was due at: its schedule, not its timestamp. A
        # soft-timed loop samples late, by up to a collector's pause, and never early;
        # counted from the last timestamp, a late frame then an on-time one looked
        # like a repeat (0 periods) and restarted the lock: 213 times in 10 minutes
        # of a 200 Hz device sampled late by |N(0, 0.8 ms)| with a 5 ms pause every
        # 2 s, locked 90 % of the time. The schedule is the timestamps' lower envelope.
        self._due_us = 0.0
        self._last_seq: int | None = None
        self._good = 0  # consecutive frames within the tolerance
        self._off = 0  # consecutive frames off the prediction
        self._residuals: deque[float] = deque(maxlen=MARGIN_WINDOW)
        self._margin_ns = max(min_margin_ns, period_ns // 10)
        self.coasted = 0

    @property
    def locked(self) -> bool:
        return self._next is not None and self._good >= LOCK_AFTER

    def feed(self, arrival_ns: int, t_us: int, seq: int | None = None) -> None:
        """One valid orientation frame: its arrival on the host, its MCU time, and
        its sequence number (the device's per-type counter; None: count by time)."""
        if self._next is None:
            self._restart(arrival_ns, t_us, seq)
            return
        periods = self._periods_since(t_us, seq)
        if periods < 1 or periods > MAX_COAST_PERIODS:  # a repeat, or a gap too long
            self._restart(arrival_ns, t_us, seq)
            return
        self._last_seq = seq
        self._next += (periods - 1) * self._period  # coast over the lost ones
        self.coasted += periods - 1
        self._periods += periods
        err = arrival_ns - self._next
        if abs(err) > self._period / 2:
            self._off += 1
            self._next += self._period  # keep the prediction: a stall or a burst
            if self._off >= UNLOCK_AFTER:
                self._restart(arrival_ns, t_us)
            return
        self._off = 0
        self._good += 1
        self._next += self._b * err + self._period
        self._period += self._c * err
        if self._good == ANCHOR_AFTER:  # the loop has settled (5 time constants)
            self._anchor = (self._next, self._periods)
        self._note_residual(err)

    def _periods_since(self, t_us: int, seq: int | None) -> int:
        """How many of the device's periods the frame is after the last: by its
        sequence number where there is one, else by its time; the schedule (the MCU
        time the frame was due at) moves on by as many. 0 or too many: restart."""
        nominal_us = self.nominal_ns / 1000
        if seq is None or self._last_seq is None:
            periods = round(us_elapsed(t_us, self._due_us) / nominal_us)
        else:
            periods = (seq - self._last_seq) % 256
        self._due_us = (self._due_us + periods * nominal_us) % US_WRAP
        late_us = us_elapsed(t_us + US_WRAP // 2, self._due_us) - US_WRAP // 2
        if abs(late_us) > MAX_LATE_US:  # not this run's device (a reboot, garbage)
            return 0
        if late_us < 0:  # sooner than the schedule: the schedule was late-biased
            self._due_us = float(t_us)
        return periods

    def _restart(self, arrival_ns: int, t_us: int, seq: int | None = None) -> None:
        self._next = arrival_ns + self._period
        self._due_us = float(t_us)
        self._last_seq = seq
        self._good = self._off = self._periods = 0
        self._anchor = None
        self._residuals.clear()

    def _note_residual(self, err_ns: float) -> None:
        """The margin covers the late side of the arrivals: their 99th percentile
        over the last window, looked at once a window (sorting costs ~0.1 ms)."""
        res = self._residuals
        res.append(err_ns)
        if len(res) == res.maxlen and self._good % MARGIN_WINDOW == 0:
            late = sorted(res)[int(0.99 * len(res))]
            cap = int(self._period / 2)
            self._margin_ns = max(self.min_margin_ns, min(cap, int(late)))

    def expire(self, now_ns: int) -> None:
        """No frame for a while (the loop asks): the lock is lost; it relocks on
        the frames' return."""
        if self._next is not None and now_ns - self._next > 10 * self._period:
            self._next = None
            self._good = 0

    def _ppm(self) -> float:
        """The device's clock against the host's, + when it runs fast."""
        anchor, nxt = self._anchor, self._next
        if anchor is None or nxt is None or self._periods - anchor[1] < PPM_AFTER:
            return (self.nominal_ns / self._period - 1.0) * 1e6
        device_ns = (self._periods - anchor[1]) * self.nominal_ns
        return (device_ns / (nxt - anchor[0]) - 1.0) * 1e6

    def stats(self) -> LockStats:
        v = self.view()
        return {
            "locked": v.locked,
            "ppm": round(v.ppm, 2),
            "period_us": round(v.period_ns / 1000, 4),
            "margin_us": round(v.margin_ns / 1000, 1),
            "coasted": v.coasted,
        }

    def view(self) -> LockView:
        nxt = self._next
        return LockView(
            locked=self.locked,
            next_ns=0 if nxt is None else round(nxt),
            next_seq=None if self._last_seq is None else (self._last_seq + 1) % 256,
            period_ns=self._period,
            margin_ns=self._margin_ns,
            ppm=self._ppm(),
            coasted=self.coasted,
        )
