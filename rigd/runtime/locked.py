"""The fixed-rate loop locked to the device's clock (``loop.mode = "locked"``).

One cycle per frame period of the device, in a slot around the frame's expected
arrival, from the delay-locked loop the cycle keeps on the frames
(:mod:`rigd.core.framelock`): the slot opens half a period before the next
frame is expected and closes a margin after (the margin covers the late side of
the arrivals: their 99th percentile, at least ``loop.lock_margin_us``). The
cycle runs the moment the slot's frame (by its sequence number, or a newer one)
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
only. Until the lock is trusted (and while a clock too irregular to lock keeps
it from being trusted) the loop is frame-synchronised, as the frame loop: a
cycle on each frame as it comes, the watchdog 1.5 periods after. Once the
frames stop, it runs at the nominal period as the fixed-rate one does, and the
stale monitor faults as there.
"""

from __future__ import annotations

import structlog

from rigd.core.framelock import MAX_COAST_PERIODS, LockView
from rigd.core.runner import Runner
from rigd.runtime.hostclock import MonotonicClock
from rigd.runtime.link import SerialLink
from rigd.runtime.loops import Cycler, LoopEnd
from rigd.runtime.pacing import Pacer
from rigd.runtime.timing import CycleObserver

_SEQ = 256  # the frames' sequence numbers wrap here
UNLOCKED_NOTICE_S = 10.0  # frames this long without a trusted lock: say so

log = structlog.get_logger("rigd")


class LockWatch:
    """Says when the device's clock is too irregular to lock: frames coming for
    :data:`UNLOCKED_NOTICE_S` without a trusted lock (the loop is then
    frame-synchronised), and when it locks after that. (What to say, from the
    cycles' times; the loop logs it.)"""

    def __init__(self) -> None:
        self._unlocked_since_ns: int | None = None
        self._said = False

    def note(self, now_ns: int, lock: LockView, fresh: bool) -> str | None:
        """What to log after a cycle at ``now_ns`` (``fresh``: it had a new frame)."""
        if lock.locked:
            self._unlocked_since_ns = None
            said, self._said = self._said, False
            return "locked" if said else None
        if fresh and self._unlocked_since_ns is None:
            self._unlocked_since_ns = now_ns
        since = self._unlocked_since_ns
        if not fresh or since is None or self._said or now_ns - since < UNLOCKED_NOTICE_S * 1e9:
            return None  # (frames that stopped are the stale monitor's)
        self._said = True
        return "unlocked"


class _Slots:
    """Where the next cycle may run: from ``open_ns`` (its frame in runs it) to
    ``deadline_ns`` (it runs regardless). Its frame is the one with sequence number
    ``frame_seq``, or a newer one: a frame that missed its own slot's deadline is
    answered at once by a cycle of its own (:meth:`late`), and does not run the
    next slot's cycle early on a half-period-old frame.

    Frames are told apart by their sequence numbers, not their MCU times: a
    soft-timed device samples late by up to its collector's pause, so a frame
    sampled a pause late carries nearly the next one's time, and what a frame is
    should not depend on when it was sampled."""

    def __init__(self, runner: Runner, first_deadline_ns: int) -> None:
        self.runner = runner
        self.period_ns = runner.period_ns
        self.open_ns = self.deadline_ns = first_deadline_ns
        self.frame_seq: int | None = None  # None: any frame (not locked)
        self.consumed_seq: int | None = None  # the newest frame a cycle has had
        # The device's frame interval (a running mean over the cycles that had new
        # frames, by how many), and the last such cycle's (time, frame)
        self.frame_interval_ns = float(self.period_ns)
        self._last_fresh: tuple[int, int] | None = None

    def wants(self, seq: int | None) -> bool:
        """Is frame ``seq`` this slot's, or newer?"""
        return self.frame_seq is None or seq is None or _at_or_after(seq, self.frame_seq)

    def late(self, seq: int | None) -> bool:
        """Is frame ``seq``, too old for this slot, still newer than any a cycle has
        had? Then its own slot's deadline passed without it (a late frame)."""
        return (
            seq is not None
            and self.consumed_seq is not None
            and seq != self.consumed_seq
            and _at_or_after(seq, self.consumed_seq)
        )

    def plan(self, now_ns: int, consumed_seq: int | None) -> bool:
        """The slot after a cycle that ran at ``now_ns`` and was handed the frames
        up to ``consumed_seq`` (None: none yet). Did that cycle have a new frame?"""
        fresh = consumed_seq is not None and consumed_seq != self.consumed_seq
        if fresh and consumed_seq is not None:  # (the second for the type checker)
            self._note_interval(now_ns, consumed_seq)
        self.consumed_seq = consumed_seq
        lock = self.runner.cycle.snapshot.lock
        if not lock.locked or lock.next_seq is None:
            self._unlocked(now_ns, fresh)
            return fresh
        period = lock.period_ns
        expected = float(lock.next_ns)  # the next frame not yet used, if it came in time
        frame_seq = lock.next_seq
        if self._took_a_later_slots_frame(frame_seq):
            # The host woke late and the cycle took the next slot's frame too: that
            # slot still has its cycle at its deadline, without a new frame, as a lost
            # frame's slot has. Else a late wake-up less than a period long costs a
            # command and is counted nowhere. A deadline stays a deadline.
            deadline_ns = round(expected - period) + lock.margin_ns
            if deadline_ns > now_ns:
                self.frame_seq = frame_seq  # a newer frame in first runs it
                self.open_ns = self.deadline_ns = deadline_ns
                return fresh
        while expected + lock.margin_ns <= now_ns:  # lost or late: the one after
            expected += period
            frame_seq += 1
        # One cycle per slot: a frame already handed to a cycle that refused it (not a
        # rotation) is "not yet used" by the lock, and must not earn its slot a second.
        # A consumed frame far ahead is no frame of this run's (a CRC that passed by
        # chance on garbage): the lock restarts on such, the slots do not chase it.
        if consumed_seq is not None:
            ahead = (consumed_seq - frame_seq) % _SEQ
            if ahead < MAX_COAST_PERIODS:
                expected += (ahead + 1) * period
                frame_seq += ahead + 1
        self.frame_seq = frame_seq % _SEQ
        self.open_ns = round(expected - period / 2)
        self.deadline_ns = round(expected) + lock.margin_ns
        return fresh

    def _note_interval(self, now_ns: int, seq: int) -> None:
        last, self._last_fresh = self._last_fresh, (now_ns, seq)
        if last is None:
            return
        frames = (seq - last[1]) % _SEQ
        if 0 < frames < MAX_COAST_PERIODS:
            interval = (now_ns - last[0]) / frames
            self.frame_interval_ns += 0.1 * (interval - self.frame_interval_ns)

    @property
    def at_loop_rate(self) -> bool:
        """Do the device's frames come at about the loop's rate (within 25 %)?"""
        return abs(self.frame_interval_ns / self.period_ns - 1.0) <= 0.25

    def _unlocked(self, now_ns: int, fresh: bool) -> None:
        """Until the lock is trusted, frame-synchronised, as the frame loop: any new
        frame runs its cycle at once, and the deadline is the frame loop's watchdog,
        1.5 periods after a cycle on a frame; without frames, the nominal grid. (On
        the nominal grid from the start, the first 0.3 s of frames waited up to a
        period each: against a realistic device, 60 frames of a minute's 12 000 at
        an age of 1.4-2.5 ms, the locked loop's p99 frame age 63 µs against the frame
        loop's 53.) A device whose frames come at another rate than the loop's (500
        Hz frames, a 200 Hz loop) is never locked, and frame-synchronised its cycles
        would come at its rate: it stays on the nominal grid."""
        self.frame_seq = None
        if fresh and self.at_loop_rate:
            self.open_ns = now_ns
            self.deadline_ns = now_ns + self.period_ns * 3 // 2
            return
        nxt = self.deadline_ns + self.period_ns
        if now_ns >= nxt:  # overran past the next slot: skip to the next future one
            nxt += ((now_ns - nxt) // self.period_ns + 1) * self.period_ns
        self.deadline_ns = nxt
        self.open_ns = now_ns if self.at_loop_rate else nxt

    def _took_a_later_slots_frame(self, next_seq: int) -> bool:
        """Did the cycle of this slot take a frame after the slot's own, so that the
        lock's next frame is two or more on? (Not after a lock restart.)"""
        if self.frame_seq is None:
            return False
        return 2 <= (next_seq - self.frame_seq) % _SEQ < MAX_COAST_PERIODS


def _say(what: str | None) -> None:
    if what == "unlocked":
        log.warning(
            "frame lock",
            state=f"no lock after {UNLOCKED_NOTICE_S:.0f} s of frames: the device's clock is "
            "too irregular (rigd device-check: frame jitter), or its frame rate is not "
            "loop.rate_hz",
            action="frame-synchronised where the frames come at the loop's rate, "
            "else on the loop's own grid",
        )
    elif what == "locked":
        log.info("frame lock", state="locked", action="running locked to the device's clock")


def _at_or_after(seq: int, ref_seq: int) -> bool:
    """Frame ``seq`` is frame ``ref_seq`` or a later one (the numbers wrap at 256)."""
    return (seq - ref_seq) % _SEQ < _SEQ // 2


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
    watch = LockWatch()

    def run(by_frame: bool) -> None:
        try:
            now = clock.now_ns()
            deadline = slots.deadline_ns
            # For the observer a frame's arrival is its deadline: lateness is the wake-up.
            cycler.run(link.last_arrival_ns if by_frame else deadline, now, max(0, now - deadline))
            fresh = slots.plan(now, link.newest_frame_seq)  # every complete frame went to it
            _say(watch.note(now, runner.cycle.snapshot.lock, fresh))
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
            slots.consumed_seq = link.newest_frame_seq
            cycler.run(link.last_arrival_ns, now, 0)
            if runner.finished:
                end.stop()
        except Exception as exc:
            end.stop(exc)

    def slot_frame_in() -> bool:
        return link.frames_ready > 0 and slots.wants(link.newest_frame_seq)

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
        if not slots.wants(link.newest_frame_seq):
            if slots.late(link.newest_frame_seq):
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
