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
    slots.plan(arrival_399 + 50_000, frames.seq)
    assert slots.frame_seq == 400 % 256
    deadline_400 = slots.deadline_ns
    now = deadline_400 + 3_400_000
    both = [(now, frames.pose_frame(0.0)), (now, frames.pose_frame(0.0))]
    runner.tick(now, now - deadline_400, both, link_up=True)
    slots.plan(now, frames.seq)
    # within 0.1 ms: the two late arrivals move the lock a little
    assert abs(slots.deadline_ns - (deadline_400 + period)) < 100_000, slots.deadline_ns - now
    assert not slots.wants(401 % 256)  # frame 401 has had its cycle: no second one
    assert slots.wants(402 % 256)  # and 402, if in first, runs it


def test_after_a_punctual_cycle_the_next_slot_is_the_next_frames() -> None:
    """The ordinary case: a cycle on frame 400 makes frame 401's slot, opening half
    a period before 401 is expected and closing the lock's margin after."""
    runner, frames, arrival_399 = locked_runner()
    slots = _Slots(runner, 0)
    slots.plan(arrival_399 + 50_000, frames.seq)
    arrival_400 = arrival_399 + runner.period_ns
    runner.tick(arrival_400 + 50_000, 0, [(arrival_400, frames.pose_frame(0.0))], link_up=True)
    slots.plan(arrival_400 + 50_000, frames.seq)
    lock = runner.cycle.snapshot.lock
    assert slots.frame_seq == 401 % 256
    assert abs(slots.deadline_ns - (arrival_400 + runner.period_ns + lock.margin_ns)) < 10_000
    assert abs(slots.open_ns - (arrival_400 + runner.period_ns // 2)) < 10_000


def test_a_frame_sampled_a_pause_late_is_answered_alone_and_the_next_keeps_its_slot() -> None:
    """A soft-timed device pauses (a garbage collection) and samples frame 400
    4.9 ms late: its slot's cycle runs at its deadline without it, frame 400 then
    comes with nearly the next one's MCU time, and 401, sampled 0.2 ms after it,
    on its schedule. Frame 400 is late (a cycle of its own, at once, and one
    only), not 401's slot's; 401 is that slot's, and in it. The slots tell frames
    apart by their sequence numbers: what a frame is does not depend on when the
    device sampled it."""
    runner, frames, arrival_399 = locked_runner()
    slots = _Slots(runner, 0)
    slots.plan(arrival_399 + 50_000, frames.seq)
    deadline_400 = slots.deadline_ns
    runner.tick(deadline_400, 0, [], link_up=True)  # no frame 400 by its deadline
    slots.plan(deadline_400, frames.seq)
    assert slots.frame_seq == 401 % 256
    slot_401 = (slots.open_ns, slots.deadline_ns)

    late = frames.pose_frame(0.0, advance_us=5000 + 4900)
    assert not slots.wants(frames.seq) and slots.late(frames.seq)
    arrival_400 = arrival_399 + runner.period_ns + 4_900_000
    runner.tick(arrival_400, 0, [(arrival_400, late)], link_up=True)
    slots.consumed_seq = frames.seq  # the late cycle's (locked.py, run_late): no new plan
    assert not slots.late(frames.seq)  # and no second cycle for it

    frames.pose_frame(0.0, advance_us=200)  # 401
    assert slots.wants(frames.seq)
    assert slot_401[0] <= arrival_400 + 200_000 < slot_401[1]  # in its slot: it runs at once


def test_until_the_lock_is_trusted_the_loop_is_frame_synchronised() -> None:
    """Before the lock has its 50 frames, a frame runs its cycle the moment it is in
    (the slot is open from the last cycle on), with the frame loop's watchdog 1.5
    periods after; a cycle without a new frame keeps the nominal grid. On the
    nominal grid from the start, the first 0.3 s of a run's frames waited up to a
    period each."""
    runner, frames = Runner(RigConfig(), MemorySink()), Driver()
    period = runner.period_ns
    slots = _Slots(runner, START_NS)
    arrival = START_NS + 1_234_000
    runner.tick(arrival + 50_000, 0, [(arrival, frames.pose_frame(0.0))], link_up=True)
    slots.plan(arrival + 50_000, frames.seq)
    assert not runner.cycle.snapshot.lock.locked
    assert slots.wants(frames.seq + 1) and slots.open_ns == arrival + 50_000
    assert slots.deadline_ns == arrival + 50_000 + period * 3 // 2
    watchdog = slots.deadline_ns
    runner.tick(watchdog, 0, [], link_up=True)  # no frame by then: the watchdog's cycle
    slots.plan(watchdog, frames.seq)
    assert slots.deadline_ns == watchdog + period and slots.open_ns == watchdog


def test_a_clock_too_irregular_to_lock_is_said_once_and_so_is_the_lock_after_it() -> None:
    """Frames for 10 s without a trusted lock: the loop says so once (it runs
    frame-synchronised); frames that stop are not that (the stale monitor's); a
    lock after the warning is said too; an ordinary start's lock is not."""
    from rigd.core.framelock import LockView
    from rigd.runtime.locked import LockWatch

    def view(locked: bool) -> LockView:
        return LockView(
            locked=locked,
            next_ns=0,
            next_seq=None,
            period_ns=5e6,
            margin_ns=200_000,
            ppm=0.0,
            coasted=0,
        )

    period = 5_000_000
    start = LockWatch()
    said = [start.note(k * period, view(k >= 60), True) for k in range(200)]
    assert said == [None] * 200  # locked within 0.3 s, as a start does

    watch = LockWatch()
    said = [watch.note(k * period, view(False), True) for k in range(2001)]
    assert said.count("unlocked") == 1 and said[2000] == "unlocked"  # at 10 s
    assert watch.note(2001 * period, view(True), True) == "locked"
    assert watch.note(2002 * period, view(True), True) is None

    stopped = LockWatch()
    stopped.note(0, view(False), True)
    assert all(stopped.note(k * period, view(False), False) is None for k in range(1, 4000))


def test_a_device_faster_than_the_loop_is_flown_on_the_loops_own_grid() -> None:
    """A 500 Hz device under a 200 Hz loop is never locked (the lock counts the
    loop's periods). Frame-synchronised, its cycles came at its own 500 Hz: a run
    of `--duration 44` ended after 17.6 s, the staircase at its third plateau.
    Once the frames are seen to come 2.5× as often, the loop keeps its nominal
    grid: no frame opens a slot before its deadline."""
    runner, frames = Runner(RigConfig(), MemorySink()), Driver()
    period = runner.period_ns
    slots = _Slots(runner, START_NS)
    now = START_NS
    for _ in range(40):  # frame-synchronised: a cycle on each 2 ms frame as it comes
        now += 2_000_000
        runner.tick(now, 0, [(now, frames.pose_frame(0.0, advance_us=2000))], link_up=True)
        slots.plan(now, frames.seq)
    assert not runner.cycle.snapshot.lock.locked
    assert not slots.at_loop_rate and abs(slots.frame_interval_ns - 2_000_000) < 300_000
    assert slots.open_ns == slots.deadline_ns  # a slot on the grid, not open now
    grid = slots.deadline_ns
    chunk = [(grid, frames.pose_frame(0.0, advance_us=2000)) for _ in range(2)]
    runner.tick(grid, 0, chunk, link_up=True)
    slots.plan(grid, frames.seq)
    assert slots.open_ns == slots.deadline_ns == grid + period
