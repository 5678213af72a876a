"""How fast `rigd runs` lists a lab's runs from the summaries their logs carry.

Plain command, not a test: `python bench/runs_listing.py [--runs 300]` (about
3 min). Makes ``--runs`` runs of three simulated rigs on the simulated clock
(8 s each: calibration, the lift, a step to 90° and one to 60°), logged by the
daemon's writer process; every fifth is tipped into FAULT, and every
seventeenth has its writer killed by SIGKILL before the run ends, past its
first flush (the whole service killed: the file cut at its last flush, with no
summary). Then lists
them: in process (``rigd.replay.runindex``) and as the command a user types
(``rigd runs DIR DIR DIR``, the interpreter's start and imports included),
median of 5 each; and the same for 1000 runs (the files copied under new
names, as many bytes to seek through per run). And what the summary costs the
writer: one run's messages through the log file with its digest and without,
interleaved, 5 each. And the runs exported twice into a Parquet dataset
(``rigd export --dataset``), read by DuckDB against `rigd replay` run by run.
Writes
bench/results/runs_listing.json.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import orjson

from rigd.config import RigConfig
from rigd.errors import LogError
from rigd.recording.digest import RunDigest
from rigd.recording.mcapfile import McapFile, log_path, run_metadata
from rigd.recording.writer import ProcessMcapSink
from rigd.replay import runindex
from rigd.replay.mcapscan import McapScan
from rigd.sim.faults import FaultPlan
from rigd.sim.virtual import run_virtual

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "bench" / "results" / "runs_listing.json"
RIGS = ("alpha", "beta", "gamma")
WALL0 = 1_765_500_000 * 10**9
PROFILE = [{"t_s": 0.0, "setpoint_deg": 90.0}, {"t_s": 5.0, "setpoint_deg": 60.0}]


def make_run(log_dir: Path, rig: str, k: int) -> str:
    """One run; what was done to it ("clean", "faulted", "killed")."""
    cfg = RigConfig.model_validate({"control": {"profile": PROFILE}, "log": {"rig": rig}})
    wall0 = WALL0 + k * 600 * 10**9
    path = log_path(log_dir, wall0 / 1e9)
    sink = ProcessMcapSink(path, run_metadata(cfg, "virtual", wall0, 8.0), wall0, raw=False)
    kind = "killed" if k % 17 == 16 else "faulted" if k % 5 == 4 else "clean"
    faults = FaultPlan(tip_at_s=4.0) if kind == "faulted" else None
    if kind == "killed":
        real_close = sink.close

        def killed_close() -> None:
            # The run's records to the writer as the daemon's cycles pump them (the
            # simulated clock runs faster than the pump's 50 ms), then past the
            # writer's first flush: the file holds the run so far, and no footer.
            sink._next_write_ns = 0
            sink.pump()
            time.sleep(1.5)
            os.kill(sink._proc.pid, signal.SIGKILL)  # the writer, before the end
            sink._proc.wait()
            with contextlib.suppress(LogError):  # the writer is gone, as the daemon says
                real_close()

        sink.close = killed_close  # type: ignore[method-assign]
    run_virtual(cfg, 8.0, faults, sink)
    return kind


def timed(fn: object, repeats: int = 5) -> list[float]:
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()  # type: ignore[operator]
        out.append(time.perf_counter() - t0)
    return out


def listing(dirs: list[Path]) -> dict[str, object]:
    rows: list[runindex.Run] = []

    def in_process() -> None:
        rows[:] = runindex.runs(dirs)
        for r in rows:
            runindex.line(r)

    cmd = [sys.executable, "-m", "rigd", "runs", *map(str, dirs)]
    inproc = timed(in_process)
    command = timed(lambda: subprocess.run(cmd, capture_output=True, check=True))
    return {
        "runs": len(rows),
        "cut": sum(r.cut for r in rows),
        "faulted": sum(r.faulted for r in rows),
        "in_process_s": {"median": statistics.median(inproc), "all": inproc},
        "command_s": {"median": statistics.median(command), "all": command},
    }


class _NoDigest:
    """The digest left out, to measure what it costs the writer."""

    def add(self, topic: str, data: bytes) -> None:
        pass

    def record(self, files: list[str]) -> dict[str, str]:
        return {"json": "{}"}


def writer_cost(run: Path, tmp: Path, repeats: int = 5) -> dict[str, object]:
    """The writer's time per cycle for one run's messages, with its digest and
    without, interleaved; median over ``repeats`` of each."""
    scan = McapScan(run, ("/rigd/cycle", "/rigd/event", "/rigd/stats"))
    items = [(topic, t - WALL0, orjson.loads(data)) for topic, t, data in scan]
    meta = scan.report.metadata
    cycles = sum(1 for i in items if i[0] == "/rigd/cycle")
    times: dict[str, list[float]] = {"with": [], "without": []}
    for k in range(repeats):
        for kind in ("with", "without"):
            f = McapFile(tmp / f"cost-{kind}-{k}.mcap", meta, WALL0, raw=False)
            if kind == "without":
                f._digest = _NoDigest()  # type: ignore[assignment]
            t0 = time.perf_counter()
            for item in items:
                f.write(item)
            f.finish()
            times[kind].append((time.perf_counter() - t0) / cycles * 1e6)
    med = {k: statistics.median(v) for k, v in times.items()}
    # The digest alone on the same messages as encoded: its own cost, without the
    # file's noise around it.
    encoded = [(topic, McapFile.encode(topic, payload)) for topic, _, payload in items]
    alone = []
    for _ in range(repeats):
        digest = RunDigest(meta)
        t0 = time.perf_counter()
        for topic, data in encoded:
            digest.add(topic, data)
        alone.append((time.perf_counter() - t0) / cycles * 1e6)
    return {
        "cycles": cycles,
        "us_per_cycle": {k: round(v, 2) for k, v in med.items()},
        "digest_us_per_cycle": round(med["with"] - med["without"], 2),
        "ratio": round(med["with"] / med["without"], 3),
        "digest_alone_us_per_cycle": round(statistics.median(alone), 2),
    }


def dataset_check(dirs: list[Path], ds: Path) -> dict[str, object]:
    """Export the runs twice; DuckDB over the dataset against `rigd replay` run by
    run: the rows, the faults per rig, every step's settling, every run's cycles."""
    import duckdb

    from rigd.cli import main as rigd
    from rigd.recording.parts import following_parts
    from rigd.replay.report import to_dict
    from rigd.replay.summary import summarize_run

    seconds = []
    for _ in range(2):
        t0 = time.perf_counter()
        assert rigd(["export", "--dataset", str(ds), *map(str, dirs)]) == 0
        seconds.append(time.perf_counter() - t0)
    db = duckdb.connect()
    for table in ("runs", "steps", "cycles"):
        db.execute(
            f"CREATE VIEW {table} AS SELECT * FROM read_parquet("
            f"'{ds}/{table}/*/*/*.parquet', hive_partitioning = true)"
        )
    faults: dict[str, int] = {}
    steps, cycles = [], {}
    for first in runindex.first_files(dirs):
        replay = to_dict(summarize_run(following_parts(first)))
        rig = first.parent.name
        faults[rig] = faults.get(rig, 0) + len(replay["faults"])
        steps += [
            (first.stem, k, st["settling_time_s"])
            for k, st in enumerate(replay["control"]["steps"])
        ]
        cycles[first.stem] = replay["loop"]["cycles"]
    sql_faults = (
        "SELECT rig, count(f) FROM runs LEFT JOIN unnest(faults) AS u(f) ON true GROUP BY rig"
    )
    sql_steps = "SELECT run_id, step, settling_time_s FROM steps ORDER BY run_id, step"
    sql_cycles = "SELECT run_id, count(*) FROM cycles GROUP BY run_id"
    rows = db.execute("SELECT count(*), count(DISTINCT run_id) FROM runs").fetchone()
    return {
        "export_s": [round(x, 1) for x in seconds],
        "runs_rows_and_distinct": rows,
        "faults_per_rig": faults,
        "faults_per_rig_equal": dict(db.execute(sql_faults).fetchall()) == faults,
        "steps": len(steps),
        "settling_equal": db.execute(sql_steps).fetchall() == sorted(steps),
        "cycles_equal": dict(db.execute(sql_cycles).fetchall()) == cycles,
        "cycles_differ": {
            k: (v, cycles.get(k))
            for k, v in db.execute(sql_cycles).fetchall()
            if cycles.get(k) != v
        },
        "dataset_mib": round(sum(f.stat().st_size for f in ds.rglob("*.parquet")) / 2**20, 1),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=300)
    args = ap.parse_args()
    result: dict[str, object] = {"what": __doc__.split("\n\n")[0]}
    with tempfile.TemporaryDirectory() as tmp_dir:
        tmp = Path(tmp_dir)
        dirs = [tmp / rig for rig in RIGS]
        t0 = time.monotonic()
        kinds = [make_run(dirs[k % 3], RIGS[k % 3], k) for k in range(args.runs)]
        result["made"] = {k: kinds.count(k) for k in ("clean", "faulted", "killed")}
        result["make_s"] = round(time.monotonic() - t0, 1)
        result["bytes_per_run"] = sum(p.stat().st_size for d in dirs for p in d.glob("*")) // len(
            kinds
        )
        result[f"{args.runs} runs"] = listing(dirs)
        clean = next(p for p in sorted(dirs[0].glob("*.mcap")) if p.stat().st_size > 10_000)
        result["writer"] = writer_cost(clean, tmp)
        result["dataset"] = dataset_check(dirs, tmp / "dataset")
        more = [tmp / f"copy{n}" for n in range(3)]
        files = sorted(p for x in dirs for p in x.glob("*.mcap"))
        count = len(files)
        for n, d in enumerate(more):  # 1000 in all: copies under later names
            d.mkdir()
            for k, src in enumerate(files):
                if count >= 1000:
                    break
                shutil.copy(src, log_path(d, WALL0 / 1e9 + (n + 1) * 10**7 + k))
                count += 1
        result[f"{count} files"] = listing(dirs + more)
    OUT.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
