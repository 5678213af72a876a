"""The fault matrix, end to end: the real daemon against `rigd sim` on a real pty,
each fault injected by the simulator through the flag a user would type. Each
row checks its detection bound, what the MCU sees and what the log says
(docs/safety.md lists them). Nothing sleeps: each test waits for processes to
end or for a line of their output.
"""

from __future__ import annotations

import base64
import json
import math
import os
import resource
import signal
import subprocess
from pathlib import Path
from typing import Any

import pytest
from ptykit import RIGD, device, faulted_run, one_cpu, rigd, run_until, send, sim, state_is

from conftest import ROOT
from logcheck import RunLog, only_log, read_log
from rigd.config import RigConfig
from rigd.core.protocol import (
    MCU_TO_PC,
    PC_TO_MCU,
    Command,
    Decoder,
    Orientation,
    Status,
    encode_orientation,
    encode_status,
)

# Real pty, real time: the real-time tier (docs/testing.md).
pytestmark = pytest.mark.realtime

CFG = RigConfig()
RATE = CFG.loop.rate_hz


def commands_from(log: RunLog, cycle: int) -> list[Command]:
    """The commands the daemon sent from cycle ``cycle`` on (from the raw tx log)."""
    dec = Decoder(PC_TO_MCU)
    out = []
    for tx in log.tx:
        frames = dec.feed(base64.b64decode(tx["data"]))
        if tx["cycle"] >= cycle:
            out += [f for f in frames if isinstance(f, Command)]
    return out


def first(log: RunLog, pred: Any) -> int:
    return next(k for k, c in enumerate(log.cycles) if pred(c))


def assert_motor_off_from(log: RunLog, faulted: int, summary: dict[str, Any]) -> None:
    """From the faulting cycle on, every command is throttle 0 with ARM clear, the
    state never leaves FAULT, and the device ends disarmed with its motor off."""
    cmds = commands_from(log, faulted)
    assert cmds and all(c.throttle == 0 and not c.arm for c in cmds)
    assert all(c["state"] == "FAULT" for c in log.cycles[faulted:])
    assert summary["armed"] is False and summary["throttle"] == 0


def state_t(log: RunLog, state: str) -> float:
    return next(e["t"] for e in log.events if e["kind"] == "state" and e["to"] == state)


# -- the geometry ------------------------------------------------------------------


@pytest.mark.parametrize("rate_deg_s", [300.0, 5.0], ids=["fast fall", "slow lean"])
def test_tip_over_faults_within_three_cycles(tmp_path: Path, rate_deg_s: float) -> None:
    """`rigd sim --tip-at 5 --tip-rate R` while holding: FAULT(axis tilt) within 3
    cycles of the true tilt passing the tolerance, plus the time the lean takes to
    cross one ORIENT8 step (0.45°) for a slow lean; the next command is throttle 0
    with ARM clear and the rig is never re-armed."""
    tip_at_s = 5.0
    duration = 12 if rate_deg_s > 100 else 14  # the landing starts 4 s before the end
    flags = ["--tip-at", str(tip_at_s), "--tip-rate", str(rate_deg_s)]
    log, r, dev = faulted_run(tmp_path, flags, duration, "axis_tilt")
    tol = CFG.safety.tilt_tol_deg
    # The MCU's clock (frame_us) is the device's own: the true crossing, in cycles.
    crossed_us = (tip_at_s + tol / rate_deg_s) * 1e6
    true_over = first(log, lambda c: c["frame_us"] >= crossed_us)
    faulted = first(log, lambda c: c["state"] == "FAULT")
    # The measured tilt is the true one quantised (ORIENT8: 0.45° steps) plus noise:
    # it may pass the tolerance up to the time one step takes before the true tilt
    # does, or after. A fast fall crosses a step within a cycle.
    resolution_cycles = math.ceil(0.5 / rate_deg_s * RATE)
    assert -resolution_cycles <= faulted - true_over <= 3 + resolution_cycles
    if rate_deg_s > 100:  # a fast fall: also within 3 cycles of the first tilt seen past it
        seen = first(log, lambda c: c["tilt"] is not None and abs(math.degrees(c["tilt"])) > tol)
        assert 0 <= faulted - seen <= 3
    assert log.cycles[faulted - 1]["state"] == "RUN"
    assert_motor_off_from(log, faulted, dev.summary)
    assert '"fault"' in r.stderr and "axis_tilt" in r.stderr


def test_mounted_wrong_faults_at_calibration_below_the_lift_cap(tmp_path: Path) -> None:
    """`--mount-tilt 15`: the bearing axis is 15° off horizontal. FAULT(axis not
    horizontal) when M2 is taken, before the lift throttle reaches its cap, and
    the rig never reaches RUN."""
    log, _, dev = faulted_run(tmp_path, ["--mount-tilt", "15"], 6, "axis_not_horizontal")
    faulted = first(log, lambda c: c["state"] == "FAULT")
    assert max(c["u"] for c in log.cycles[: faulted + 1]) < CFG.calibration.lift_cap
    assert all(c["state"] != "RUN" for c in log.cycles)
    assert_motor_off_from(log, faulted, dev.summary)


def test_blocked_beam_times_out_the_lift(tmp_path: Path) -> None:
    """`--blocked`: the beam cannot move. FAULT(lift timeout) at
    calibration.lift_timeout_s after the lift began (one cycle of slack)."""
    log, _, dev = faulted_run(tmp_path, ["--blocked"], 14, "lift_timeout")
    (fault,) = log.faults()
    waited_s = fault["t"] - state_t(log, "LIFT")
    assert CFG.calibration.lift_timeout_s <= waited_s <= CFG.calibration.lift_timeout_s + 2 / RATE
    assert_motor_off_from(log, first(log, lambda c: c["state"] == "FAULT"), dev.summary)


def test_beam_pushed_past_the_maximum_faults_over_angle(tmp_path: Path) -> None:
    """`--push-at 5`: a hand pushes the beam up at 90°/s. FAULT(over angle) in the
    cycle of the first frame past safety.max_angle_deg."""
    log, _, dev = faulted_run(tmp_path, ["--push-at", "5"], 11, "over_angle")
    limit = CFG.safety.max_angle_deg
    seen = first(log, lambda c: c["theta"] is not None and abs(math.degrees(c["theta"])) > limit)
    faulted = first(log, lambda c: c["state"] == "FAULT")
    assert faulted == seen
    assert_motor_off_from(log, faulted, dev.summary)


# -- the sensor and the link ---------------------------------------------------------


def test_frames_stop_faults_stale_within_the_configured_age(tmp_path: Path) -> None:
    """`--stop-at 5`: orientation frames stop (STATUS goes on). FAULT(stale) once
    the last frame is safety.stale_ms old, within two cycles."""
    log, _, dev = faulted_run(tmp_path, ["--stop-at", "5"], 10, "stale")
    faulted = first(log, lambda c: c["state"] == "FAULT")
    before = log.cycles[faulted - 1]
    last_arrival_s = before["t"] - before["frame_age"]
    age_s = log.cycles[faulted]["t"] - last_arrival_s
    limit_s = CFG.safety.stale_ms / 1000
    assert limit_s < age_s <= limit_s + 2 / RATE
    assert_motor_off_from(log, faulted, dev.summary)


def test_frozen_sensor_faults_at_the_frame_limit(tmp_path: Path) -> None:
    """`--freeze-at 5`: frames keep coming but the MCU clock and the content stand
    still. FAULT(frozen sensor) at the safety.frozen_frames-th frozen frame."""
    log, _, dev = faulted_run(tmp_path, ["--freeze-at", "5"], 10, "frozen_sensor")
    cycles = log.cycles
    repeat = next(
        k
        for k in range(1, len(cycles))
        if cycles[k]["frame_seq"] != cycles[k - 1]["frame_seq"]
        and cycles[k]["frame_us"] == cycles[k - 1]["frame_us"]
    )
    faulted = first(log, lambda c: c["state"] == "FAULT")
    frames = len({c["frame_seq"] for c in cycles[repeat - 1 : faulted + 1]})
    assert frames <= CFG.safety.frozen_frames + 2
    assert_motor_off_from(log, faulted, dev.summary)


def test_burst_of_non_rotations_is_rejected_then_faults_at_the_streak(tmp_path: Path) -> None:
    """`--invalid-at 7 --invalid-frames 50`: CRC-valid frames whose matrix is not a
    rotation. None is used (the angle holds), each is counted, and FAULT(invalid
    frames) comes at exactly safety.invalid_streak in a row. At 7 s of the simulated
    MCU's time the beam has settled at 90° (at 5 s, with the daemon's start 0.3 s
    later than the simulator's, it was still 8° short: the angle held was that)."""
    flags = ["--invalid-at", "7", "--invalid-frames", "50"]
    log, _, dev = faulted_run(tmp_path, flags, 12, "invalid_frames")
    (fault,) = log.faults()
    limit = CFG.safety.invalid_streak
    assert fault["values"]["streak"] == limit and fault["values"]["invalid_total"] == limit
    faulted = first(log, lambda c: c["state"] == "FAULT")
    held = [math.degrees(c["theta"]) for c in log.cycles[faulted - limit : faulted]]
    assert max(abs(x - 90.0) for x in held) < 2.0
    assert_motor_off_from(log, faulted, dev.summary)


def test_a_push_while_holding_is_reported_by_replay(tmp_path: Path) -> None:
    """`rigd sim --push-at 9 --push-for 0.1`: a hand pushes the held beam up for a
    tenth of a second and lets go; no FAULT (the PID brings it back), and `rigd
    replay` reports one disturbance while holding 90°, with its peak and recovery
    (tests/test_replay.py checks the figures' definitions)."""
    with device(sim("--push-at", "9", "--push-for", "0.1")) as dev:
        r = rigd("--port", dev.port, "--duration", "16", "--log-dir", str(tmp_path))
    assert r.returncode == 0, r.stderr[-2000:]
    path = only_log(tmp_path)
    assert not read_log(path).faults()
    rep = subprocess.run(
        [*RIGD, "replay", str(path), "--json"], capture_output=True, text=True, timeout=120
    )
    assert rep.returncode == 0, rep.stderr
    (d,) = json.loads(rep.stdout)["control"]["disturbances"]
    assert abs(d["target_deg"] - 90.0) < 0.01 and d["peak_deviation_deg"] > 4.0, d
    assert d["recovery_s"] is not None and d["recovery_s"] < 3.0, d


def test_short_burst_of_non_rotations_is_counted_without_a_fault(tmp_path: Path) -> None:
    """A burst shorter than the streak limit, while holding: every frame rejected and
    counted, no FAULT, the hold goes on. The burst comes 11 s into the device's time,
    inside the judged hold (5 s into RUN, past the lift's settling, to the landing,
    14.5 s into the daemon's) however long the daemon takes to start, up to 4.5 s;
    the test checks it did. The hold is judged on the beam's true angle: the
    measured one adds ORIENT8's 0.45° step, and the settling tail 3 s into RUN is
    the lift's, not the burst's (on a busy CI host it read 1.33° there)."""
    n = CFG.safety.invalid_streak // 2
    trace = tmp_path / "trace.txt"
    flags = ["--invalid-at", "11", "--invalid-frames", str(n), "--trace", str(trace)]
    with device(sim(*flags)) as dev:
        r = rigd("--port", dev.port, "--duration", "18", "--log-dir", str(tmp_path))
    assert r.returncode == 0, r.stderr[-2000:]
    log = read_log(only_log(tmp_path))
    assert not log.faults()
    assert log.stats[-1]["invalid_frames"] == n
    run = [c for c in log.cycles if c["state"] == "RUN"]
    # The burst at the device's 11 s, in the MCU time each cycle records.
    judged = [c["frame_us"] for c in run if c["t"] - run[0]["t"] >= 5.0]
    assert judged[0] < 11_000_000 < judged[-1] - 1_000_000, (judged[0], judged[-1])
    assert log.true_hold_error_deg(trace, 5.0, 90.0, CFG.sim.frame_rate_hz) < 1.0


def _reencode(frame: Orientation | Status) -> bytes:
    if isinstance(frame, Orientation):
        return encode_orientation(frame.seq, frame.t_us, frame.raw, frame.frame_type)
    return encode_status(frame.seq, frame.flags, frame.throttle_applied)


def test_one_percent_of_bytes_corrupted_for_a_minute(tmp_path: Path) -> None:
    """`--corrupt-rate 0.01` for 60 s: no FAULT; the hold stays within ±1°, both the
    beam's true angle (from the simulator) and the measured one; no frame the device
    did not send is accepted; every lost frame is counted (the received bytes,
    decoded again, give the daemon's own counters, and the lost frames are its
    sequence gaps)."""
    sent_log, trace = tmp_path / "sent.hex", tmp_path / "trace.txt"
    logs = tmp_path / "logs"
    flags = ["--corrupt-rate", "0.01", "--sent-log", str(sent_log), "--trace", str(trace)]
    with device(sim(*flags)) as dev:
        r = rigd("--port", dev.port, "--duration", "62", "--log-dir", str(logs), "--raw")
    assert r.returncode == 0, r.stderr[-2000:]
    log = read_log(only_log(logs))
    assert not log.faults()
    assert dev.summary["frames_corrupted"] > 1000
    # No more than one cycle per frame period: a corrupted frame wakes no cycle of its
    # own (the locked loop, the default, once ran 15 % more cycles than the rate here),
    # late frames' own cycles aside, on a span a stall of the host cannot shorten.
    allowed = log.cycles_allowed(1.0 / CFG.loop.rate_hz)
    assert len(log.cycles) <= allowed, (len(log.cycles), allowed)
    # From 5 s into RUN, past the lift's settling tail (as the e2e holds are judged).
    assert log.true_hold_error_deg(trace, 5.0, 90.0, CFG.sim.frame_rate_hz) < 1.0
    assert log.hold_error_deg(after_s=5.0, target_deg=90.0) < 1.0

    dec = Decoder(MCU_TO_PC)
    decoded = [f for rx in log.rx for f in dec.feed(base64.b64decode(rx["data"]))]
    logged = log.stats[-1]["decoder"]
    assert (dec.stats.frames, dec.stats.crc_errors) == (logged["frames"], logged["crc_errors"])
    sent = [bytes.fromhex(line) for line in sent_log.read_text().split()]
    frames = [_reencode(f) for f in decoded if isinstance(f, Orientation | Status)]
    where = _positions_in(sent, frames)  # each in the order sent, or the test fails
    lost = _lost_between_received(sent, where)
    assert lost > 0 and dec.stats.seq_gaps == lost


def _lost_between_received(sent: list[bytes], where: list[int]) -> int:
    """Frames sent but not received, counted per frame type between the first and the
    last received frame of that type: the decoder's sequence counter is per type, so a
    loss before a type's first frame or after its last one is invisible to it."""
    lost = 0
    for frame_type in {sent[k][2] for k in where}:
        of_type = [k for k, f in enumerate(sent) if f[2] == frame_type]
        rank = {k: i for i, k in enumerate(of_type)}
        got = [rank[k] for k in where if k in rank]
        lost += got[-1] - got[0] + 1 - len(got)
    return lost


def _positions_in(sent: list[bytes], frames: list[bytes]) -> list[int]:
    """Where each received frame is in the sent stream, each after the one before
    (a STATUS frame's bytes recur every 256 frames). Fails on a frame never sent."""
    out, k = [], 0
    for f in frames:
        while k < len(sent) and sent[k] != f:
            k += 1
        assert k < len(sent), f"a frame the device never sent was accepted: {f.hex()}"
        out.append(k)
        k += 1
    return out


def test_device_unplugged_then_sigterm_exits_with_the_fault_status(tmp_path: Path) -> None:
    """`--close-at 6` with no --duration: FAULT(link lost); the daemon stays up in
    FAULT (the run of tests/test_e2e_pty.py logs to its end) and SIGTERM then
    ends it with the FAULT status and a complete log. The device's 6 s are 4 to 5.5 s
    into the daemon's run, after the arm: a link lost before it is a reason to wait,
    not a fault (at 3 s, a daemon slow to start had not armed yet, and waited)."""
    with device(sim("--close-at", "6")) as dev:
        code, lines = run_until(
            ["--port", dev.port, "--log-dir", str(tmp_path)],
            lambda rec: rec.get("event") == "fault",
            send(signal.SIGTERM),
        )
    assert code == 3, lines[-5:]
    log = read_log(only_log(tmp_path))
    assert [f["code"] for f in log.faults()] == ["link_lost"]
    assert log.cycles[-1]["state"] == "FAULT"
    assert log.events[-1]["kind"] == "end" and log.events[-1]["stop_reason"] == "SIGTERM"


# -- the host: signals, stalls, kills ----------------------------------------------------


@pytest.mark.parametrize("state", ["CALIBRATE", "LIFT", "RUN"])
def test_sigterm_lands_then_disarms_and_exits_0(tmp_path: Path, state: str) -> None:
    """SIGTERM during calibration, the climb or the hold: a controlled landing
    when armed (none needed before), then DONE, within landing.timeout_s, exit 0."""
    code, lines = run_until(
        ["--config", "config/sim.toml", "--log-dir", str(tmp_path)],
        state_is(state),
        send(signal.SIGTERM),
    )
    assert code == 0, [rec for rec in lines if rec.get("event") == "fault"]
    log = read_log(only_log(tmp_path))
    states = [e["to"] for e in log.events if e["kind"] == "state"]
    assert states[-1] == "DONE" and not log.faults()
    if state == "CALIBRATE":
        assert "LANDING" not in states and "ARMING" not in states
    else:
        assert states[-2] == "LANDING"
        landing = [c for c in log.cycles if c["state"] == "LANDING"]
        assert len(landing) <= CFG.landing.timeout_s * RATE + 1
    assert log.events[-1]["stop_reason"] == "SIGTERM"
    assert log.cycles[-1]["arm"] is False and log.cycles[-1]["u"] == 0.0


def test_sigkill_while_holding_the_device_watchdog_cuts_the_motor(tmp_path: Path) -> None:
    """SIGKILL of the daemon and its log writer while holding: no command comes,
    and the device's own watchdog cuts the running motor sim.watchdog_ms after
    the last one (one 1 ms device step of slack). The cut log replays."""

    def kill_group(proc: subprocess.Popen[str]) -> None:
        os.killpg(proc.pid, signal.SIGKILL)

    cfg = tmp_path / "rig.toml"
    cfg.write_text(
        "[control]\nprofile = [{t_s = 0.0, setpoint_deg = 90.0},"
        " {t_s = 2.0, setpoint_deg = 80.0}]\n"
    )
    with device(sim()) as dev:
        code, _ = run_until(
            ["--config", str(cfg), "--port", dev.port, "--log-dir", str(tmp_path / "logs")],
            # Holding, 2 s into RUN: the second setpoint; the log has chunks by then.
            lambda rec: rec.get("event") == "setpoint" and round(rec["target_deg"]) == 80,
            kill_group,
            new_session=True,
        )
        dev.wait_for("MOTOR_CUT")  # the device's own watchdog, in its own time
    assert code == -signal.SIGKILL
    s = dev.summary
    assert s["watchdog_trips"] == 1 and s["armed"] is False and s["throttle"] == 0
    gap_ms = (s["motor_cut_s"] - s["last_command_s"]) * 1000
    assert CFG.sim.watchdog_ms < gap_ms <= CFG.sim.watchdog_ms + 1.0
    r = subprocess.run(
        [*RIGD, "replay", "--json", str(only_log(tmp_path / "logs"))],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["loop"]["cycles"] >= RATE


# -- the log -------------------------------------------------------------------------------


def test_log_full_mid_run_lands_with_a_clear_message(tmp_path: Path) -> None:
    """The log file cannot grow past 40 kB (RLIMIT_FSIZE, as a full disk would stop
    it): the daemon says so in one line, lands, disarms and exits with status 4;
    what was written replays."""

    def small_files() -> None:
        one_cpu()
        resource.setrlimit(resource.RLIMIT_FSIZE, (40_000, 40_000))

    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")  # no .pyc may hit the limit
    args = ["--config", "config/sim.toml", "--duration", "30", "--log-dir", str(tmp_path)]
    r = subprocess.run(
        [*RIGD, *args, "--log-format", "json"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
        preexec_fn=small_files,
        env=env,
    )
    assert r.returncode == 4, r.stderr[-2000:]
    lines = [json.loads(line) for line in r.stderr.splitlines()]
    (failed,) = [rec for rec in lines if rec.get("event") == "log failed"]
    assert "too large" in failed["error"].lower()
    states = [rec["state"] for rec in lines if rec.get("event") == "state"]
    assert states[-2:] == ["LANDING", "DONE"]
    rep = subprocess.run(
        [*RIGD, "replay", "--json", str(only_log(tmp_path))],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert rep.returncode == 0, rep.stderr
    summary = json.loads(rep.stdout)
    assert not summary["file"]["clean"] and summary["loop"]["cycles"] >= RATE
