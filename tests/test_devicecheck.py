"""`rigd device-check` over a real pty: it passes on `rigd sim` and on the
reference firmware (`rigd sim --firmware`), and fails on deliberately broken
devices, naming the check that failed."""

from __future__ import annotations

import json
import re
import subprocess
import time
from pathlib import Path
from typing import Any

import pytest
from ptykit import RIGD, device, sim

from conftest import ROOT
from hostload import busy
from rigd.devicecheck import procedure
from rigd.devicecheck.checks import DRIFT_CHECK as DRIFT
from rigd.devicecheck.checks import WATCHDOG_CHECK
from rigd.devicecheck.rate import RATE_CHECK, REST_CHECK
from rigd.devicecheck.session import Session


def check(*sim_flags: str) -> tuple[int, list[dict[str, Any]]]:
    with device(sim(*sim_flags)) as dev:
        r = subprocess.run(
            [*RIGD, "device-check", "--port", dev.port, "--yes", "--json"],
            capture_output=True,
            text=True,
            timeout=120,
            cwd=ROOT,
        )
    assert r.returncode in (0, 1), r.stderr
    return r.returncode, json.loads(r.stdout)


def failed(results: list[dict[str, Any]]) -> list[str]:
    """The checks the device failed (a failed warning is not one)."""
    return [r["name"] for r in results if not r["ok"]]


@pytest.mark.realtime
@pytest.mark.parametrize("load", ["quiet", "busy"])
@pytest.mark.parametrize("flags", [(), ("--frame-type", "orient16"), ("--firmware",)])
def test_a_conforming_device_passes_every_check(flags: tuple[str, ...], load: str) -> None:
    """On a quiet host, and beside two busy processes at nice 0 (one per core, as a
    build takes them): a correct device is judged correct either way. The device,
    an MCU's stand-in, runs at real-time priority where the host allows it."""
    with busy(0 if load == "quiet" else None):
        code, results = check(*flags)
    assert failed(results) == [] and code == 0, results
    names = {r["name"] for r in results}
    assert {"watchdog: commands stop → motor off", DRIFT} <= names


@pytest.mark.realtime
@pytest.mark.parametrize("clock_ppm", [200, -300, 700])
def test_a_clocks_drift_is_read_within_20_ppm_beside_busy_processes(clock_ppm: int) -> None:
    """`rigd sim --clock-ppm` beside two busy processes: the drift is read off the
    delay's floor over the whole check (22 s), within 20 ppm of the device's clock,
    so a wrong clock reads wrong, and +700 ppm fails the drift check (±500 ppm) and
    nothing else. Twenty runs of each beside two busy processes
    (bench/devicecheck_load.py) read +200 ppm at 197 to 210, −300 at −305 to −297,
    +700 at 693 to 705; over the check's former 7 s, +200 read 189 to 226."""
    with busy():
        code, results = check("--clock-ppm", str(clock_ppm))
    (drift,) = [r for r in results if r["name"] == DRIFT]
    assert abs(float(drift["figure"].split()[0]) - clock_ppm) <= 20, drift
    assert failed(results) == ([] if abs(clock_ppm) <= 500 else [DRIFT]), results
    assert code == (0 if abs(clock_ppm) <= 500 else 1)


def stalled_at_the_watchdog(*sim_flags: str) -> dict[str, str | bool]:
    """The check run here, its process stalled 250 ms as the watchdog's trial
    begins (the commands have stopped, nobody reads): the watchdog's result."""

    def progress(phase: str) -> None:
        if phase == "the watchdog":
            time.sleep(0.25)  # allowed: this is the injected stall itself, not a wait

    with device(sim(*sim_flags)) as dev:
        session = Session(dev.port)
        try:
            results = procedure.run(session, progress)
        finally:
            session.close()
    (wd,) = [r.as_dict() for r in results if r.name == WATCHDOG_CHECK]
    return wd


@pytest.mark.realtime
def test_a_host_that_stalled_in_the_watchdog_trial_does_not_fail_the_device() -> None:
    """The STATUS saying "off" is read about 250 ms after the last command (whatever
    it waited for on the wire), against a bound of 155 ms: the host's part, read off
    the frames' delay, is taken out, and the device passes on its own time."""
    wd = stalled_at_the_watchdog()
    assert wd["passed"], wd
    wire_ms, own_ms, host_ms = (float(w) for w in re.findall(r"\d+", str(wd["figure"]))[:3])
    assert wire_ms >= 250 and host_ms >= 95 and own_ms <= 155, wd


@pytest.mark.realtime
def test_a_slow_watchdog_fails_however_late_the_host_read(tmp_path: Path) -> None:
    """A device that cuts the motor after 200 ms fails, with the same stall: only
    what the host added is taken out."""
    cfg = tmp_path / "slow.toml"
    cfg.write_text(
        (ROOT / "config" / "sim.toml")
        .read_text()
        .replace("watchdog_ms = 100.0", "watchdog_ms = 200.0")
    )
    wd = stalled_at_the_watchdog("--config", str(cfg))
    assert not wd["passed"], wd


@pytest.mark.realtime
@pytest.mark.parametrize("flags", [("--send-rate",), ("--firmware", "--send-rate")])
def test_a_device_that_sends_its_rate_passes_with_the_rate_judged(flags: tuple[str, ...]) -> None:
    """`rigd sim` and the reference firmware, with the rate in their frames: the
    rate's two checks are there and pass on their own (not as a warning); the beam
    turns in the check's own phases (3 % lifts the seed's beam to about 18°).
    Measured: scale +0.999 both, direction 1.0–1.2° off (median)."""
    code, results = check(*flags)
    assert failed(results) == [] and code == 0, results
    judged = {r["name"]: r for r in results if r["name"] in (RATE_CHECK, REST_CHECK)}
    assert len(judged) == 2 and all(r["passed"] for r in judged.values()), judged


@pytest.mark.realtime
@pytest.mark.parametrize("scale", ["-1", "0.5"])
def test_a_rate_of_the_wrong_sign_or_scale_fails_naming_the_check(scale: str) -> None:
    code, results = check("--send-rate", "--rate-scale", scale)
    assert code == 1 and failed(results) == [RATE_CHECK], results


@pytest.mark.realtime
def test_a_device_without_a_watchdog_fails_the_watchdog_check() -> None:
    code, results = check("--no-watchdog")
    assert code == 1
    assert "watchdog: commands stop → motor off" in failed(results)


@pytest.mark.realtime
def test_a_device_that_arms_at_any_throttle_fails_the_rearm_check() -> None:
    code, results = check("--arm-any-throttle")
    assert code == 1
    assert "ARM at 3 % while disarmed is refused" in failed(results)


def test_it_asks_for_the_propeller_to_be_off() -> None:
    """Without --yes and without a terminal to ask on: one line, exit 2, and the
    port is never opened."""
    r = subprocess.run(
        [*RIGD, "device-check", "--port", "/dev/null"],
        capture_output=True,
        text=True,
        stdin=subprocess.DEVNULL,
        timeout=60,
    )
    assert r.returncode == 2 and "--yes" in r.stderr and len(r.stderr.splitlines()) == 1


def test_a_device_that_says_it_overruns_fails_the_overrun_check() -> None:
    """STATUS bit 3 in more than one STATUS in twenty fails the check; a device that
    never sets it (rigd sim does not count overruns) passes."""
    from rigd.core.protocol import Status
    from rigd.devicecheck.checks import device_overruns
    from rigd.devicecheck.session import Recording

    def rec(late_every: int) -> Recording:
        r = Recording()
        r.status = [
            (k * 0.05, Status(k, 0x08 if k % late_every == 0 else 0, 0)) for k in range(1, 101)
        ]
        return r

    assert device_overruns(rec(50)).passed  # 2 of 100
    bad = device_overruns(rec(10))  # 10 of 100
    assert not bad.passed and bad.figure == "in 10 of 100 STATUS"


def test_the_clock_drift_is_read_off_the_delay_floor_not_through_late_arrivals() -> None:
    """A device 200 ppm fast, its frames delayed by a busy host (an exponential tail,
    and two 0.3 s stalls that deliver their frames at once): the floor of the delay
    gives the drift within 5 ppm; a least-squares line through every arrival (what
    the check did before) is thousands of ppm off."""
    import numpy as np

    from rigd.devicecheck.clock import floor_slope

    rng = np.random.default_rng(1)
    mcu_s = np.arange(1600) * 0.005
    delay_s = 0.0002 + rng.exponential(0.0003, mcu_s.size)
    for start in (1200, 1500):
        delay_s[start : start + 60] += (60 - np.arange(60)) * 0.005
    host_s = 1000.0 + mcu_s / (1 + 200e-6) + delay_s

    drift = (1 / (1 + floor_slope(mcu_s, host_s - mcu_s)) - 1) * 1e6
    assert abs(drift - 200) < 5
    lsq = (1 / float(np.polyfit(mcu_s, host_s, 1)[0]) - 1) * 1e6
    assert abs(lsq - 200) > 1000


def test_a_wandering_floor_moves_the_drift_by_at_most_twice_its_wander_over_the_span() -> None:
    """The delay's floor steps by up to W = 150 µs, for 0.5 to 3 s at a time, as the
    simulated device's own latency did beside busy processes: the drift read stays
    within 2 W over the span of the truth (the floor's line lies under every frame
    and highest at the mean time), so the check's 22 s hold a 200 ppm clock within
    14 ppm where its former 7 s allowed 43."""
    import numpy as np

    from rigd.devicecheck.clock import floor_slope

    wander_s, period_s = 150e-6, 0.005
    for seed in range(20):
        rng = np.random.default_rng(seed)
        for span_s in (7.0, 22.0):
            mcu_s = np.arange(round(span_s / period_s)) * period_s
            edges = np.cumsum(rng.uniform(0.5, 3.0, 50))
            floor_s = rng.uniform(0, wander_s, 51)[np.searchsorted(edges, mcu_s)]
            delay_s = 0.0002 + floor_s + rng.exponential(0.0003, mcu_s.size)
            host_s = 50.0 + mcu_s / (1 + 200e-6) + delay_s
            drift = (1 / (1 + floor_slope(mcu_s, host_s - mcu_s)) - 1) * 1e6
            # 10 µs: how far above the floor the soonest frame of a stretch may be
            assert abs(drift - 200) <= 2 * (wander_s + 10e-6) / span_s * 1e6, (seed, span_s)


def test_a_clock_that_stands_still_in_the_hosts_stalls_is_read_between_its_stops() -> None:
    """rigd sim and the firmware's board take a stall of theirs over 20 ms out of the
    device's time: its clock stands still while the host's runs on, and host − MCU
    steps up for good (a +700 ppm device read −9744 ppm, with 154 ms of such stops in
    22 s beside two busy processes). The check finds each stop, none where the host
    was late to read (the frames that waited come in at once), and reads the drift
    between them; one line through all of it is thousands of ppm off."""
    import numpy as np

    from rigd.devicecheck.clock import clock_stops, drift_ppm, floor_slope

    rng = np.random.default_rng(3)
    mcu_s = np.arange(4400) * 0.005
    host_s = 10.0 + mcu_s / (1 + 700e-6) + 0.0002 + rng.exponential(0.0003, mcu_s.size)
    for k, stood_s in ((1000, 0.020), (2000, 0.050), (3000, 0.080)):
        host_s[k:] += stood_s
    read_s = host_s[1487] + 0.060  # the host reads nothing for 60 ms, then all at once
    host_s[1488:1500] = np.maximum(host_s[1488:1500], read_s)

    stops = clock_stops(host_s, mcu_s)
    assert [k for k, _ in stops] == [1000, 2000, 3000]
    assert np.allclose([dt for _, dt in stops], [0.020, 0.050, 0.080], atol=0.001)
    drift, _ = drift_ppm(host_s, mcu_s)
    assert abs(drift - 700) < 5
    one_line = (1 / (1 + floor_slope(mcu_s, host_s - mcu_s)) - 1) * 1e6
    assert abs(one_line - 700) > 1000


def _frames(mcu_us: list[int]) -> Any:
    from rigd.core.protocol import FrameType, Orientation
    from rigd.devicecheck.session import Recording

    rec = Recording()
    eye = (16384, 0, 0, 0, 16384, 0, 0, 0, 16384)
    rec.frames = [
        (t / 1e6 + 0.0003, Orientation(k % 256, t % (1 << 32), eye, FrameType.ORIENT16))
        for k, t in enumerate(mcu_us)
    ]
    return rec


def test_a_soft_timed_devices_jitter_is_a_warning_with_its_cost_and_a_long_gap_fails() -> None:
    """A MicroPython-like loop (sampled late by |N(0, 0.8 ms)|, a 5 ms pause every 2
    s) at 200 Hz: its p99 jitter (≈ 2 ms) is past a quarter period, which costs
    the locked loop's margin, not safety: a warning, and the device passes. Its
    frames 150 ms apart (past safety.stale_ms) would fault the daemon: a failure."""
    import numpy as np

    from rigd.devicecheck.checks import frame_timing

    rng = np.random.default_rng(3)
    due = np.arange(2000) * 5000
    late = np.abs(rng.normal(0, 800, due.size))
    late[::400] += 5000
    soft = frame_timing(_frames([int(t) for t in due + late]))
    by_name = {c.name: c for c in soft}
    jitter = by_name["frame jitter (MCU clock, p99)"]
    assert not jitter.passed and jitter.warning and jitter.ok, jitter
    assert "locked loop" in jitter.figure
    assert all(c.ok for c in soft), soft

    gap = due.copy()
    gap[1000:] += 150_000
    stalled = {c.name: c for c in frame_timing(_frames([int(t) for t in gap]))}
    longest = stalled["longest gap between frames (MCU clock)"]
    assert not longest.ok and longest.figure == "155.0 ms", longest


@pytest.mark.realtime
def test_a_soft_timed_usb_device_passes_with_a_jitter_warning(tmp_path: Any) -> None:
    """`rigd sim` with a MicroPython-like loop's timing (sampled late by |N(0, 0.8
    ms)|, a 5 ms pause every 2 s) over USB-CDC: rigd flies it (the locked loop
    against it: docs/performance.md), so the check passes, its frame jitter a
    warning with the figure; it used to fail the device on that jitter."""
    toml = tmp_path / "soft.toml"
    toml.write_text(
        "[sim.timing]\nsample_jitter_us = 800.0\npause_every_s = 2.0\npause_ms = 5.0\n"
        'transport = "usb"\n'
    )
    code, results = check("--config", str(toml))
    assert failed(results) == [] and code == 0, results
    (jitter,) = [r for r in results if r["name"] == "frame jitter (MCU clock, p99)"]
    assert not jitter["passed"] and jitter["warning"], jitter
