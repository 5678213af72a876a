"""`rigd device-check` on a busy host: does it judge the device, not the host?

Plain command, not a test:

    python bench/devicecheck_load.py --repeats 10

Against `rigd sim` (ORIENT8, ORIENT16, ``--clock-ppm 200``) and the reference
firmware (`rigd sim --firmware`), each ``--repeats`` times, with two processes
spinning at nice 0 beside it (tests/hostload.py). The device stands for an MCU and
runs at SCHED_FIFO where the host allows it (tests/ptykit.py). Counts the runs in
which every check passed, lists the checks that failed, and the drift read for the
200 ppm device.

Writes bench/results/devicecheck_load.json.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from collections import Counter
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
from ptykit import RIGD, device, sim  # noqa: E402

from hostload import busy  # noqa: E402

DEVICES = {
    "orient8": (),
    "orient16": ("--frame-type", "orient16"),
    "clock +200 ppm": ("--clock-ppm", "200"),
    "firmware": ("--firmware",),
}


def check(flags: tuple[str, ...]) -> list[dict[str, Any]]:
    with device(sim(*flags)) as dev:
        r = subprocess.run(
            [*RIGD, "device-check", "--port", dev.port, "--yes", "--json"],
            capture_output=True, text=True, timeout=180, cwd=ROOT,
        )  # fmt: skip
    if r.returncode not in (0, 1):
        raise SystemExit(r.stderr)
    results: list[dict[str, Any]] = json.loads(r.stdout)
    return results


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--repeats", type=int, default=10)
    p.add_argument("--procs", type=int, default=None, help="busy processes (default: per CPU)")
    p.add_argument("--out", default=str(ROOT / "bench" / "results" / "devicecheck_load.json"))
    args = p.parse_args()
    out: dict[str, Any] = {"repeats": args.repeats, "devices": {}}
    with busy(args.procs) as pids:
        out["busy_processes"] = len(pids)
        for name, flags in DEVICES.items():
            passed, failures, drift = 0, Counter[str](), []
            for _ in range(args.repeats):
                results = check(flags)
                bad = [r["name"] for r in results if not r["passed"]]
                passed += not bad
                failures.update(bad)
                (d,) = [r for r in results if r["name"] == "MCU clock drift against the host"]
                drift.append(float(d["figure"].split()[0]))
            out["devices"][name] = {
                "all_passed": passed,
                "failed": dict(failures),
                "drift_ppm": drift,
            }
            print(name, json.dumps(out["devices"][name]), file=sys.stderr)
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
