"""`rigd device-check` on a busy host: does it judge the device, not the host?

Plain command, not a test:

    python bench/devicecheck_load.py --repeats 10

Against `rigd sim` (ORIENT8, ORIENT16, ``--clock-ppm 200``) and the reference
firmware (`rigd sim --firmware`), each ``--repeats`` times, with two processes
spinning at nice 0 beside it (tests/hostload.py). The device stands for an MCU and
runs at SCHED_FIFO where the host allows it (tests/ptykit.py). Counts the runs in
which every check passed, lists the checks that failed, the drift read and how many
runs read it within 20 ppm of the device's clock, and how long each check took.
Then two wrong clocks, as many times: −300 ppm (within the check's ±500 ppm, and
must read so) and +700 ppm (must fail the drift check and nothing else).

Writes bench/results/devicecheck_load.json.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
from ptykit import RIGD, device, sim  # noqa: E402

from hostload import busy  # noqa: E402
from rigd.devicecheck.checks import DRIFT_CHECK as DRIFT  # noqa: E402

WITHIN_PPM = 20.0  # issue 26: +200 ppm read within 20 ppm beside two busy processes
# name → (sim flags, the device's true clock in ppm)
DEVICES: dict[str, tuple[tuple[str, ...], float]] = {
    "orient8": ((), 0.0),
    "orient16": (("--frame-type", "orient16"), 0.0),
    "clock +200 ppm": (("--clock-ppm", "200"), 200.0),
    "firmware": (("--firmware",), 0.0),
}
WRONG_CLOCKS: dict[str, tuple[tuple[str, ...], float]] = {
    "clock -300 ppm": (("--clock-ppm", "-300"), -300.0),
    "clock +700 ppm": (("--clock-ppm", "700"), 700.0),
}


def check(flags: tuple[str, ...]) -> tuple[list[dict[str, Any]], float]:
    """One device check against a fresh device; its results and how long it took."""
    with device(sim(*flags)) as dev:
        t0 = time.monotonic()
        r = subprocess.run(
            [*RIGD, "device-check", "--port", dev.port, "--yes", "--json"],
            capture_output=True, text=True, timeout=180, cwd=ROOT,
        )  # fmt: skip
        took_s = time.monotonic() - t0
    if r.returncode not in (0, 1):
        raise SystemExit(r.stderr)
    results: list[dict[str, Any]] = json.loads(r.stdout)
    return results, took_s


def device_runs(flags: tuple[str, ...], clock_ppm: float, repeats: int) -> dict[str, Any]:
    passed, failures, drift, took = 0, Counter[str](), [], []
    figures: list[str] = []  # what each failed check read, to tell why
    for _ in range(repeats):
        results, took_s = check(flags)
        bad = [r["name"] for r in results if not r["ok"]]
        passed += not bad
        failures.update(bad)
        figures += [f"{r['name']}: {r['figure']}" for r in results if not r["passed"]]
        (d,) = [r for r in results if r["name"] == DRIFT]
        drift.append(float(d["figure"].split()[0]))
        took.append(round(took_s, 1))
    return {
        "all_passed": passed,
        "failed": dict(failures),
        "failed_figures": figures,
        "drift_ppm": drift,
        "clock_ppm": clock_ppm,
        f"drift_within_{WITHIN_PPM:.0f}_ppm": sum(abs(x - clock_ppm) <= WITHIN_PPM for x in drift),
        "check_s": took,
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--repeats", type=int, default=10)
    p.add_argument("--procs", type=int, default=None, help="busy processes (default: per CPU)")
    p.add_argument("--out", default=str(ROOT / "bench" / "results" / "devicecheck_load.json"))
    args = p.parse_args()
    out: dict[str, Any] = {
        "repeats": args.repeats,
        "estimator": "the lower convex hull's edge above the mean time (Moon, Skelly & "
        "Towsley) over every frame of the check: 10 s of heartbeat, the device rules, "
        "10 s of heartbeat; a clock that stood still is read between its stops",
        "devices": {},
        "wrong_clocks": {},
    }
    # the host's 1-minute load at start and end: the busy processes, the check and
    # its device make about 2.2; more is someone else's work beside the measurement
    out["load_average"] = [round(os.getloadavg()[0], 2)]
    with busy(args.procs) as pids:
        out["busy_processes"] = len(pids)
        for group, devices in (("devices", DEVICES), ("wrong_clocks", WRONG_CLOCKS)):
            for name, (flags, clock_ppm) in devices.items():
                out[group][name] = device_runs(flags, clock_ppm, args.repeats)
                print(name, json.dumps(out[group][name]), file=sys.stderr)
    out["load_average"].append(round(os.getloadavg()[0], 2))
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
