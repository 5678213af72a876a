"""The fixed-rate loop locked to the device's clock (``loop.mode = "locked"``).

One cycle per frame period of the device, in a slot around the frame's expected
arrival, from the delay-locked loop the cycle keeps on the frames
(:mod:`rigd.core.framelock`): the slot opens half a period before the next
frame is expected and closes a margin after (the margin covers the late side of
the arrivals: their 99th percentile, at least ``loop.lock_margin_us``). The
cycle runs the moment an orientation frame is in within the slot, or at the
slot's end, its deadline, without one. A deadline stays a deadline: a lost
frame is coasted, and the cycle runs anyway.

So the loop's rate is the device's, whatever its crystal (no phase walking
through the period, no saw-tooth in the frames' age), a frame is answered as
soon as it is in, and the jitter of its arrival moves a cycle within its slot
only. Until the lock is trusted, and once the frames stop, the loop runs at the
nominal period as the fixed-rate one does, and the stale monitor faults as
there.
"""

from __future__ import annotations

from rigd.core.runner import Runner
from rigd.runtime.hostclock import MonotonicClock
from rigd.runtime.link import SerialLink
from rigd.runtime.loops import Cycler, LoopEnd
from rigd.runtime.pacing import Pacer
from rigd.runtime.timing import CycleObserver


class _Slots:
    """Where the next cycle may run: from ``open_ns`` (a frame in runs it) to
    ``deadline_ns`` (it runs regardless)."""

    def __init__(self, runner: Runner, first_deadline_ns: int) -> None:
        self.runner = runner
        self.period_ns = runner.period_ns
        self.open_ns = self.deadline_ns = first_deadline_ns

    def plan(self, now_ns: int) -> None:
        """The slot after a cycle that ran at ``now_ns``."""
        lock = self.runner.cycle.snapshot.lock
        if not lock.locked:  # the nominal grid, as the fixed-rate loop
            nxt = self.deadline_ns + self.period_ns
            if now_ns >= nxt:  # overran past the next slot: skip to the next future one
                nxt += ((now_ns - nxt) // self.period_ns + 1) * self.period_ns
            self.open_ns = self.deadline_ns = nxt
            return
        period = lock.period_ns
        expected = float(lock.next_ns)  # the next frame not yet used, if it came in time
        while expected + lock.margin_ns <= now_ns:  # lost or late: the one after
            expected += period
        self.open_ns = round(expected - period / 2)
        self.deadline_ns = round(expected) + lock.margin_ns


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
            slots.plan(now)
            if runner.finished:
                end.stop()
            else:
                pacer.call_at(clock.origin_ns + slots.deadline_ns, on_timer)
        except Exception as exc:
            end.stop(exc)

    def on_timer() -> None:
        if clock.now_ns() >= slots.deadline_ns:
            run(by_frame=False)
        elif link.frames_ready:  # the slot opened on a frame that came early
            run(by_frame=True)
        else:
            pacer.call_at(clock.origin_ns + slots.deadline_ns, on_timer)

    def frame_ready() -> None:
        if end.done:
            return
        if clock.now_ns() >= slots.open_ns:
            run(by_frame=True)
        else:  # early (a burst): its slot opens soon
            pacer.call_at(clock.origin_ns + slots.open_ns, on_timer)

    if runner.finished:
        return
    link.on_ready = frame_ready
    pacer.call_at(clock.origin_ns + slots.deadline_ns, on_timer)
    await end.wait()
