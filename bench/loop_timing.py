"""How well the daemon's loop keeps time, against the naive loops, over a real pty.

Plain command, not a test:

    python bench/loop_timing.py                  # 60 s per run, 200/500/1000 Hz
    python bench/loop_timing.py --duration 20 --rates 500 --repeats 3

For each rate, three loops do exactly the same work (the daemon's run loop:
``Runner.tick`` against `rigd sim` on a pty, MCAP logging on) and differ only in
how they wake: rigd's pacer (timerfd on absolute deadlines), ``loop.call_at`` on
absolute deadlines, and ``asyncio.sleep(period)``. Each run is its own process,
so CPU and peak RSS are its own. A canary process on each CPU sleeps 1 ms at a
time beside it and records its own wake-up gaps: a gap over 2 ms is a stall of
the machine (this VM stalls one vCPU or all of them), which no code in the
daemon can prevent. Every figure is given raw and with the
cycles that overlap a stall left out. Writes bench/results/loop_timing_<rate>.json.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from array import array
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
MODES = ("rigd", "call_at", "sleep", "frame")
STALL_GAP_NS = 2_000_000  # a canary sleeping 1 ms that wakes 2 ms later was off the CPU ≥ 1 ms
# At nice 0 the canaries' wake-ups sometimes preempt the loop mid-cycle, which
# lengthens its tails a little; at nice 19, with their run-queue wait taken off
# each gap, they missed a 94 ms stall (bench E in docs/performance.md).
CANARY = f"""
import json, sys, time
gaps, last, limit = [], time.monotonic_ns(), {STALL_GAP_NS}
sys.stdout.write("READY\\n"); sys.stdout.flush()
import select
while not select.select([sys.stdin], [], [], 0.001)[0]:
    now = time.monotonic_ns()
    if now - last > limit:
        gaps.append((last, now))
    last = now
sys.stdout.write(json.dumps(gaps)); sys.stdout.flush()
"""


async def sleep_paced(runner: Any, link: Any, clock: Any, pacer: Any, observe: Any = None) -> None:
    """The naive baseline, as a user would write it: the work, then
    ``await asyncio.sleep(period)``. It aims one period after it was called, so
    its lateness is each sleep's overshoot (its drift shows in the achieved rate)."""
    from rigd.runtime.loops import Cycler

    cycler = Cycler(runner, link, clock, observe)
    period = runner.period_ns
    while not runner.finished:
        aimed = clock.now_ns() + period
        await asyncio.sleep(period / 1e9)
        now = clock.now_ns()
        cycler.run(aimed, now, max(0, now - aimed))


class Recorder:
    """Every cycle's times, in preallocated-growth arrays (no per-cycle objects)."""

    def __init__(self) -> None:
        self.deadline, self.woke, self.sent, self.frame = (array("q") for _ in range(4))

    def __call__(
        self, deadline_ns: int, woke_ns: int, ready_ns: int, sent_ns: int, frame_ns: int
    ) -> None:
        self.deadline.append(deadline_ns)
        self.woke.append(woke_ns)
        self.sent.append(sent_ns)
        self.frame.append(frame_ns)


def _quantiles_us(values: list[int]) -> dict[str, float | None]:
    if not values:
        return {"p50": None, "p90": None, "p99": None, "max": None}
    v = sorted(values)
    q = lambda p: round(v[min(len(v) - 1, int(p * len(v)))] / 1e3, 1)  # noqa: E731
    return {"p50": q(0.5), "p90": q(0.9), "p99": q(0.99), "max": round(v[-1] / 1e3, 1)}


def figures(rec: Recorder, period_ns: int, keep: list[bool]) -> dict[str, Any]:
    late = [max(0, w - d) for d, w, k in zip(rec.deadline, rec.woke, keep, strict=True) if k]
    f2c = [s - f for s, f, k in zip(rec.sent, rec.frame, keep, strict=True) if k and f >= 0]
    return {
        "cycles": len(late),
        "lateness_us": _quantiles_us(late),
        "missed_deadlines": sum(1 for x in late if x > period_ns),
        "frame_to_command_us": _quantiles_us(f2c),
    }


def _outside_stalls(rec: Recorder, stalls: list[tuple[int, int]], origin_ns: int) -> list[bool]:
    """True for each cycle whose deadline → sent span overlaps no stall window."""
    windows = sorted((a - origin_ns, b - origin_ns) for a, b in stalls)
    keep, k = [], 0
    for d, s in zip(rec.deadline, rec.sent, strict=True):
        while k < len(windows) and windows[k][1] < d:
            k += 1
        keep.append(not (k < len(windows) and windows[k][0] <= s))
    return keep


async def _serve(
    mode: str, rate_hz: float, duration_s: float, work: Path, extra_toml: str = ""
) -> dict[str, Any]:
    from rigd.cli.embedded import EmbeddedSim
    from rigd.config import load
    from rigd.recording.mcapfile import run_metadata
    from rigd.recording.writer import ProcessMcapSink
    from rigd.runtime.daemon import serve, wall_and_clock
    from rigd.runtime.diagnostics import configure
    from rigd.runtime.pacing import CallAtPacer, make_pacer

    configure("json")
    toml = work / "rig.toml"
    sim = (HERE.parent / "config" / "sim.toml").read_text()
    sim = sim.replace("frame_rate_hz = 200.0", f"frame_rate_hz = {rate_hz}")
    mode_line = 'mode = "frame"\n' if mode == "frame" else ""
    toml.write_text(sim + f"\n[loop]\nrate_hz = {rate_hz}\n{mode_line}{extra_toml}")
    cfg = load(toml)
    embedded = await EmbeddedSim.start(str(toml))
    wall0, clock = wall_and_clock()
    path = work / f"{mode}.mcap"
    meta = run_metadata(cfg, embedded.path, wall0, duration_s)
    sink = ProcessMcapSink(path, meta, wall0, raw=cfg.log.raw)
    period_ns = round(1e9 / rate_hz)
    pacer = CallAtPacer() if mode in ("call_at", "sleep") else make_pacer("auto")
    paced = sleep_paced if mode == "sleep" else None
    rec = Recorder()
    ru0, t0 = resource.getrusage(resource.RUSAGE_SELF), time.monotonic()
    try:
        runner = await serve(
            cfg,
            embedded.path,
            sink,
            duration_s,
            clock,
            pacer=pacer,
            observe=rec,
            paced=paced,
            ctl_path=Path(cfg.ctl.socket) if cfg.ctl.socket else None,
        )
    finally:
        wall_s = time.monotonic() - t0
        ru1 = resource.getrusage(resource.RUSAGE_SELF)
        runner_finish = clock.now_ns()
        await embedded.stop()
    runner.finish(runner_finish)
    # The log writer is a child process: its CPU is counted when it is reaped.
    kids0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    sink.close()
    kids1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    writer_s = (kids1.ru_utime - kids0.ru_utime) + (kids1.ru_stime - kids0.ru_stime)
    cpu_s = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime) + writer_s
    return {
        "rec": rec,
        "origin_ns": clock.origin_ns,
        "period_ns": period_ns,
        "wall_s": wall_s,
        "cpu_pct_of_one_core": round(100 * cpu_s / wall_s, 2),
        "writer_cpu_pct_of_one_core": round(100 * writer_s / wall_s, 2),
        "peak_rss_mib": round(ru1.ru_maxrss / 1024, 1),
        "mcap_bytes_per_cycle": round(path.stat().st_size / max(1, runner.cycles), 1),
        "log_dropped": sink.dropped,
        "pacer": "asyncio.sleep" if mode == "sleep" else pacer.name,
    }


def _canary(cpu: int) -> subprocess.Popen[str]:
    proc = subprocess.Popen(
        [sys.executable, "-c", CANARY],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: os.sched_setaffinity(0, {cpu}),
    )
    assert proc.stdout is not None
    proc.stdout.readline()
    return proc


def one(mode: str, rate_hz: float, duration_s: float, extra_toml: str = "") -> dict[str, Any]:
    """One run in this process, with a canary on every CPU beside it. ``extra_toml``
    is appended to the run's config (bench/ctl_barrage.py: a [ctl] table)."""
    canaries = [_canary(cpu) for cpu in sorted(os.sched_getaffinity(0))]
    with tempfile.TemporaryDirectory() as tmp:
        run = asyncio.run(_serve(mode, rate_hz, duration_s, Path(tmp), extra_toml))
    stalls: list[tuple[int, int]] = []
    for c in canaries:
        assert c.stdin is not None and c.stdout is not None
        c.stdin.close()
        stalls += [(a, b) for a, b in json.loads(c.stdout.read() or "[]")]
        c.wait()
    rec: Recorder = run.pop("rec")
    keep = _outside_stalls(rec, stalls, run.pop("origin_ns"))
    period_ns = run.pop("period_ns")
    return {
        "mode": mode,
        "rate_hz": rate_hz,
        "achieved_rate_hz": round(len(rec.woke) / run["wall_s"], 1),
        **run,
        "stalls": {
            "count": len(stalls),
            "total_ms": round(sum(b - a for a, b in stalls) / 1e6, 1),
            "cycles_inside": keep.count(False),
        },
        "raw": figures(rec, period_ns, [True] * len(keep)),
        "outside_stalls": figures(rec, period_ns, keep),
    }


def _median_runs(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The median of each figure over repeated runs (a figure None in any run is None)."""

    def med(values: list[Any]) -> Any:
        if all(isinstance(v, dict) for v in values):
            return {k: med([v[k] for v in values]) for k in values[0]}
        if all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
            return statistics.median(values)
        return values[0] if len(set(map(str, values))) == 1 else values

    return med(runs)  # type: ignore[no-any-return]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=60.0)
    p.add_argument("--rates", default="200,500,1000")
    p.add_argument("--repeats", type=int, default=1)
    p.add_argument("--modes", default=",".join(MODES), help="rigd, call_at, sleep, frame")
    p.add_argument("--one", nargs=2, metavar=("MODE", "RATE"), help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.one:
        print(json.dumps(one(args.one[0], float(args.one[1]), args.duration)))
        return
    machine = f"{platform.machine()}, {os.cpu_count()} CPUs, {platform.platform()}, "
    machine += f"Python {platform.python_version()}"
    for rate in (float(r) for r in args.rates.split(",")):
        dest = HERE / "results" / f"loop_timing_{rate:g}.json"
        # Modes run separately (--modes) join the file's others; a full run replaces all.
        out: dict[str, Any] = json.loads(dest.read_text()) if dest.exists() else {}
        out.update({"rate_hz": rate, "duration_s": args.duration, "machine": machine})
        out["command"] = f"python bench/loop_timing.py --duration {args.duration:g} --rates "
        out["command"] += f"{rate:g} --repeats {args.repeats}"
        modes = args.modes.split(",")
        # Round-robin: each repeat runs every loop once, back to back, so a slow
        # spell of this shared machine falls on all of them alike.
        runs: dict[str, list[dict[str, Any]]] = {mode: [] for mode in modes}
        for _ in range(args.repeats):
            for mode in modes:
                cmd = [sys.executable, __file__, "--one", mode, str(rate)]
                cmd += ["--duration", str(args.duration)]
                res = subprocess.run(cmd, capture_output=True, text=True, check=True)
                runs[mode].append(json.loads(res.stdout.strip().splitlines()[-1]))
        for mode in modes:
            out[mode] = {"median_of_runs": _median_runs(runs[mode]), "runs": runs[mode]}
            m = out[mode]["median_of_runs"]["outside_stalls"]
            print(
                f"{rate:6.0f} Hz {mode:8} lateness p50 {m['lateness_us']['p50']} "
                f"p99 {m['lateness_us']['p99']} µs, missed {m['missed_deadlines']}, "
                f"frame→cmd p99 {m['frame_to_command_us']['p99']} µs, "
                f"CPU {out[mode]['median_of_runs']['cpu_pct_of_one_core']} %",
                flush=True,
            )
        dest.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
