"""Pre-arm checks and the swinging start (issue 17, parts 1 and 2).

Before the motor has first been armed, nothing is a fault: the rig waits disarmed,
says why, and tries again. A beam that swings about its bearing gives its rest pose
from whole periods of the swing; one that is handled never arms. The runs are the
daemon's runner against the simulated rig on a simulated clock (the same bytes as
on a pty, faster than real time and the same every run); the pty tests at the end
run the daemon itself.
"""

from __future__ import annotations

import math
import signal
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from ptykit import device, rigd, run_until, send, sim, state_is

from cyclekit import Driver
from logcheck import only_log, read_log
from rigd.config import RigConfig, load
from rigd.core.protocol import Decoder, FrameType, Orientation
from rigd.core.restpose import RestPose
from rigd.core.runner import EXIT_NOT_ARMED, EXIT_OK
from rigd.core.safety import RefusalCode, State
from rigd.service import latch
from rigd.sim.device import SimDevice
from rigd.sim.faults import FaultPlan
from rigd.sim.virtual import VirtualRig

ROOT = Path(__file__).resolve().parent.parent
SIM = load(ROOT / "config" / "sim.toml")


def fly(
    faults: FaultPlan, duration_s: float = 12.0, cfg: RigConfig = SIM
) -> tuple[VirtualRig, list[tuple[float, float]]]:
    """A bounded run; the true beam angle (s, deg) after every cycle."""
    rig = VirtualRig(cfg, duration_s, faults)
    truth: list[tuple[float, float]] = []
    rig.run(lambda d: truth.append((d.t_ns / 1e9, math.degrees(d.plant.s.theta))))
    return rig, truth


def events(rig: VirtualRig, kind: str) -> list[dict[str, Any]]:
    return [dict(e) for e in rig.sink.events if e["kind"] == kind]  # type: ignore[attr-defined]


def entered(rig: VirtualRig, state: str) -> float | None:
    times = [e["t"] for e in events(rig, "state") if e["to"] == state]
    return times[0] if times else None


def angle_deg(a: Any, b: Any) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    cos = float(a @ b) / float(np.linalg.norm(a) * np.linalg.norm(b))
    return math.degrees(math.acos(min(1.0, cos)))


@pytest.mark.parametrize("start_deg", [0.0, 2.0, 5.0, -5.0])
def test_a_swinging_start_calibrates_within_3_s_and_holds(start_deg: float) -> None:
    """Let go 2° or 5° off rest (the seed's beam swings for over a minute), the rig
    calibrates within 3 s of the start (RUN entered), finds the rest pose within
    0.3° of the true one, and holds 90° within 1° (the true angle, not the
    measured one). A still start keeps the seed's still test."""
    rig, truth = fly(FaultPlan(start_deg=start_deg))
    run_at = entered(rig, "RUN")
    assert run_at is not None and run_at <= 3.0, run_at
    (cal,) = events(rig, "calibration")
    true_rest_up = rig.device.mount.T @ np.array([0.0, 0.0, 1.0])
    assert angle_deg(cal["rest_up"], true_rest_up) <= 0.3, cal
    if start_deg:
        assert cal["swing_deg"] == pytest.approx(abs(start_deg), abs=0.5), cal
        assert cal["swing_period_s"] == pytest.approx(0.94, abs=0.03), cal  # 2π √(J / m g l_m)
        assert cal["off_swing_deg"] <= 2.0, cal
    else:
        assert cal["swing_deg"] is None
    hold = [abs(deg - 90.0) for t, deg in truth if 4.0 <= t <= 7.5]  # landing from 8 s
    assert max(hold) <= 1.0, max(hold)
    assert not events(rig, "fault") and rig.runner.exit_code == EXIT_OK


def test_a_shaken_beam_never_arms_and_says_why() -> None:
    """A hand shakes the stand about two horizontal axes from the start: the motion is
    not a rotation about one axis, so it is no rest pose. The rig never arms, says
    `irregular_motion` with its values, latches nothing, and the bounded run ends
    with its own exit status."""
    rig, _ = fly(FaultPlan(shake_at_s=0.0), duration_s=8.0)
    cycles = rig.sink.cycles  # type: ignore[attr-defined]
    assert not any(c["arm"] for c in cycles) and all(c["u"] == 0.0 for c in cycles)
    assert entered(rig, "ARMING") is None and not events(rig, "fault")
    (why,) = events(rig, "prearm")
    assert why["code"] == RefusalCode.IRREGULAR_MOTION and why["state"] == "CALIBRATE"
    assert why["values"]["off_axis_deg"] > 3 * why["values"]["accepts_deg"]
    snap = rig.runner.cycle.snapshot
    assert snap.state is State.DONE and snap.fault is None and not snap.armed_once
    assert rig.runner.exit_code == EXIT_NOT_ARMED


def test_a_swing_too_wide_waits_until_it_has_decayed() -> None:
    """Let go 7° off rest (beyond swing_max_deg, 6°): it waits, saying so, until the
    swing has decayed below the limit, then calibrates and flies."""
    rig, _ = fly(FaultPlan(start_deg=7.0), duration_s=16.0)
    codes = [e["code"] for e in events(rig, "prearm")]
    assert codes == [RefusalCode.SWING_TOO_WIDE, ""], codes
    run_at = entered(rig, "RUN")
    assert run_at is not None and run_at > SIM.calibration.still_timeout_s
    (cal,) = events(rig, "calibration")
    assert cal["swing_deg"] <= SIM.calibration.swing_max_deg
    assert rig.runner.exit_code == EXIT_OK


@pytest.mark.parametrize(
    ("faults", "code"),
    [
        (FaultPlan(sensor_fault_at_s=0.0), "device_sensor_fault"),
        (FaultPlan(stop_at_s=0.2), "stale"),
        (FaultPlan(freeze_at_s=0.2), "frozen_sensor"),
        (FaultPlan(close_at_s=0.2), "link_lost"),
        (FaultPlan(tip_at_s=0.0, tip_rate_deg_s=5.0), "not_at_rest"),
    ],
    ids=["sensor-fault", "frames-stop", "frozen", "unplugged", "stand-leaning"],
)
def test_what_would_be_a_fault_before_the_first_arm_is_a_refusal(
    faults: FaultPlan, code: str
) -> None:
    """Before the motor has ever been armed, each of these leaves the rig disarmed in
    WAIT (or CALIBRATE), says why once, and latches nothing: no FAULT state, no
    fault event, the run's end is the bounded run's "never armed"."""
    rig, _ = fly(faults, duration_s=8.0)  # a stop at 4 s, past still_timeout_s
    assert not events(rig, "fault") and entered(rig, "ARMING") is None
    why = events(rig, "prearm")
    assert why and why[-1]["code"] == code, why
    assert not any(c["arm"] for c in rig.sink.cycles)  # type: ignore[attr-defined]
    assert rig.runner.exit_code == EXIT_NOT_ARMED


def test_a_burst_of_bad_frames_at_start_is_waited_out() -> None:
    """Non-rotation frames for the first 0.3 s: a refusal (invalid_frames), then the
    checks pass, the rig starts over, calibrates and flies."""
    rig, _ = fly(FaultPlan(invalid_at_s=0.0, invalid_frames=60), duration_s=10.0)
    assert [e["code"] for e in events(rig, "prearm")] == ["invalid_frames", ""]
    assert entered(rig, "RUN") is not None and not events(rig, "fault")
    assert rig.runner.exit_code == EXIT_OK


def test_after_the_first_arm_a_fault_latches_as_before() -> None:
    """The same sensor fault once the beam flies is a FAULT: motor off, exit 3."""
    rig, _ = fly(FaultPlan(sensor_fault_at_s=4.0), duration_s=8.0)
    assert [e["code"] for e in events(rig, "fault")] == ["device_sensor_fault"]
    assert rig.runner.cycle.snapshot.state is State.FAULT and rig.runner.exit_code == 3


def test_a_change_of_frame_type_before_arming_starts_over() -> None:
    """ORIENT16 frames, then ORIENT8 ones from the same device while calibrating: a
    refusal (frame_type_changed, with both), then the rig calibrates again."""
    d = Driver()
    for _ in range(40):
        d.tick(d.pose_frame(0.0))
    assert d.cycle.snapshot.state is State.CALIBRATE
    d.tick(d.pose_frame(0.0, frame_type="orient8"))
    snap = d.cycle.snapshot
    assert snap.state is State.WAIT and snap.refusal is not None
    assert snap.refusal.code == RefusalCode.FRAME_TYPE_CHANGED
    assert snap.refusal.values == {"was": "ORIENT16", "now": "ORIENT8"}
    d.tick(d.pose_frame(0.0, frame_type="orient8"))
    assert d.cycle.snapshot.state is State.CALIBRATE


@pytest.mark.realtime
def test_never_armed_under_the_service_exits_5_with_its_reason_and_no_latch(tmp_path: Path) -> None:
    """The daemon against `rigd sim --shake-at 0` over a pty, as a service would run
    it (a fake $NOTIFY_SOCKET, a state directory): STATUS= carries the reason to
    wait, the run ends with exit status 5 and one line naming it, and no latch is
    written, so the next start is not LOCKED."""
    from test_service import notify_socket

    state = tmp_path / "state"
    with notify_socket() as (name, got), device(sim("--shake-at", "0")) as dev:
        env = {"NOTIFY_SOCKET": name, "STATE_DIRECTORY": str(state)}
        # 9 s: the landing's 4 s come off the end, the reason is given after 3 s.
        r = rigd("--port", dev.port, "--duration", "9", "--log-dir", str(tmp_path), env=env)
    assert r.returncode == EXIT_NOT_ARMED, r.stderr[-2000:]
    texts = [m for _, m in got]
    assert any(m.startswith("STATUS=CALIBRATE irregular_motion: ") for m in texts), texts
    assert "READY=1" in texts
    last = [line for line in r.stderr.splitlines() if '"never armed"' in line]
    assert len(last) == 1 and "irregular_motion" in last[0], r.stderr[-2000:]
    assert not (state / "fault.json").exists() and not (state / "running").exists()
    log = read_log(only_log(tmp_path))
    assert [e["code"] for e in log.events if e["kind"] == "prearm"] == ["irregular_motion"]
    assert not log.faults() and not any(c["arm"] for c in log.cycles)
    (end,) = [e for e in log.events if e["kind"] == "end"]
    assert end["exit_code"] == EXIT_NOT_ARMED and end["fault"] is None


@pytest.mark.realtime
def test_a_kill_latches_only_once_the_motor_has_armed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """SIGKILL of the daemon while it waits disarmed (a shaken beam) leaves the next
    start unlatched: the motor never ran. SIGKILL once it flies latches the next
    start, as before."""
    state = tmp_path / "state"
    monkeypatch.setenv("STATE_DIRECTORY", str(state))
    waiting = lambda rec: rec.get("event") == "not arming"  # noqa: E731
    for flags, when, latched in (
        (["--shake-at", "0"], waiting, False),
        ([], state_is("RUN"), True),
    ):
        with device(sim(*flags)) as dev:
            code, _ = run_until(
                ["--port", dev.port, "--log-dir", str(tmp_path / str(latched))],
                when,
                send(signal.SIGKILL),
            )
        assert code == -signal.SIGKILL
        held = latch.begin_run(state)
        assert (held is not None) is latched, held
        latch.end_run(state, None)


def test_a_beam_at_rest_is_never_taken_for_a_swing() -> None:
    """The simulated device's frames of a beam at rest, ORIENT8, over 60 noise seeds
    and sensor mountings, straight into the rest-pose finder: the pose is always the
    still one, never a "swing" of the noise. (Before the swing was looked for only
    where the still test had had its whole window, 5 of these 60 were: a pty run
    then failed the lift's axis check against the noise's random direction.)"""
    for seed in range(60):
        dev = SimDevice(
            SIM.sim.model_copy(update={"seed": seed, "mounting_seed": seed}), FrameType.ORIENT8
        )
        rest, dec, m1 = RestPose(SIM.calibration), Decoder(), None
        for t_ns, chunk in dev.advance(2_000_000_000):
            for frame in dec.feed(chunk):
                if isinstance(frame, Orientation) and m1 is None:
                    m1 = rest.feed(t_ns, np.asarray(frame.matrix()))
        assert m1 is not None and rest.swing is None, seed
