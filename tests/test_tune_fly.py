"""`rigd tune --fly` on the simulated rig over a pty, as a user runs it: a good
candidate is written; a bad one is aborted inside its envelope, lands on the
config's gains and leaves the file as it was; a stand that cannot hold is refused."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import orjson
import pytest

from conftest import ROOT
from rigd.replay.mcapscan import McapScan

GOOD = "kp=0.43035,ki=1.15105,kd=0.06808,d_filter_hz=53.48393,i_band_deg=7.72397"
BAD = "kp=1.7214,ki=4.6042,kd=0.27232,d_filter_hz=53.48393,i_band_deg=7.72397"  # kp, ki, kd × 4


def _config(tmp_path: Path, extra: str = "") -> Path:
    text = (ROOT / "config" / "sim-trajectory.toml").read_text()
    text = text.replace('dir = "logs"', f'dir = "{tmp_path / "logs"}"') + extra
    path = tmp_path / "rig.toml"
    path.write_text(text)
    return path


def _tune_fly(cfg: Path, candidate: str) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "rigd", "tune", "--config", str(cfg), "--fly"]
    return subprocess.run(
        [*cmd, "--candidate", candidate], capture_output=True, text=True, timeout=300
    )


def _cycles(tmp_path: Path) -> list[dict[str, object]]:
    (log,) = (tmp_path / "logs").glob("*.mcap")
    return [orjson.loads(data) for _, _, data in McapScan(log, ["/rigd/cycle"])]


@pytest.mark.realtime
def test_a_good_candidate_is_flown_as_predicted_and_written(tmp_path: Path) -> None:
    cfg = _config(tmp_path)
    run = _tune_fly(cfg, GOOD)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "step up: measured" in run.stdout and "step down: measured" in run.stdout
    assert "wrote the gains" in run.stdout
    assert run.stdout.count(" ok") >= 2
    assert "# rigd tune" in cfg.read_text()


@pytest.mark.realtime
def test_a_bad_candidate_is_aborted_in_its_envelope_and_lands_on_the_old_gains(
    tmp_path: Path,
) -> None:
    """The tuned gains × 4: the angle leaves the envelope during the step up; from
    the next cycle the config's gains fly again, the run lands (DONE, no fault), the
    crossed bound is named, and the file is byte for byte what it was."""
    cfg = _config(tmp_path)
    before = cfg.read_bytes()
    run = _tune_fly(cfg, BAD)
    assert run.returncode == 1, run.stdout + run.stderr
    (aborted,) = [line for line in run.stdout.splitlines() if line.startswith("aborted:")]
    assert "crossed the envelope's" in aborted and "bound" in aborted
    assert "back on the config's gains, landed" in aborted
    assert cfg.read_bytes() == before
    cycles = _cycles(tmp_path)
    assert cycles[-1]["state"] == "DONE" and all(c["state"] != "FAULT" for c in cycles)
    assert any(c["state"] == "LANDING" for c in cycles)


@pytest.mark.realtime
def test_a_stand_that_cannot_hold_is_refused_before_any_candidate(tmp_path: Path) -> None:
    """The config's own gains have no integrator and a weak P, and the beam is 40 %
    heavier than its model: it hangs several degrees below its setpoint, so the
    flight is refused before the candidate flies, and nothing is written."""
    extra = "\n[sim.plant]\nmass_kg = 0.2534\n"
    cfg = _config(tmp_path, extra)
    text = cfg.read_text().replace("ki = 1.15105", "ki = 0.0").replace("kp = 0.43035", "kp = 0.1")
    cfg.write_text(text)
    before = cfg.read_bytes()
    run = _tune_fly(cfg, GOOD)
    assert run.returncode == 1, run.stdout + run.stderr
    assert "refused: the stand does not hold its setpoint" in run.stdout
    assert cfg.read_bytes() == before
    worst = max(
        abs(math.degrees(c["theta"] - c["setpoint"]))  # type: ignore[operator]
        for c in _cycles(tmp_path)
        if c["state"] == "RUN" and c["setpoint"] is not None
    )
    assert worst > 5.0


def test_a_candidate_out_of_bounds_is_one_line_and_exit_2_before_anything_flies(
    tmp_path: Path,
) -> None:
    """The cycle would fall back to the config's gains on it (it must not raise
    mid-flight), and the flight would then judge the wrong gains: so it is refused
    at once, naming the key."""
    cfg = _config(tmp_path)
    run = _tune_fly(cfg, "kp=500")
    assert run.returncode == 2
    assert run.stderr.strip().splitlines()[-1] == (
        "rigd tune: --candidate: kp: Input should be less than or equal to 100"
    )
    assert not (tmp_path / "logs").exists()
