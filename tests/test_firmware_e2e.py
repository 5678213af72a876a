"""The real daemon, unchanged, against the reference firmware over a pty
(`rigd sim --firmware`): the firmware runs in the MicroPython unix port on its
simulated board, and rigd's angle is the firmware's own fusion of synthetic
MPU6050 readings."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import termios
import tty
from pathlib import Path

import pytest
from ptykit import Daemon, Notify, device, holding, rigd, sim

from conftest import ROOT
from logcheck import only_log, read_log
from rigd.core.protocol import Decoder, Status, encode_command

SIM = sim("--firmware", "--frame-type", "orient16")


def config(tmp_path: Path) -> Path:
    cfg = tmp_path / "rig.toml"
    cfg.write_text('[serial]\nframe_type = "orient16"\n[control]\nsetpoint_deg = 90.0\n')
    return cfg


@pytest.mark.realtime
def test_calibrate_hold_90_and_land_on_the_reference_firmware(tmp_path: Path) -> None:
    """Calibrate, lift, hold 90° within ±1° for 10 s, land, exit 0."""
    logs = tmp_path / "logs"
    with device(SIM) as dev:
        r = rigd("--port", dev.port, "--config", str(config(tmp_path)), "--duration", "20",
                 "--log-dir", str(logs))  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    log = read_log(only_log(logs))
    assert not log.faults()
    run = [c for c in log.cycles if c["state"] == "RUN"]
    t0 = run[0]["t"] + 3.0  # the climb's transient over
    held = [c for c in run if t0 <= c["t"] < t0 + 10.0]
    # 10 s at 200 Hz: each deadline ran a cycle or was counted missed (a stalled host
    # misses some; that is the host's, and counted, never silent).
    missed = [s["missed_deadlines"] for s in log.stats if t0 - 1.0 <= s["t"] <= t0 + 11.0]
    assert len(held) + (missed[-1] - missed[0]) >= 1990, (len(held), missed)
    assert max(abs(math.degrees(c["theta"]) - 90.0) for c in held) <= 1.0
    states = [e["to"] for e in log.events if e["kind"] == "state"]
    assert states[-2:] == ["LANDING", "DONE"], states
    s = dev.summary  # the firmware's own counters
    assert s["crc_errors"] == 0 and s["sensor_fault"] is None and s["watchdog_trips"] == 0


def open_flushed(port: str) -> int:
    """The pty, raw as a serial port is opened (the daemon's close may have left
    it otherwise), without what the firmware wrote while nobody read it (a full
    buffer of old frames)."""
    fd = os.open(port, os.O_RDWR | os.O_NOCTTY)
    tty.setraw(fd)
    termios.tcflush(fd, termios.TCIFLUSH)
    return fd


def command_for(fd: int, decoder: Decoder, throttle: int, n: int, seq: list[int]) -> list[Status]:
    """``n`` commands, each after the firmware's next bytes (its frames pace the
    host); every STATUS that came meanwhile."""
    got: list[Status] = []
    for _ in range(n):
        os.write(fd, encode_command(seq[0] & 0xFF, throttle, True))
        seq[0] += 1
        got += [f for f in decoder.feed(os.read(fd, 4096)) if isinstance(f, Status)]
    return got


@pytest.mark.realtime
def test_sigstop_cuts_the_motor_and_only_a_throttle_0_rearm_restarts_it(tmp_path: Path) -> None:
    """The daemon SIGSTOPped while holding: the modelled motor stops within 120 ms
    of the last byte; the daemon, resumed, latches FAULT (it never re-arms by
    itself). Then a host on the same pty: a throttle with ARM is ignored, the
    re-arm handshake at throttle 0 is honoured, and only then the motor runs."""
    logs = tmp_path / "logs"
    # 30 s, though the fault ends the run within seconds: on a busy host the RUN line
    # reached the test after an 8 s run had landed, and the SIGSTOP found no daemon
    with device(SIM) as dev, Notify() as notify:
        args = ["--port", dev.port, "--config", str(config(tmp_path)), "--duration", "30",
                "--log-dir", str(logs), "--log-format", "json"]  # fmt: skip
        with Daemon(args, env={"NOTIFY_SOCKET": notify.name}) as daemon:
            # Stopped while holding, not as RUN begins: the climb's overshoot
            # commands throttle 0 for 0.1 s there, and that stop (the link not
            # quiet) was once taken for the watchdog's, the daemon resumed unharmed.
            notify.wait_for(holding(90.0, 3.0))
            os.kill(daemon.proc.pid, signal.SIGSTOP)
            cut = dev.wait_for_motor(on=False)  # the firmware's watchdog, while stopped
            while cut["quiet_ms"] < 50.0:  # passing the climb's stop, commanded at a live link
                cut = dev.wait_for_motor(on=False)
            os.kill(daemon.proc.pid, signal.SIGCONT)
            assert daemon.wait() == 3
        # from the last byte the firmware read (the gate counts from the loop
        # iteration that read it, a few µs earlier): 100 ms, plus up to a period
        assert 95.0 <= cut["quiet_ms"] <= 120.0, cut
        (fault,) = read_log(only_log(logs)).faults()
        assert fault["code"] in ("device_watchdog", "device_disarmed")
        # the daemon is gone, the firmware still runs: the host is the test now
        fd = open_flushed(dev.port)
        try:
            decoder, seq = Decoder(), [0]
            ignored = command_for(fd, decoder, 3000, 60, seq)
            assert ignored and not any(s.armed or s.throttle_applied for s in ignored), ignored
            rearmed = command_for(fd, decoder, 0, 60, seq)
            assert any(s.armed for s in rearmed), rearmed[-3:]
            running = command_for(fd, decoder, 3000, 30, seq)
            assert running[-1].armed and running[-1].throttle_applied == 3000, running[-3:]
            again = dev.wait_for_motor(on=True)
        finally:
            os.close(fd)
    assert again["t_s"] > cut["t_s"]
    between = [m for m in dev.motor_lines if cut["t_s"] < m["t_s"] < again["t_s"]]
    assert not between, between


def test_a_missing_interpreter_names_the_extra(tmp_path: Path) -> None:
    """rigd from a Python whose directory has no micropython, nor has PATH: one
    line naming the extra, exit 2."""
    base = Path(sys.base_prefix) / "bin" / "python3"
    site = [p for p in sys.path if p.endswith("site-packages")]
    env = {**os.environ, "PATH": str(tmp_path), "PYTHONPATH": os.pathsep.join([str(ROOT), *site])}
    r = subprocess.run([str(base), "-m", "rigd", "sim", "--firmware"], capture_output=True,
                       text=True, env=env, cwd=tmp_path, timeout=60)  # fmt: skip
    assert r.returncode == 2 and "rigd[firmware]" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
