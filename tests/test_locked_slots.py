"""Where the locked loop puts its next cycle (rigd/runtime/locked.py, ``_Slots``),
driven by a real Runner fed exact frames: no port, no timer, no real time."""

from __future__ import annotations

from cyclekit import Driver
from rigd.config import RigConfig
from rigd.core.runner import Runner
from rigd.core.sink import MemorySink
from rigd.runtime.locked import _Slots

START_NS = 1_000_000_000
TRANSFER_NS = 100_000  # each frame reaches the host this long after its MCU instant


def locked_runner() -> tuple[Runner, Driver, int]:
    """A Runner whose lock has 399 frames, each answered 50 µs after it came:
    (the runner, the frames' maker, frame 399's arrival)."""
    runner, frames = Runner(RigConfig(), MemorySink()), Driver()
    arrival = 0
    for k in range(1, 400):
        arrival = START_NS + k * runner.period_ns + TRANSFER_NS
        runner.tick(arrival + 50_000, 0, [(arrival, frames.pose_frame(0.0))], link_up=True)
    assert runner.cycle.snapshot.lock.locked
    return runner, frames, arrival


def test_a_slot_whose_frame_a_late_cycle_took_still_gets_its_cycle_at_its_deadline() -> None:
    """The host wakes 3.4 ms after frame 400's deadline (a busy PC; less than a
    period, so no deadline is counted missed) and finds frames 400 and 401 in: the
    cycle takes both. Frame 401's slot still has its cycle at its own deadline, a
    period after 400's, as a lost frame's does; it used to wait for frame 402, so
    each such wake-up cost the beam a command, counted nowhere (the reference
    firmware's hold beside two busy processes: 13 in 10 s)."""
    runner, frames, arrival_399 = locked_runner()
    period = runner.period_ns
    slots = _Slots(runner, 0)
    slots.plan(arrival_399 + 50_000, frames.t_us)
    assert slots.frame_us == 400 * 5000
    deadline_400 = slots.deadline_ns
    now = deadline_400 + 3_400_000
    both = [(now, frames.pose_frame(0.0)), (now, frames.pose_frame(0.0))]
    runner.tick(now, now - deadline_400, both, link_up=True)
    slots.plan(now, frames.t_us)
    # within 0.1 ms: the two late arrivals move the lock a little
    assert abs(slots.deadline_ns - (deadline_400 + period)) < 100_000, slots.deadline_ns - now
    assert not slots.wants(401 * 5000)  # frame 401 has had its cycle: no second one
    assert slots.wants(402 * 5000)  # and 402, if in first, runs it


def test_after_a_punctual_cycle_the_next_slot_is_the_next_frames() -> None:
    """The ordinary case: a cycle on frame 400 makes frame 401's slot, opening half
    a period before 401 is expected and closing the lock's margin after."""
    runner, frames, arrival_399 = locked_runner()
    slots = _Slots(runner, 0)
    slots.plan(arrival_399 + 50_000, frames.t_us)
    arrival_400 = arrival_399 + runner.period_ns
    runner.tick(arrival_400 + 50_000, 0, [(arrival_400, frames.pose_frame(0.0))], link_up=True)
    slots.plan(arrival_400 + 50_000, frames.t_us)
    lock = runner.cycle.snapshot.lock
    assert slots.frame_us == 401 * 5000
    assert abs(slots.deadline_ns - (arrival_400 + runner.period_ns + lock.margin_ns)) < 10_000
    assert abs(slots.open_ns - (arrival_400 + runner.period_ns // 2)) < 10_000
