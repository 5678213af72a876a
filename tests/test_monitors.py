"""Each fault monitor at its boundary, one tick (or one frame) either side.

A monitor that trips once the motor has been armed is a FAULT; before that, a
refusal (WAIT, the reason kept, nothing latched: docs/safety.md, "Pre-arm
checks"). The boundaries are the same either way."""

from __future__ import annotations

import math

import pytest

from cyclekit import ACROSS, AXIS, Driver
from rigd.config import RigConfig
from rigd.core.inputs import STOP_KILL, STOP_LAND
from rigd.core.orientation import rot
from rigd.core.protocol import STATUS_ARMED, STATUS_WATCHDOG
from rigd.core.safety import FaultCode, State


def cfg(**sections: dict[str, object]) -> RigConfig:
    return RigConfig.model_validate(sections)


def tripped(d: Driver) -> str | None:
    """The code of the fault that latched, or before the first arm the refusal's."""
    snap = d.cycle.snapshot
    if snap.fault is not None:
        return snap.fault.code.value
    return None if snap.refusal is None else snap.refusal.code


def assert_fault(d: Driver, code: FaultCode) -> None:
    """The monitor tripped: a FAULT if the motor had been armed, else a refusal;
    either way the command of that same cycle is disarmed."""
    snap = d.cycle.snapshot
    assert tripped(d) == code.value, (snap.fault, snap.refusal)
    assert d.state is (State.FAULT if snap.armed_once else State.WAIT), d.state
    last = d.commands[-1]
    assert last.throttle == 0 and not last.arm


def test_normal_start_reaches_run_without_faults() -> None:
    """Still at rest, ARM acknowledged, lifted past the lift angle: RUN."""
    d = Driver()
    d.to_run()
    assert d.cycle.snapshot.fault is None
    assert d.commands[-1].arm and d.commands[-1].throttle > 0


@pytest.mark.parametrize("extra_ns", [0, 1])
def test_stale_at_the_configured_age(extra_ns: int) -> None:
    """A frame exactly stale_ms old is fresh; one nanosecond older is stale."""
    d = Driver(cfg(safety={"stale_ms": 50.0}))
    d.tick(d.pose_frame(0.0), arrival_ns=d.t_ns + d.period_ns)
    arrival = d.t_ns
    d.tick(dt_ns=50_000_000 + extra_ns)
    assert d.t_ns - arrival == 50_000_000 + extra_ns
    if extra_ns:
        assert_fault(d, FaultCode.STALE)
    else:
        assert tripped(d) is None


def test_host_stall_is_not_counted_as_frame_age() -> None:
    """A cycle that starts late because the host stalled credits that time to the
    frames: a 250 ms stall alone does not read as stale frames."""
    d = Driver(cfg(safety={"stale_ms": 100.0}))
    d.tick(d.pose_frame(0.0))
    d.tick(dt_ns=250_000_000, late_ns=245_000_000)
    assert tripped(d) is None
    d.tick(dt_ns=101_000_000)
    assert_fault(d, FaultCode.STALE)


@pytest.mark.parametrize("n", [9, 10])
def test_invalid_streak_limit(n: int) -> None:
    """limit − 1 consecutive non-rotations are tolerated; the limit-th faults."""
    d = Driver(cfg(safety={"invalid_streak": 10}))
    d.tick(d.pose_frame(0.0))
    for _ in range(n):
        d.tick(d.raw_frame([8000, 0, 0, 0, 8000, 0, 0, 0, 8000]))
    assert d.cycle.snapshot.invalid_frames == n
    if n == 10:
        assert_fault(d, FaultCode.INVALID_FRAMES)
    else:
        assert tripped(d) is None


def test_a_valid_frame_resets_the_invalid_streak() -> None:
    """Isolated invalid frames never add up to a streak."""
    d = Driver(cfg(safety={"invalid_streak": 3}))
    for _ in range(20):
        d.tick(d.raw_frame([0] * 9))
        d.tick(d.pose_frame(0.0))
    assert tripped(d) is None
    assert d.cycle.snapshot.invalid_frames == 20


@pytest.mark.parametrize("repeats", [19, 20])
def test_frozen_clock(repeats: int) -> None:
    """frozen_frames − 1 frames repeating the MCU time pass; frozen_frames fault."""
    d = Driver(cfg(safety={"frozen_frames": 20}))
    d.tick(d.pose_frame(0.0))
    for _ in range(repeats):
        d.tick(d.pose_frame(0.0, advance_us=0))
    if repeats == 20:
        assert_fault(d, FaultCode.FROZEN)
    else:
        assert tripped(d) is None


@pytest.mark.parametrize("streak", [4, 5])
def test_missed_deadline_streak(streak: int) -> None:
    """late_streak − 1 overrun cycles pass; late_streak fault. Exactly one period
    late is not an overrun."""
    d = Driver(cfg(safety={"late_streak": 5}))
    p = d.period_ns
    d.tick(d.pose_frame(0.0), late_ns=p)
    assert d.cycle.snapshot.late_streak == 0
    for _ in range(streak):
        d.tick(d.pose_frame(0.0), late_ns=p + 1)
    if streak == 5:
        assert_fault(d, FaultCode.DEADLINES)
        assert d.cycle.snapshot.missed_deadlines == 5
    else:
        assert tripped(d) is None


@pytest.mark.parametrize("frames", [1, 2])
def test_tilt_debounce(frames: int) -> None:
    """One frame past the tilt tolerance is debounced (median of 3); the second
    faults, and the command in that same cycle is throttle 0 with ARM clear."""
    d = Driver(cfg(safety={"tilt_tol_deg": 8.0, "tilt_debounce_frames": 3}))
    d.to_run()
    d.hold(5)
    d.hold(frames, tip=math.radians(8.5))
    if frames == 2:
        assert_fault(d, FaultCode.AXIS_TILT)
        assert d.cycle.snapshot.fault is not None
        assert abs(d.cycle.snapshot.fault.values["tilt_deg"]) == pytest.approx(8.5, abs=0.05)
    else:
        assert d.state is State.RUN


def test_a_single_tilt_glitch_does_not_fault() -> None:
    """Isolated frames far past the tolerance, between good ones, are ignored."""
    d = Driver()
    d.to_run()
    for _ in range(20):
        d.hold(1, tip=math.radians(40))
        d.hold(2)
    assert d.state is State.RUN


def test_tilt_below_tolerance_never_faults() -> None:
    """A lean just inside the tolerance, held for long, is fine."""
    d = Driver(cfg(safety={"tilt_tol_deg": 8.0}))
    d.to_run()
    d.hold(200, tip=math.radians(7.9))
    assert d.state is State.RUN


@pytest.mark.parametrize(("theta_deg", "faults"), [(169.9, False), (170.1, True)])
def test_over_angle(theta_deg: float, faults: bool) -> None:
    """The beam past max_angle_deg faults; just inside it does not."""
    d = Driver(cfg(safety={"max_angle_deg": 170.0}))
    d.to_run()
    d.hold(1, theta=math.radians(theta_deg))
    if faults:
        assert_fault(d, FaultCode.OVER_ANGLE)
    else:
        assert d.state is State.RUN


@pytest.mark.parametrize("extra_ns", [0, 1])
def test_lift_timeout(extra_ns: int) -> None:
    """A beam that never lifts faults one tick after lift_timeout_s, not before."""
    d = Driver(cfg(calibration={"lift_timeout_s": 1.0}))
    while d.state is not State.ARMING:
        d.tick(d.pose_frame(0.0))
    d.tick(d.pose_frame(0.0), d.status(STATUS_ARMED))
    entered = d.t_ns
    while d.t_ns - entered < 1_000_000_000 - d.period_ns:
        d.tick(d.pose_frame(0.0), d.status(STATUS_ARMED))
    d.tick(
        d.pose_frame(0.0), d.status(STATUS_ARMED), dt_ns=entered + 1_000_000_000 + extra_ns - d.t_ns
    )
    if extra_ns:
        assert_fault(d, FaultCode.LIFT_TIMEOUT)
        assert max(c.throttle for c in d.commands) <= 0.35 * 10000
    else:
        assert d.state is State.LIFT


def test_axis_not_horizontal_faults_at_calibration() -> None:
    """A stand on a 12° slope faults as soon as M2 is taken, while the lift
    throttle is still below its cap."""
    d = Driver()
    d.axis = rot(ACROSS, math.radians(12)) @ AXIS
    while d.state is not State.ARMING:
        d.tick(d.pose_frame(0.0))
    d.tick(d.pose_frame(0.0), d.status(STATUS_ARMED))
    theta = 0.0
    while d.state is State.LIFT:
        theta += 0.004
        d.tick(d.pose_frame(theta), d.status(STATUS_ARMED))
    assert_fault(d, FaultCode.AXIS_NOT_HORIZONTAL)
    assert d.cycle.snapshot.fault is not None
    assert d.cycle.snapshot.fault.values["axis_tilt_deg"] == pytest.approx(12.0, abs=0.1)
    assert max(c.throttle for c in d.commands) < 0.35 * 10000


def test_device_watchdog_flag_while_armed_faults() -> None:
    """A STATUS with the watchdog flag while flying is a FAULT."""
    d = Driver()
    d.to_run()
    d.tick(d.pose_frame(d.theta), d.status(STATUS_WATCHDOG))
    assert_fault(d, FaultCode.DEVICE_WATCHDOG)


def test_link_lost_faults_in_the_same_cycle() -> None:
    """The cycle that sees the link down commands throttle 0, ARM clear."""
    d = Driver()
    d.to_run()
    d.tick(d.pose_frame(d.theta), d.status(STATUS_ARMED), link_up=False)
    assert_fault(d, FaultCode.LINK_LOST)


def test_fault_is_latched_through_good_frames_and_stop() -> None:
    """After a FAULT, healthy frames and stop requests change nothing: every later
    command is a disarmed heartbeat."""
    d = Driver()
    d.to_run()
    d.tick(d.pose_frame(d.theta), link_up=False)
    n = len(d.commands)
    d.hold(50)
    d.tick(d.pose_frame(d.theta), stop=STOP_LAND)
    d.tick(d.pose_frame(d.theta), stop=STOP_KILL)
    assert d.state is State.FAULT
    assert all(c.throttle == 0 and not c.arm for c in d.commands[n - 1 :])


def test_stop_lands_then_disarms() -> None:
    """A stop request in RUN ramps the setpoint to rest, then disarms (DONE)."""
    d = Driver()
    d.to_run()
    d.hold(20)
    theta = d.theta
    for _ in range(2000):
        out = d.tick(d.pose_frame(theta), d.status(STATUS_ARMED), stop=STOP_LAND)
        if d.state is not State.LANDING:
            break
        sp = out.record["setpoint"]
        theta = sp if sp is not None else theta
    assert d.state is State.DONE
    assert not d.commands[-1].arm


def test_second_stop_disarms_at_once() -> None:
    """A kill request disarms in the very cycle it arrives."""
    d = Driver()
    d.to_run()
    d.tick(d.pose_frame(d.theta), d.status(STATUS_ARMED), stop=STOP_LAND)
    assert d.state is State.LANDING
    d.tick(d.pose_frame(d.theta), d.status(STATUS_ARMED), stop=STOP_KILL)
    assert d.state is State.DONE and not d.commands[-1].arm


def test_frame_read_just_before_a_stall_is_not_stale_after_it() -> None:
    """A frame that arrived just before the host stalled 250 ms: the stall is taken
    off its age, so the first cycle after the stall does not fault."""
    d = Driver(cfg(safety={"stale_ms": 100.0}))
    d.tick(d.pose_frame(0.0))
    arrival = d.t_ns + d.period_ns - 1_000_000  # 1 ms before the stall begins
    d.tick(
        d.pose_frame(0.0), dt_ns=d.period_ns + 250_000_000, late_ns=250_000_000, arrival_ns=arrival
    )
    assert tripped(d) is None
    assert d.cycle.snapshot.frame_age_ns < 5_000_000
