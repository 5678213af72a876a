"""The whole loop in-process on the simulated clock: runner + cycle + simulated MCU.

The bytes between them are the exact wire bytes; only the transport (a list
instead of a pty) and the clock (simulated instead of the host's) differ.
"""

from __future__ import annotations

import math

import pytest

from cyclekit import Driver
from rigd.config import RigConfig
from rigd.core.protocol import PC_TO_MCU, STATUS_ARMED, Command, Decoder, FrameType
from rigd.core.safety import FaultCode, State
from rigd.core.sink import MemorySink
from rigd.sim.device import SimDevice
from rigd.sim.faults import FaultPlan
from rigd.sim.virtual import VirtualRig, run_virtual


def run(duration_s: float, faults: FaultPlan | None = None, **sections: dict[str, object]):
    sections.setdefault("log", {"raw": True})  # the commands sent, for the tests to read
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
    states = [e["to"] for e in sink.events if e["kind"] == "state"]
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
    assert (
        runner.cycle.snapshot.fault is not None
        and runner.cycle.snapshot.fault.code is FaultCode.AXIS_TILT
    )
    cmds = commands(sink)
    assert all(c.throttle == 0 and not c.arm for c in cmds[faulted:])
    assert all(c["state"] == "FAULT" for c in sink.cycles[faulted:])
    assert runner.exit_code == 3


def test_mounted_wrong_faults_before_the_lift_cap() -> None:
    """A stand whose bearing axis is 15° off horizontal faults at calibration,
    before the lift throttle reaches its cap."""
    cfg, sink, runner, _ = run(6.0, FaultPlan(mount_tilt_deg=15.0))
    assert runner.cycle.snapshot.fault is not None
    assert runner.cycle.snapshot.fault.code is FaultCode.AXIS_NOT_HORIZONTAL
    assert max(c["u"] for c in sink.cycles) < cfg.calibration.lift_cap


def test_blocked_beam_times_out_the_lift() -> None:
    """A beam that cannot move faults with lift timeout."""
    _, _, runner, _ = run(16.0, FaultPlan(blocked=True))
    assert (
        runner.cycle.snapshot.fault is not None
        and runner.cycle.snapshot.fault.code is FaultCode.LIFT_TIMEOUT
    )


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
    assert runner.cycle.snapshot.fault is None
    assert hold_error_deg(sink, 5.0, 90.0) < 1.0


def test_corrupted_bytes_are_counted_and_skipped() -> None:
    """1 % of bytes corrupted: no FAULT, the hold stays within ±1°, and the
    decoder's CRC counter sees the damage."""
    _, sink, runner, dev = run(14.0, FaultPlan(corrupt_rate=0.01))
    assert runner.cycle.snapshot.fault is None
    assert hold_error_deg(sink, 5.0, 90.0) < 1.0
    stats = runner.counters(0)["decoder"]
    assert dev.counters.bytes_corrupted > 100
    assert stats["crc_errors"] + stats["unknown_type"] > 0.5 * dev.counters.bytes_corrupted / 2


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


@pytest.mark.parametrize(
    ("plan", "code"),
    [
        (FaultPlan(stop_at_s=5.0), FaultCode.STALE),
        (FaultPlan(freeze_at_s=5.0), FaultCode.FROZEN),
        (FaultPlan(stick_at_s=5.0), FaultCode.FROZEN),
        (FaultPlan(invalid_at_s=5.0, invalid_frames=50), FaultCode.INVALID_FRAMES),
        (FaultPlan(close_at_s=5.0), FaultCode.LINK_LOST),
        (FaultPlan(sensor_fault_at_s=5.0), FaultCode.DEVICE_SENSOR),
    ],
    ids=lambda v: v.value if isinstance(v, FaultCode) else "",
)
def test_injected_device_faults_latch_the_right_code(plan: FaultPlan, code: FaultCode) -> None:
    """Each fault the simulated rig injects while holding ends in FAULT with its own
    code, and every command from then on is a disarmed heartbeat."""
    _, sink, runner, _ = run(8.0, plan)
    assert runner.cycle.snapshot.fault is not None and runner.cycle.snapshot.fault.code is code
    faulted = next(k for k, c in enumerate(sink.cycles) if c["state"] == "FAULT")
    assert sink.cycles[faulted]["t"] >= 5.0
    assert all(not c.arm and c.throttle == 0 for c in commands(sink)[faulted:])


def test_a_stuck_sensor_faults_with_what_the_throttle_did() -> None:
    """A sensor whose readings stick while its clock runs (the MCU alive, the I²C
    bus hung): FAULT frozen_sensor once the bytes have repeated frozen_content_s
    while the throttle moved by frozen_content_du, the values in the fault."""
    cfg, _, runner, _ = run(10.0, FaultPlan(stick_at_s=4.0))
    fault = runner.cycle.snapshot.fault
    assert fault is not None and fault.code is FaultCode.FROZEN, fault
    assert fault.values["seconds"] > cfg.safety.frozen_content_s
    assert fault.values["throttle_moved"] >= cfg.safety.frozen_content_du


def test_stale_fault_within_the_configured_age() -> None:
    """Frames stop: FAULT(stale) once the last frame is stale_ms old, not later."""
    cfg, sink, _, _ = run(8.0, FaultPlan(stop_at_s=5.0))
    faulted = next(c for c in sink.cycles if c["state"] == "FAULT")
    last_frame_s = 5.0  # the device sends its last frame just before 5 s
    limit_s = cfg.safety.stale_ms / 1000
    assert faulted["t"] - last_frame_s <= limit_s + 2 / cfg.loop.rate_hz


def test_bumpless_transfer_from_lift_to_run() -> None:
    """The first RUN throttle equals the last LIFT throttle (integrator seeded)."""
    _, sink, _, _ = run(6.0)
    k = next(k for k, c in enumerate(sink.cycles) if c["state"] == "RUN")
    assert sink.cycles[k - 1]["state"] == "LIFT"
    assert sink.cycles[k]["u"] == pytest.approx(sink.cycles[k - 1]["u"], abs=0.02)


def test_model_feed_forward_replaces_ks() -> None:
    """With [model], FF is m·g·l_m·sin(setpoint)/(F_max·l_T), not ks·sin(setpoint)."""
    model = {"mass_kg": 0.181, "l_m_m": 0.13882, "l_t_m": 0.254, "f_max_n": 10.0}
    _, sink, runner, _ = run(12.0, model=model)
    assert runner.cycle.snapshot.fault is None
    k_ff = 0.181 * 9.81 * 0.13882 / (10.0 * 0.254)
    for c in sink.cycles:
        if c["state"] == "RUN":
            assert c["ff"] == pytest.approx(k_ff * math.sin(c["setpoint"]), rel=1e-9)
    assert hold_error_deg(sink, 4.0, 90.0) < 1.0


def test_frame_type_other_than_configured_is_a_notice() -> None:
    """A device that sends ORIENT16 while the config says orient8 still flies, and
    the log says so, once."""
    cfg = RigConfig.model_validate({"serial": {"frame_type": "orient8"}})
    sink = MemorySink()
    runner = VirtualRig(cfg, 8.0, sink=sink, device=SimDevice(cfg.sim, FrameType.ORIENT16)).run()
    notices = [e for e in sink.events if e["kind"] == "notice" and "rate" not in e["message"]]
    assert len(notices) == 1 and "ORIENT16" in notices[0]["message"]
    assert runner.cycle.snapshot.fault is None and runner.state is State.DONE


def _true_hold_deg(plan: FaultPlan, seed: int, duration_s: float = 62.0) -> float:
    """Largest |true beam angle − 90°| from 3 s into RUN to its end (the simulator's
    angle at each frame, matched to the cycles through the MCU clock)."""
    cfg = RigConfig.model_validate({"sim": {"seed": seed}})
    dev = SimDevice(cfg.sim, FrameType.ORIENT8, plan)
    dev.trace = []
    sink = MemorySink()
    VirtualRig(cfg, duration_s, sink=sink, device=dev).run()
    run_ = [c for c in sink.cycles if c["state"] == "RUN"]
    held = [c for c in run_ if c["t"] - run_[0]["t"] >= 3.0]
    lo, hi = held[0]["frame_us"], held[-1]["frame_us"]
    return max(abs(deg - 90.0) for t_us, deg in dev.trace if lo <= t_us <= hi)


def test_clean_link_holds_the_true_angle_within_half_a_degree() -> None:
    """On a clean link the beam's true angle stays within ±0.5° of 90° for a minute."""
    assert max(_true_hold_deg(FaultPlan(), seed) for seed in (1, 2, 3)) < 0.5


def test_lossy_link_holds_the_true_angle_within_1_deg() -> None:
    """1 % of bytes corrupted (about 18 % of frames lost) for a minute: the beam's
    true angle stays within ±1° of 90°, over three noise seeds. (With the D term's
    rate fitted through the frames, a lost frame let the rate's noise reach low
    frequencies and the beam wandered 1.0–1.5°.)"""
    assert max(_true_hold_deg(FaultPlan(corrupt_rate=0.01), seed) for seed in (1, 2, 3)) < 1.0
