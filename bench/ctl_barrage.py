"""Does a barrage on the control socket move the loop's timing? Plain command, not a test:

    python bench/ctl_barrage.py                       # 3 × 30 s per scenario at 500 Hz
    python bench/ctl_barrage.py --duration 60 --repeats 5

The daemon's loop as in bench/loop_timing.py (rigd's pacer, `rigd sim` on a pty,
MCAP on, a canary on each CPU), serving its control socket, in three scenarios:

- ``quiet``: the socket served, nobody connected (the baseline of the same run);
- ``barrage``: 3 clients sending bad requests as fast as the server answers
  them, at the default ``[ctl] requests_per_s = 50`` (so at most 150 a second);
- ``flood``: the same with ``requests_per_s = 5000``: the per-request cost,
  with nothing slowing the senders but the one-request-per-loop-pass rule.

The barrage runs in a process of its own (its CPU is not the daemon's). Figures
are stall-excluded, medians of the repeats. Writes bench/results/ctl_barrage.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import loop_timing  # noqa: E402  (the bench's own loop machinery, beside this file)

RATE_HZ = 500.0
SCENARIOS = {"quiet": (0, 50.0), "barrage": (3, 50.0), "flood": (3, 5000.0)}
BARRAGE = """
import asyncio, os, sys
path, clients = sys.argv[1], int(sys.argv[2])
LINES = [b"nope\\n", b'{"cmd": "arm"}\\n', b'{"cmd": "setpoint", "deg": 999}\\n', b"[]\\n"]

async def client(stop):
    while not os.path.exists(path):
        await asyncio.sleep(0.01)
    reader, writer = await asyncio.open_unix_connection(path)
    n = 0
    while not stop.is_set():
        writer.write(LINES[n % len(LINES)])
        if not await reader.readline():
            break
        n += 1
    return n

async def main():
    stop = asyncio.Event()
    asyncio.get_running_loop().add_reader(sys.stdin, stop.set)
    counts = await asyncio.gather(*(client(stop) for _ in range(clients)))
    print(sum(counts))

asyncio.run(main())
"""


def one(scenario: str, duration_s: float) -> dict[str, Any]:
    clients, per_s = SCENARIOS[scenario]
    with tempfile.TemporaryDirectory(prefix="rigd-") as where:
        sock = Path(where) / "c.sock"
        extra = f'[ctl]\nsocket = "{sock}"\nrequests_per_s = {per_s}\n'
        barrage = None
        if clients:
            barrage = subprocess.Popen(
                [sys.executable, "-c", BARRAGE, str(sock), str(clients)],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                text=True,
            )
        try:
            run = loop_timing.one("rigd", RATE_HZ, duration_s, extra)
        finally:
            answered = 0
            if barrage is not None:
                out, _ = barrage.communicate("", timeout=30)
                answered = int(out.strip() or 0)
    run["scenario"] = scenario
    run["ctl_requests_answered_per_s"] = round(answered / run["wall_s"], 1)
    return run


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=30.0)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--one", metavar="SCENARIO", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.one:
        print(json.dumps(one(args.one, args.duration)))
        return
    out: dict[str, Any] = {
        "rate_hz": RATE_HZ,
        "duration_s": args.duration,
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, {platform.platform()}, "
        f"Python {platform.python_version()}",
        "command": f"python bench/ctl_barrage.py --duration {args.duration:g} "
        f"--repeats {args.repeats}",
    }
    # Interleaved (quiet, barrage, flood, quiet, ...): a slow spell of the machine
    # then falls on every scenario alike.
    runs: dict[str, list[dict[str, Any]]] = {s: [] for s in SCENARIOS}
    for _ in range(args.repeats):
        for scenario in SCENARIOS:
            cmd = [sys.executable, __file__, "--one", scenario, "--duration", str(args.duration)]
            res = subprocess.run(cmd, capture_output=True, text=True, check=True)
            runs[scenario].append(json.loads(res.stdout.strip().splitlines()[-1]))
    for scenario, its in runs.items():
        med = loop_timing._median_runs(its)
        out[scenario] = {"median_of_runs": med, "runs": its}
        m = med["outside_stalls"]
        print(
            f"{scenario:8} lateness p50 {m['lateness_us']['p50']} p99 {m['lateness_us']['p99']} "
            f"µs, missed {m['missed_deadlines']}, CPU {med['cpu_pct_of_one_core']} %, "
            f"ctl requests answered {med['ctl_requests_answered_per_s']}/s",
            flush=True,
        )
    quiet = out["quiet"]["median_of_runs"]["outside_stalls"]["lateness_us"]["p99"]
    for scenario in ("barrage", "flood"):
        p99 = out[scenario]["median_of_runs"]["outside_stalls"]["lateness_us"]["p99"]
        out[scenario]["p99_vs_quiet"] = round(p99 / quiet, 2) if quiet else None
    (HERE / "results" / "ctl_barrage.json").write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
