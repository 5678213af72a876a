"""The fixed-rate loop locked to the device's clock (``loop.mode = "locked"``).

One cycle per frame period of the device, in a slot around the frame's expected
arrival, from the delay-locked loop the cycle keeps on the frames
(:mod:`rigd.core.framelock`): the slot opens half a period before the next
frame is expected and closes a margin after (the margin covers the late side of
the arrivals: their 99th percentile, at least ``loop.lock_margin_us``). The
cycle runs the moment the slot's frame (by the MCU's timestamp, or a newer one)
is in within the slot, or at the slot's end, its deadline, without it. A
deadline stays a deadline: a lost frame is coasted, and the cycle runs anyway;
a late one (in after its slot's deadline, the device's lateness) is answered at
once by a cycle of its own, outside the slots, so that the next slot stays its
own frame's; and a slot whose frame a late cycle (the host's lateness) already
took still has its cycle at its deadline. One cycle per slot, whatever wakes
it, and one per late frame: the loop's rate is the device's.

So the loop's rate is the device's, whatever its crystal (no phase walking
through the period, no saw-tooth in the frames' age), a frame is answered as
soon as it is in, and the jitter of its arrival moves a cycle within its slot
only. Until the lock is trusted, and once the frames stop, the loop runs at the
nominal period as the fixed-rate one does, and the stale monitor faults as
there.
"""

from __future__ import annotations

from rigd.core.framelock import MAX_COAST_PERIODS
from rigd.core.runner import Runner
from rigd.runtime.hostclock import MonotonicClock
from rigd.runtime.link import SerialLink
from rigd.runtime.loops import Cycler, LoopEnd
from rigd.runtime.pacing import Pacer
from rigd.runtime.timing import CycleObserver

_U32 = 1 << 32


class _Slots:
    """Where the next cycle may run: from ``open_ns`` (its frame in runs it) to
    ``deadline_ns`` (it runs regardless). Its frame is the one the device sends at
    ``frame_us`` on its own clock, or a newer one: a frame that missed its own
    slot's deadline and comes in the next slot's is used by the next cycle, and
    does not run one early on a half-period-old frame."""

    def __init__(self, runner: Runner, first_deadline_ns: int) -> None:
        self.runner = runner
        self.period_ns = runner.period_ns
        self.open_ns = self.deadline_ns = first_deadline_ns
        self.frame_us: int | None = None  # None: any frame (not locked)
        self.consumed_us: int | None = None  # the newest frame a cycle has had

    def wants(self, t_us: int | None) -> bool:
        """Is a frame sent at ``t_us`` this slot's, or newer (half a period's slack)?"""
        return (
            self.frame_us is None
            or t_us is None
            or _at_or_after(t_us, self.frame_us, self.period_ns)
        )

    def late(self, t_us: int | None) -> bool:
        """Is a frame sent at ``t_us``, too old for this slot, still newer than any a
        cycle has had? Then its own slot's deadline passed without it (a late frame)."""
        return (
            t_us is not None
            and self.consumed_us is not None
            and t_us != self.consumed_us
            and _at_or_after(t_us, self.consumed_us, 0)
        )

    def plan(self, now_ns: int, consumed_us: int | None) -> None:
        """The slot after a cycle that ran at ``now_ns`` and was handed the frames
        up to the one sent at ``consumed_us`` (None: none yet)."""
        self.consumed_us = consumed_us
        lock = self.runner.cycle.snapshot.lock
        if not lock.locked:  # the nominal grid, as the fixed-rate loop
            self.frame_us = None
            nxt = self.deadline_ns + self.period_ns
            if now_ns >= nxt:  # overran past the next slot: skip to the next future one
                nxt += ((now_ns - nxt) // self.period_ns + 1) * self.period_ns
            self.open_ns = self.deadline_ns = nxt
            return
        period, step_us = lock.period_ns, self.period_ns // 1000
        expected = float(lock.next_ns)  # the next frame not yet used, if it came in time
        frame_us = lock.next_us
        if self._took_a_later_slots_frame(frame_us, step_us):
            # The host woke late and the cycle took the next slot's frame too: that
            # slot still has its cycle at its deadline, without a new frame, as a lost
            # frame's slot has. Else a late wake-up less than a period long costs a
            # command and is counted nowhere. A deadline stays a deadline.
            deadline_ns = round(expected - period) + lock.margin_ns
            if deadline_ns > now_ns:
                self.frame_us = frame_us  # a newer frame in first runs it
                self.open_ns = self.deadline_ns = deadline_ns
                return
        while expected + lock.margin_ns <= now_ns:  # lost or late: the one after
            expected += period
            frame_us += step_us
        # One cycle per slot: a frame already handed to a cycle that refused it (not a
        # rotation) is "not yet used" by the lock, and must not earn its slot a second.
        # A consumed time far ahead is no frame of this run's (a CRC that passed by
        # chance on garbage): the lock restarts on such, the slots do not chase it.
        if consumed_us is not None:
            ahead_us = (consumed_us - frame_us + step_us // 2) % _U32
            if ahead_us < MAX_COAST_PERIODS * step_us:
                skip = ahead_us // step_us + 1
                expected += skip * period
                frame_us += skip * step_us
        frame_us %= _U32
        self.frame_us = frame_us
        self.open_ns = round(expected - period / 2)
        self.deadline_ns = round(expected) + lock.margin_ns

    def _took_a_later_slots_frame(self, next_us: int, step_us: int) -> bool:
        """Did the cycle of this slot take a frame after the slot's own, so that the
        lock's next frame is two or more steps on? (Not after a lock restart.)"""
        if self.frame_us is None:
            return False
        steps = ((next_us - self.frame_us + step_us // 2) % _U32) // step_us
        return 2 <= steps < MAX_COAST_PERIODS


def _at_or_after(t_us: int, ref_us: int, period_ns: int) -> bool:
    """MCU time ``t_us`` is ``ref_us``'s frame or later (uint32 µs, which wrap; half a
    period's slack for the device's own jitter)."""
    return (t_us - ref_us + period_ns // 2000) % _U32 < _U32 // 2


async def locked(
    runner: Runner,
    link: SerialLink,
    clock: MonotonicClock,
    pacer: Pacer,
    observe: CycleObserver | None = None,
) -> None:
    """Cycles in the slots of the device's frames, until the runner is finished."""
    cycler = Cycler(runner, link, clock, observe)
    end = LoopEnd(pacer, link)
    slots = _Slots(runner, clock.now_ns() + runner.period_ns)

    def run(by_frame: bool) -> None:
        try:
            now = clock.now_ns()
            deadline = slots.deadline_ns
            # For the observer a frame's arrival is its deadline: lateness is the wake-up.
            cycler.run(link.last_arrival_ns if by_frame else deadline, now, max(0, now - deadline))
            slots.plan(now, link.newest_frame_us)  # every complete frame went to that cycle
            if runner.finished:
                end.stop()
            else:
                pacer.call_at(clock.origin_ns + slots.deadline_ns, on_timer)
        except Exception as exc:
            end.stop(exc)

    def run_late() -> None:
        """A late frame, answered at once: its slot's cycle ran at its deadline
        without it, and the next slot is for the next frame, which keeps its own
        cycle. (Left for the next slot, a late frame waited up to a period, or was
        passed over for the next one: against a soft-timed device over USB, the
        frame-synchronised loop's p99 frame age was 45 µs, the locked one's 4.3 ms.)"""
        try:
            now = clock.now_ns()
            slots.consumed_us = link.newest_frame_us
            cycler.run(link.last_arrival_ns, now, 0)
            if runner.finished:
                end.stop()
        except Exception as exc:
            end.stop(exc)

    def slot_frame_in() -> bool:
        return link.frames_ready > 0 and slots.wants(link.newest_frame_us)

    def on_timer() -> None:
        if clock.now_ns() >= slots.deadline_ns:
            run(by_frame=False)
        elif slot_frame_in():  # the slot opened on its frame, which came early
            run(by_frame=True)
        else:
            pacer.call_at(clock.origin_ns + slots.deadline_ns, on_timer)

    def frame_ready() -> None:
        if end.done:
            return
        if not slots.wants(link.newest_frame_us):
            if slots.late(link.newest_frame_us):
                run_late()
            return  # an old frame: the slot's cycle takes it, on its frame or deadline
        if clock.now_ns() >= slots.open_ns:
            run(by_frame=True)
        else:  # early (a burst): its slot opens soon
            pacer.call_at(clock.origin_ns + slots.open_ns, on_timer)

    if runner.finished:
        return
    link.on_ready = frame_ready
    pacer.call_at(clock.origin_ns + slots.deadline_ns, on_timer)
    await end.wait()
