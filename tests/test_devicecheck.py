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


@pytest.mark.parametrize("flags", [(), ("--frame-type", "orient16"), ("--firmware",)])
def test_a_conforming_device_passes_every_check(flags: tuple[str, ...]) -> None:
    code, results = check(*flags)
    assert failed(results) == [] and code == 0, results
    names = {r["name"] for r in results}
    assert {"watchdog: commands stop → motor off", "MCU clock drift against the host"} <= names


def test_a_device_without_a_watchdog_fails_the_watchdog_check() -> None:
    code, results = check("--no-watchdog")
    assert code == 1
    assert "watchdog: commands stop → motor off" in failed(results)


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
