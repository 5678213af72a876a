"""`rigd device-check` over a real pty: it passes on `rigd sim` and on the
reference firmware (`rigd sim --firmware`), and fails on deliberately broken
devices, naming the check that failed."""

from __future__ import annotations

import json
import subprocess
from typing import Any

import pytest
from ptykit import RIGD, device, sim

from conftest import ROOT
from hostload import busy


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
    return [r["name"] for r in results if not r["passed"]]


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
    assert {"watchdog: commands stop → motor off", "MCU clock drift against the host"} <= names


@pytest.mark.realtime
def test_a_fast_devices_drift_is_read_within_100_ppm_beside_busy_processes() -> None:
    """`rigd sim --clock-ppm 200` beside two busy processes: the drift is read off
    the delay's floor, within 100 ppm of 200 (a least-squares line through every
    arrival read a correct device's clock thousands of ppm off under load). Over the
    check's 9 s the floor itself wanders: 10 runs of each device beside two busy
    processes read −58 to +52 ppm for a 0 ppm clock (bench/devicecheck_load.py), so
    20 ppm is not what a single check can promise; the pass limit is ±500 ppm."""
    with busy():
        code, results = check("--clock-ppm", "200")
    (drift,) = [r for r in results if r["name"] == "MCU clock drift against the host"]
    assert abs(float(drift["figure"].split()[0]) - 200) <= 100, drift
    assert code == 0, results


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

    from rigd.devicecheck.checks import floor_slope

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
