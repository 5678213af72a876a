"""The whole loop in-process on the simulated clock: runner + cycle + simulated MCU.

The bytes between them are the exact wire bytes; only the transport (a list
instead of a pty) and the clock (simulated instead of the host's) differ.
"""

from __future__ import annotations

import math

import pytest

from cyclekit import Driver
from rigd.config import RigConfig
from rigd.protocol import PC_TO_MCU, STATUS_ARMED, Command, Decoder
from rigd.safety import FaultCode, State
from rigd.sim.faults import FaultPlan
from rigd.sim.virtual import run_virtual
from rigd.sink import MemorySink


def run(duration_s: float, faults: FaultPlan | None = None, **sections: dict[str, object]):
    cfg = RigConfig.model_validate(sections)
    sink = MemorySink()
    runner, dev = run_virtual(cfg, duration_s, faults, sink)
    return cfg, sink, runner, dev


def commands(sink: MemorySink) -> list[Command]:
    dec = Decoder(PC_TO_MCU)
    out = []
    for _, data, _ in sink.tx_frames:
        (cmd,) = dec.feed(data)
        assert isinstance(cmd, Command)
        out.append(cmd)
    return out


def hold_error_deg(sink: MemorySink, settle_s: float, target_deg: float) -> float:
    run_ = [c for c in sink.cycles if c["state"] == "RUN"]
    t0 = run_[0]["t"]
    return max(abs(math.degrees(c["theta"]) - target_deg) for c in run_ if c["t"] - t0 > settle_s)


def test_calibrates_climbs_holds_and_lands() -> None:
    """20 s on the seed's beam: calibrate, climb to 90°, hold ±1°, land, disarm;
    exactly duration × rate cycles."""
    cfg, sink, runner, dev = run(20.0)
    states = [e["to"] for e in sink.events]
    assert states == ["CALIBRATE", "ARMING", "LIFT", "RUN", "LANDING", "DONE"]
    assert len(sink.cycles) == 20 * 200
    assert hold_error_deg(sink, 5.0, 90.0) < 1.0
    assert runner.exit_code == 0
    cmds = commands(sink)
    assert not cmds[-1].arm and cmds[-1].throttle == 0
    assert math.degrees(dev.plant.s.theta) < cfg.landing.done_deg + 5


def test_runs_are_bit_for_bit_deterministic() -> None:
    """Two runs of the same config produce the same commands and records."""
    _, a, _, _ = run(6.0)
    _, b, _, _ = run(6.0)
    assert a.tx_frames == b.tx_frames
    assert a.cycles == b.cycles


@pytest.mark.parametrize("rate_deg_s", [300.0, 5.0], ids=["fast fall", "slow lean"])
def test_tip_over_faults_within_three_cycles(rate_deg_s: float) -> None:
    """The stand tips while holding: FAULT(axis tilt) within 3 cycles of the tilt
    passing the tolerance, the first command after detection is throttle 0 with
    ARM clear, and the state stays FAULT to the end."""
    tip_at = 8.0
    cfg, sink, runner, _ = run(14.0, FaultPlan(tip_at_s=tip_at, tip_rate_deg_s=rate_deg_s))
    tol = cfg.safety.tilt_tol_deg
    crossed_s = tip_at + tol / rate_deg_s  # the true tilt passes the tolerance
    true_over = next(k for k, c in enumerate(sink.cycles) if c["t"] >= crossed_s)
    seen_over = next(
        k
        for k, c in enumerate(sink.cycles)
        if c["tilt"] is not None and abs(math.degrees(c["tilt"])) > tol
    )
    faulted = next(k for k, c in enumerate(sink.cycles) if c["state"] == "FAULT")
    assert faulted - seen_over <= 3
    # ORIENT8 resolves 1/127 rad ≈ 0.45°: a slow lean is seen that much late.
    resolution_cycles = math.ceil(0.5 / rate_deg_s * cfg.loop.rate_hz)
    assert faulted - true_over <= 3 + resolution_cycles
    assert sink.cycles[faulted - 1]["state"] == "RUN"
    assert runner.cycle.fault is not None and runner.cycle.fault.code is FaultCode.AXIS_TILT
    cmds = commands(sink)
    assert all(c.throttle == 0 and not c.arm for c in cmds[faulted:])
    assert all(c["state"] == "FAULT" for c in sink.cycles[faulted:])
    assert runner.exit_code == 3


def test_mounted_wrong_faults_before_the_lift_cap() -> None:
    """A stand whose bearing axis is 15° off horizontal faults at calibration,
    before the lift throttle reaches its cap."""
    cfg, sink, runner, _ = run(6.0, FaultPlan(mount_tilt_deg=15.0))
    assert runner.cycle.fault is not None
    assert runner.cycle.fault.code is FaultCode.AXIS_NOT_HORIZONTAL
    assert max(c["u"] for c in sink.cycles) < cfg.calibration.lift_cap


def test_blocked_beam_times_out_the_lift() -> None:
    """A beam that cannot move faults with lift timeout."""
    _, _, runner, _ = run(16.0, FaultPlan(blocked=True))
    assert runner.cycle.fault is not None and runner.cycle.fault.code is FaultCode.LIFT_TIMEOUT


def test_profile_of_steps_is_followed() -> None:
    """A setpoint profile from the config: 60° then 120°, each held within ±1°."""
    profile = [{"t_s": 0.0, "setpoint_deg": 60.0}, {"t_s": 6.0, "setpoint_deg": 120.0}]
    _, sink, _, _ = run(16.0, control={"profile": profile})
    run_ = [c for c in sink.cycles if c["state"] == "RUN"]
    t0 = run_[0]["t"]
    at60 = [math.degrees(c["theta"]) for c in run_ if 4.5 < c["t"] - t0 < 6.0]
    at120 = [math.degrees(c["theta"]) for c in run_ if c["t"] - t0 > 10.5]
    assert max(abs(x - 60) for x in at60) < 1.0
    assert max(abs(x - 120) for x in at120) < 1.0


def test_orient16_at_100_hz_frames_with_a_200_hz_loop() -> None:
    """Frames slower than the loop: the cycle reuses the latest frame and holds."""
    _, sink, runner, _ = run(14.0, serial={"frame_type": "orient16"}, sim={"frame_rate_hz": 100.0})
    assert runner.cycle.fault is None
    assert hold_error_deg(sink, 5.0, 90.0) < 1.0


def test_corrupted_bytes_are_counted_and_skipped() -> None:
    """1 % of bytes corrupted: no FAULT, the hold stays within ±1°, and the
    decoder's CRC counter sees the damage."""
    _, sink, runner, dev = run(14.0, FaultPlan(corrupt_rate=0.01))
    assert runner.cycle.fault is None
    assert hold_error_deg(sink, 5.0, 90.0) < 1.0
    stats = runner.cycle.decoder.stats
    assert dev.counters.bytes_corrupted > 100
    assert stats.crc_errors + stats.unknown_type > 0.5 * dev.counters.bytes_corrupted / 2


def test_hand_lift_arms_only_after_the_axis_is_known() -> None:
    """In hand mode the rig stays disarmed while the operator lifts the beam; it
    arms (through the re-arm handshake) only after M2 passes the axis check."""
    d = Driver(RigConfig.model_validate({"calibration": {"mode": "hand"}}))
    while d.state is not State.HAND_LIFT:
        d.tick(d.pose_frame(0.0))
    theta = 0.0
    while d.state is State.HAND_LIFT:
        theta += 0.004
        d.tick(d.pose_frame(theta))
    assert all(not c.arm for c in d.commands[:-1])
    assert d.state is State.ARMING and d.commands[-1].arm and d.commands[-1].throttle == 0
    d.tick(d.pose_frame(theta), d.status(STATUS_ARMED))
    d.tick(d.pose_frame(theta), d.status(STATUS_ARMED))
    assert d.state is State.RUN
