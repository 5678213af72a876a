"""End to end: the real `rigd` process against a device on a real pty.

Each test starts processes and waits for them to end (or for their first line
of output); nothing sleeps. Durations are the real time the runs take.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from itertools import pairwise
from pathlib import Path
from typing import Any

import pytest
from ptykit import RIGD, device, faulted_run, one_cpu, rigd, run_until

import stepcheck
from conftest import ROOT
from hostload import busy
from logcheck import only_log, read_log
from rigd.config import load

# Real pty, real time: the real-time tier (docs/testing.md).
pytestmark = pytest.mark.realtime


def test_built_in_sim_run_holds_90_and_logs_every_cycle(tmp_path: Path) -> None:
    """`rigd --config config/sim.toml --duration 20`: calibrates, climbs to 90°,
    holds within ±1° after settling, one MCAP with duration × rate cycles (±1 %)
    and the preview channel at 50 Hz (under the 60 Hz viewers warn about), exit 0."""
    r = rigd("--config", "config/sim.toml", "--duration", "20", "--log-dir", str(tmp_path))
    assert r.returncode == 0, r.stderr[-2000:]
    log = read_log(only_log(tmp_path))
    assert abs(log.counts["/rigd/cycle"] - 20 * 200) <= 0.01 * 20 * 200
    span_s = log.cycles[-1]["t"] - log.cycles[0]["t"]
    assert 45 <= log.counts["/rigd/preview"] / span_s <= 60, log.counts
    states = [e["to"] for e in log.events if e["kind"] in ("state", "fault")]
    assert states[:4] == ["CALIBRATE", "ARMING", "LIFT", "RUN"], states
    assert not log.faults()
    assert log.hold_error_deg(after_s=5.0, target_deg=90.0) < 1.0
    assert log.events[-1]["kind"] == "end" and log.events[-1]["exit_code"] == 0
    assert "config" in log.metadata and "rigd" in log.metadata


def test_independent_device_over_pty(tmp_path: Path) -> None:
    """Against a device rigd did not write (another beam, ORIENT16 at 250 Hz, random
    mounting and bearing azimuth, faster heading drift) given with --port: the
    same calibrate, climb and ±1° hold."""
    rig = [sys.executable, str(ROOT / "tests" / "independent_rig.py"), "--seed", "20261212"]
    with device(rig) as dev:
        r = rigd(
            "--config",
            "config/rig.toml",
            "--port",
            dev.port,
            "--duration",
            "15",
            "--log-dir",
            str(tmp_path),
        )
    assert r.returncode == 0, r.stderr[-2000:]
    log = read_log(only_log(tmp_path))
    assert abs(log.counts["/rigd/cycle"] - 15 * 200) <= 0.01 * 15 * 200
    assert not log.faults()
    assert log.hold_error_deg(after_s=5.0, target_deg=90.0) < 1.0
    assert log.metadata["rigd"]["port"] == dev.port


def run_until_state(tmp_path: Path, state: str, signals: list[int]) -> tuple[int, list[str]]:
    """Run the daemon on the built-in rig; once it logs ``state``, send ``signals``
    one at a time, each after the daemon has logged the one before (the kernel
    merges a signal sent while the same one is still pending)."""
    import json

    proc = subprocess.Popen(
        [*RIGD, "--log-dir", str(tmp_path), "--log-format", "json"],
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        preexec_fn=one_cpu,
    )
    assert proc.stderr is not None
    lines, pending = [], list(signals)
    for line in proc.stderr:
        lines.append(line)
        rec = json.loads(line)
        reached = rec.get("event") == "state" and rec.get("state") == state
        if pending and (reached or (rec.get("event") == "signal" and len(pending) < len(signals))):
            proc.send_signal(pending.pop(0))
        if not pending:
            break
    lines += proc.stderr.readlines()
    return proc.wait(30), lines


def test_two_sigints_disarm_at_once(tmp_path: Path) -> None:
    """A second SIGINT disarms immediately instead of landing."""
    import signal

    code, lines = run_until_state(tmp_path, "RUN", [signal.SIGINT, signal.SIGINT])
    assert code == 0, [line for line in lines if '"fault"' in line]
    log = read_log(only_log(tmp_path))
    last = [e for e in log.events if e["kind"] == "state"][-1]
    assert last["to"] == "DONE" and last["event"] == "kill"
    landing = [c for c in log.cycles if c["state"] == "LANDING"]
    assert len(landing) <= 2


def stall_once_running(tmp_path: Path, whole_group: bool) -> tuple[int, Path]:
    """Run 6 s on the built-in rig; 250 ms into RUN, stop the daemon (and, with
    ``whole_group``, its simulator too, as a stall of the whole machine does)."""
    import json
    import os
    import signal
    import time

    proc = subprocess.Popen(
        [*RIGD, "--duration", "6", "--log-dir", str(tmp_path), "--log-format", "json"],
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        start_new_session=True,
        preexec_fn=one_cpu,
    )
    assert proc.stderr is not None
    for line in proc.stderr:
        if json.loads(line).get("state") == "RUN":
            break
    if whole_group:
        os.killpg(proc.pid, signal.SIGSTOP)
    else:
        os.kill(proc.pid, signal.SIGSTOP)
    time.sleep(0.25)  # allowed: this is the injected stall itself, not a wait for an event
    if whole_group:
        os.killpg(proc.pid, signal.SIGCONT)
    else:
        os.kill(proc.pid, signal.SIGCONT)
    proc.stderr.read()
    return proc.wait(60), only_log(tmp_path)


def test_whole_machine_stall_is_not_a_fault(tmp_path: Path) -> None:
    """Daemon and simulator paused together for 250 ms (what a VM stall does): the
    simulator credits its own pause to its watchdog and the daemon credits its own
    lateness to the frame age, so the run carries on without a FAULT."""
    code, path = stall_once_running(tmp_path, whole_group=True)
    log = read_log(path)
    assert not log.faults(), log.faults()
    assert code == 0
    assert max(c["late"] for c in log.cycles) > 0.2  # the stall did happen


def test_daemon_stall_alone_trips_the_device_watchdog(tmp_path: Path) -> None:
    """The daemon alone stopped for 250 ms: the device's watchdog cuts the motor and
    the daemon, on resuming, latches FAULT instead of carrying on."""
    code, path = stall_once_running(tmp_path, whole_group=False)
    log = read_log(path)
    (fault,) = log.faults()
    assert fault["code"] in ("device_watchdog", "device_disarmed")
    assert code == 3


def test_device_unplugged_latches_link_lost_and_keeps_logging(tmp_path: Path) -> None:
    """The pty closes mid-run (6 s into the device's time, after the arm however
    slowly the daemon starts; before it, a lost link is a reason to wait): FAULT(link
    lost), the daemon stays up in FAULT and keeps logging to the end of the run, the
    log is complete, exit status 3."""
    log, _, _ = faulted_run(tmp_path, ["--close-at", "6"], 9, "link_lost")
    assert log.counts["/rigd/cycle"] == 9 * 200
    assert log.cycles[-1]["state"] == "FAULT"
    assert log.events[-1]["kind"] == "end"


@pytest.mark.parametrize("rate", [[], ["--send-rate"]], ids=["fit", "gyro"])
def test_replay_verify_reproduces_a_real_pty_run(tmp_path: Path, rate: list[str]) -> None:
    """A tip-over run of the real daemon over a real pty, re-executed from its log:
    every command and state reproduced exactly; with a device that sends its rate,
    the gyro's rate and the fused angle too (the run flew on them)."""
    log, _, _ = faulted_run(tmp_path, ["--tip-at", "6", *rate], 10, "axis_tilt")  # after the lift
    assert any("omega_fit" in c for c in log.cycles) is bool(rate)
    r = subprocess.run(
        [*RIGD, "replay", str(only_log(tmp_path)), "--verify"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.strip() == "reproduced 2000 cycles exactly"


def _killed_run(tmp_path: Path, whole_group: bool) -> tuple[float, Path]:
    """Start a 20 s run, SIGKILL it when the second setpoint is commanded (the
    daemon alone, or its whole process group as systemd and the OOM killer's
    group kill do); the kill time in run seconds and the log."""
    import signal

    cfg = tmp_path / "rig.toml"
    cfg.write_text(
        '[serial]\nport = "sim"\n[control]\nprofile = [{t_s = 0.0, setpoint_deg = 90.0},'
        " {t_s = 6.0, setpoint_deg = 60.0}]\n"
    )
    logs = tmp_path / "logs"
    seen: list[float] = []

    def kill(proc: subprocess.Popen[str]) -> None:
        if whole_group:
            os.killpg(proc.pid, signal.SIGKILL)
        else:
            proc.send_signal(signal.SIGKILL)

    def second_setpoint(rec: dict[str, Any]) -> bool:
        hit = rec.get("event") == "setpoint" and round(rec["target_deg"]) == 60
        if hit:
            seen.append(rec["t"])
        return hit

    # run_until waits for the end of the daemon's stderr, which the log writer and
    # the device share: the moment the last of them has exited (the writer, done).
    run_until(
        ["--config", str(cfg), "--duration", "20", "--log-dir", str(logs)],
        second_setpoint,
        kill,
        new_session=True,
    )
    t_kill = seen[0] if seen else None
    assert t_kill is not None
    return t_kill, only_log(logs)


def _replay_json(log: Path) -> dict[str, Any]:
    import json

    r = subprocess.run(
        [*RIGD, "replay", str(log), "--json"], capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)  # type: ignore[no-any-return]


@pytest.mark.parametrize("load", ["quiet", "busy"])
def test_sigkill_of_the_service_loses_at_most_about_a_second(tmp_path: Path, load: str) -> None:
    """SIGKILL of the whole service half-way through a run, on a quiet host and
    beside two busy processes at nice 0 (the log writer, below the daemon, must
    still keep up): replay reports the log as cut and recovers every cycle up to
    about a second before the kill; --salvage writes a complete file that the
    TypeScript reader reads with CRCs on."""
    from test_replay import read_with_typescript

    with busy(0 if load == "quiet" else None):
        t_kill, log = _killed_run(tmp_path, whole_group=True)
    d = _replay_json(log)
    assert not d["file"]["clean"] and "cut" in d["header"]["ended"]
    assert d["file"]["last_t"] >= t_kill - 1.25
    assert d["loop"]["cycles"] > 0
    out = tmp_path / "salvaged.mcap"
    r = subprocess.run(
        [*RIGD, "replay", "--salvage", str(log), str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    ts = read_with_typescript(out)
    assert ts["counts"]["/rigd/cycle"] == d["loop"]["cycles"]


def test_sigkill_of_the_daemon_alone_loses_nothing_written(tmp_path: Path) -> None:
    """SIGKILL of the daemon process only: its log writer, a separate process,
    sees the pipe close and finishes the file. The log is complete, not cut, and
    runs to within a few cycles of the kill."""
    t_kill, log = _killed_run(tmp_path, whole_group=False)
    d = _replay_json(log)
    assert d["file"]["clean"], d["file"]
    assert t_kill - 0.1 <= d["file"]["last_t"] <= t_kill + 0.1
    # Every cycle run is in the file: about one per period (a loaded machine skips a few).
    assert d["loop"]["cycles"] >= 0.95 * d["header"]["duration_s"] * 200


def tuned_step(log_dir: Path, toml: str) -> tuple[dict[str, Any], float]:
    """`rigd experiment step-from-rest` over a pty, measured by `rigd replay`: the
    0→90° step, and over its first 0.8 s the oldest frame a cycle used (s), at the
    cycle's own time, so a late cycle's lateness is in it."""
    r = rigd(
        "experiment",
        "step-from-rest",
        "--config",
        toml,
        "--dwell-s",
        "3",
        "--log-dir",
        str(log_dir),
    )
    assert r.returncode == 0, r.stderr[-2000:]
    log = read_log(only_log(log_dir))
    rep = subprocess.run(
        [*RIGD, "replay", "--json", str(only_log(log_dir))],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert rep.returncode == 0, rep.stderr[-2000:]
    steps = json.loads(rep.stdout)["control"]["steps"]
    (step,) = [s for s in steps if not s["landing"] and s["target_deg"] == 90.0]
    t0 = step["t_start"]
    during = [c for c in log.cycles if t0 <= c["t"] <= t0 + stepcheck.WINDOW_S]
    return step, max(c["frame_age"] for c in during)


@pytest.mark.parametrize("frame_type", ["orient8", "orient16"])
def test_tuned_step_over_pty_flies_the_prediction_its_own_delay_explains(
    tmp_path: Path, frame_type: str
) -> None:
    """The gains `rigd tune` chose (config/sim-tuned.toml), run once by the daemon as
    `rigd experiment step-from-rest` over a pty with either frame type, measured by
    `rigd replay`: the step starts from rest and falls inside the prediction for the
    delay this run measured. The prediction is the range over a frame 0 periods old
    up to the oldest frame the run's step used, rounded up to whole periods (a
    constant delay of that many periods, worse than the run's passing one), with its
    runs through the sensor's noise. A quiet host measures up to 1 to 1.5 periods and is held to the
    tune's own range; a busy one is held to what its measured delay explains, in the
    one run it gets, never skipped. The same step on the simulated clock, where the delay is
    known, must meet the tune's range exactly (tests/test_tune_batch.py)."""
    toml = tmp_path / "tuned.toml"
    text = (ROOT / "config" / "sim-tuned.toml").read_text()
    toml.write_text(text.replace('frame_type = "orient8"', f'frame_type = "{frame_type}"'))
    step, oldest_s = tuned_step(tmp_path / "logs", str(toml))
    periods = max(1, math.ceil(oldest_s / stepcheck.PERIOD_S))
    lo, hi, first_entry = stepcheck.predicted_range(load(toml), str(toml), range(periods + 1))
    missed = stepcheck.misses(step, lo, hi, first_entry)
    assert not missed, (missed, f"frames up to {oldest_s * 1e3:.2f} ms old", lo, hi)


def test_frame_synchronised_mode_holds_and_answers_each_frame_at_once(tmp_path: Path) -> None:
    """`loop.mode = "frame"` against `rigd sim`: a cycle per orientation frame, the
    hold as good as in fixed mode, and each frame's command sent before the next
    frame arrives (at the median). A cycle without a new frame is the watchdog's:
    it came 1.5 periods after the cycle before it, never sooner. How many there are
    is the host's (a busy host delays frames past the watchdog: 80 of 2400 cycles
    beside two busy processes, none on a quiet host), so it is not asserted."""
    toml = tmp_path / "frame.toml"
    text = (ROOT / "config" / "sim.toml").read_text()
    toml.write_text(text.replace("[log]", '[loop]\nmode = "frame"\n\n[log]'))
    r = rigd("--config", str(toml), "--duration", "12", "--log-dir", str(tmp_path))
    assert r.returncode == 0, r.stderr[-2000:]
    log = read_log(only_log(tmp_path))
    assert not log.faults()
    assert log.hold_error_deg(after_s=5.0, target_deg=90.0) < 1.0
    watchdog_s = 1.5 * 0.005
    frameless = [(a, b) for a, b in pairwise(log.cycles) if a["frame_us"] == b["frame_us"]]
    early = [(a["t"], b["t"]) for a, b in frameless if b["t"] - a["t"] < watchdog_s - 2e-6]
    assert not early, early  # the log's times are to 1 µs
    assert len({c["frame_us"] for c in log.cycles}) > 0.5 * len(log.cycles)
    (timing,) = [e for e in log.events if e["kind"] == "timing"]
    assert timing["frame_to_command_us"]["p50"] < 5000 / 2  # well inside one period
    # The port write is part of the cycle's work, each cycle, so at every quantile.
    assert all(timing["write_us"][q] <= timing["work_us"][q] for q in ("p50", "p90", "p99"))
