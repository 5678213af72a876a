"""The fixed-rate loop locked to the device's clock (``loop.mode = "locked"``),
against `rigd sim` over a pty whose MCU clock runs fast, and the frame-waking
loops with a device that sends another frame type than the config says."""

from __future__ import annotations

import subprocess
from itertools import pairwise
from pathlib import Path

import pytest
from ptykit import RIGD, device, rigd, sim

from logcheck import only_log, read_log

# Real pty, real time: the real-time tier (docs/testing.md).
pytestmark = pytest.mark.realtime

ROOT = Path(__file__).resolve().parent.parent
PERIOD_S = 0.005


def _config(tmp_path: Path, mode: str, frame_type: str = "orient8") -> Path:
    toml = tmp_path / f"{mode}.toml"
    toml.write_text(
        f'[serial]\nport = "sim"\nframe_type = "{frame_type}"\n[loop]\nmode = "{mode}"\n'
        "[control]\nsetpoint_deg = 90.0\n"
    )
    return toml


def test_the_locked_loop_follows_a_fast_device_and_replays_exactly(tmp_path: Path) -> None:
    """A device whose clock runs 200 ppm fast, 2 % of its frames lost and 0.2 % of
    its bytes corrupted: the loop locks (the log's stats), reads the device's rate
    (within 100 ppm of 200: the simulator takes its own pauses out of the device's
    time), coasts the lost frames, runs one cycle per frame period (a corrupted
    frame wakes none), answers the frames as they come (each new frame's age when
    its cycle runs, p50 under a quarter of a period), holds, and `rigd replay
    --verify` re-executes the run exactly, lost and corrupted frames included."""
    flags = ["--clock-ppm", "200", "--drop-rate", "0.02", "--corrupt-rate", "0.002"]
    with device(sim(*flags)) as dev:
        r = rigd(
            "--port", dev.port, "--config", str(_config(tmp_path, "locked")),
            "--duration", "16", "--raw", "--log-dir", str(tmp_path),
        )  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    log = read_log(only_log(tmp_path))
    assert not log.faults()
    lock = log.stats[-1]["lock"]
    assert lock["locked"] and abs(lock["ppm"] - 200) < 100, lock
    assert lock["coasted"] >= 0.01 * dev.summary["frames_sent"], (lock, dev.summary)
    assert dev.summary["frames_corrupted"] > 0, dev.summary
    # one cycle per frame period (a late frame's own cycle aside), on a span a stall
    # of the host cannot shorten
    allowed = log.cycles_allowed(PERIOD_S)
    assert len(log.cycles) <= allowed, (len(log.cycles), allowed)
    assert log.hold_error_deg(after_s=6.0, target_deg=90.0) < 1.0
    fresh = [b["frame_age"] for a, b in pairwise(log.cycles) if a["frame_seq"] != b["frame_seq"]]
    fresh.sort()
    assert fresh[len(fresh) // 2] < PERIOD_S / 4, fresh[len(fresh) // 2]
    rep = subprocess.run(
        [*RIGD, "replay", str(only_log(tmp_path)), "--verify"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert rep.returncode == 0, rep.stdout + rep.stderr
    assert rep.stdout.startswith(f"reproduced {len(log.cycles)} cycles exactly"), rep.stdout
    text = subprocess.run(
        [*RIGD, "replay", str(only_log(tmp_path))], capture_output=True, text=True, timeout=120
    )
    assert "frames' clock: locked" in text.stdout, text.stdout


def test_the_frame_loops_wake_on_either_frame_type(tmp_path: Path) -> None:
    """The config says ORIENT16, the device sends the shorter ORIENT8 (the first
    frame's type wins, with a notice): the frame-synchronised loop still runs a
    cycle per frame, not one every second frame as when it waited for as many bytes
    as the configured type's frame has (half the cycles with a new frame). A loaded
    host delivers frames in bursts now and then, one cycle for two, so the bound is
    85 % (measured: 89 % once, with the whole test suite running beside it, in
    1200 cycles)."""
    with device(sim("--frame-type", "orient8")) as dev:
        r = rigd(
            "--port", dev.port, "--config", str(_config(tmp_path, "frame", "orient16")),
            "--duration", "6", "--log-dir", str(tmp_path),
        )  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    log = read_log(only_log(tmp_path))
    seqs = [c["frame_seq"] for c in log.cycles]
    new_frame = sum(1 for a, b in pairwise(seqs) if a != b)
    assert new_frame >= 0.85 * len(log.cycles), (new_frame, len(log.cycles))
