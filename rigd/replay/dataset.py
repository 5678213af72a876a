"""A lab's runs as a Parquet dataset, partitioned the Hive way: ``rigd export
--dataset DIR``.

Three tables, each a directory of one file per run::

    DIR/runs/rig=alpha/date=2026-12-21/rigd-20261221-140322.123Z.parquet
    DIR/steps/rig=alpha/date=2026-12-21/rigd-20261221-140322.123Z.parquet
    DIR/cycles/rig=alpha/date=2026-12-21/rigd-20261221-140322.123Z.parquet

``runs`` has one row per run (its summary, rigd.recording.digest), ``steps``
one per step with its metrics, ``cycles`` one per cycle (rigd.replay.tables'
columns). ``rig`` and ``date`` (the run's start, UTC) are in the path, not in
the files: a Hive-partitioned reader (DuckDB, Spark, Trino, pyarrow.dataset)
adds them as columns. A run's file is named by the run, written beside and
moved into place, so that exporting a run again replaces it: it is there once,
and a reader never sees half of it.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from rigd.recording.digest import PID_GAINS, TRAJECTORY_GAINS
from rigd.replay.logfile import NotARun, open_run
from rigd.replay.runindex import read_whole
from rigd.replay.stored import run_summary
from rigd.replay.tables import Reader

TABLES = ("runs", "steps", "cycles")
GAINS = tuple(dict.fromkeys(PID_GAINS + TRAJECTORY_GAINS))
_UTC = pa.timestamp("ns", tz="UTC")
_FAULT = pa.struct(
    [("t", pa.float64()), ("code", pa.string()), ("message", pa.string()), ("state", pa.string())]
)
RUNS = pa.schema(
    [
        ("run_id", pa.string()),
        ("start", _UTC),
        ("duration_s", pa.float64()),
        ("mode", pa.string()),
        ("experiment", pa.string()),
        ("ended", pa.string()),
        ("complete", pa.bool_()),
        ("cut", pa.bool_()),
        ("faulted", pa.bool_()),
        ("faults", pa.list_(_FAULT)),
        ("steps", pa.int64()),
        ("cycles", pa.int64()),
        *((g, pa.float64()) for g in GAINS),
        ("config_sha256", pa.string()),
        ("rigd_version", pa.string()),
        ("port", pa.string()),
        ("frame_type", pa.string()),
        ("rate_hz", pa.float64()),
        ("frames_valid", pa.int64()),
        ("frames_invalid", pa.int64()),
        ("crc_errors", pa.int64()),
        ("seq_gaps", pa.int64()),
        ("skipped_bytes", pa.int64()),
        ("missed_deadlines", pa.int64()),
        ("over_budget_share", pa.float64()),
        ("lateness_p99_s", pa.float64()),
        ("lateness_max_s", pa.float64()),
        ("log_dropped", pa.int64()),
        ("files", pa.list_(pa.string())),
    ]
)
_STEP_FIELDS = (
    ("t_start", pa.float64()),
    ("landing", pa.bool_()),
    ("from_deg", pa.float64()),
    ("target_deg", pa.float64()),
    ("duration_s", pa.float64()),
    ("samples", pa.int64()),
    ("rise_time_s", pa.float64()),
    ("settling_time_s", pa.float64()),
    ("overshoot_pct", pa.float64()),
    ("undershoot_pct", pa.float64()),
    ("peak_deg", pa.float64()),
    ("peak_time_s", pa.float64()),
    ("steady_state_error_deg", pa.float64()),
)
STEPS = pa.schema([("run_id", pa.string()), ("step", pa.int64()), ("start", _UTC), *_STEP_FIELDS])


@dataclass(frozen=True)
class Exported:
    run_id: str
    partition: str  # rig=…/date=…
    cycles: int
    cut: bool


def _start_ns(summary: dict[str, Any], first: Path) -> int:
    wall = summary.get("start_wall_ns")
    return int(wall) if wall else int(first.stat().st_mtime * 1e9)


def runs_row(summary: dict[str, Any], run_id: str, start_ns: int) -> dict[str, Any]:
    frames, loop, gains = summary["frames"], summary["loop"], summary.get("gains", {})
    faults = [
        {"t": f.get("t"), "code": f.get("code"), "message": f.get("message"), "state": f["from"]}
        for f in summary.get("faults", [])
    ]
    return {
        "run_id": run_id,
        "start": start_ns,
        **{k: summary.get(k) for k in ("duration_s", "mode", "experiment", "ended", "complete")},
        "cut": bool(summary.get("cut")),
        "faulted": bool(summary.get("faulted")),
        "faults": faults,
        "steps": len(summary.get("steps", [])),
        "cycles": summary.get("cycles"),
        **{g: gains.get(g) for g in GAINS},
        **{k: summary.get(k) for k in ("config_sha256", "rigd_version", "port", "frame_type")},
        "rate_hz": summary.get("rate_hz"),
        "frames_valid": frames.get("valid"),
        "frames_invalid": frames.get("invalid_matrices"),
        **{k: frames.get(k) for k in ("crc_errors", "seq_gaps", "skipped_bytes")},
        **{k: loop.get(k) for k in ("missed_deadlines", "over_budget_share", "log_dropped")},
        "lateness_p99_s": loop.get("lateness_p99_s"),
        "lateness_max_s": loop.get("lateness_max_s"),
        "files": summary.get("files", []),
    }


def steps_rows(summary: dict[str, Any], run_id: str, start_ns: int) -> list[dict[str, Any]]:
    return [
        {
            "run_id": run_id,
            "step": k,
            "start": start_ns + round(st["t_start"] * 1e9),
            **{name: st.get(name) for name, _ in _STEP_FIELDS},
        }
        for k, st in enumerate(summary.get("steps", []))
    ]


def _into_place(path: Path, write: Callable[[Path], None]) -> None:
    """Write beside ``path`` and rename: a reader sees the old file or the new."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _write_cycles(first: Path, run_id: str, path: Path) -> int:
    reader = Reader(first)
    schema = reader.schema.append(pa.field("run_id", pa.string()))
    with pq.ParquetWriter(path, schema, compression="zstd") as writer:
        for batch in reader.cycle_batches():
            ids = pa.array([run_id] * batch.num_rows, type=pa.string())
            writer.write_batch(pa.RecordBatch.from_arrays([*batch.columns, ids], schema=schema))
    return reader.cycles


def export_run(first: Path, root: Path) -> Exported:
    """The run that begins in ``first`` into the dataset at ``root``."""
    open_run(first)  # NotARun, in one line, for a file that holds no run
    summary = run_summary(first) or read_whole(first)
    if summary is None:
        raise NotARun(f"{first}: no cycle in it")
    run_id, start_ns = first.stem, _start_ns(summary, first)
    date = time.strftime("%Y-%m-%d", time.gmtime(start_ns / 1e9))
    partition = f"rig={summary.get('rig') or 'unnamed'}/date={date}"
    name = f"{run_id}.parquet"
    runs = pa.Table.from_pylist([runs_row(summary, run_id, start_ns)], schema=RUNS)
    steps = pa.Table.from_pylist(steps_rows(summary, run_id, start_ns), schema=STEPS)
    _into_place(root / "runs" / partition / name, lambda p: pq.write_table(runs, p))
    _into_place(root / "steps" / partition / name, lambda p: pq.write_table(steps, p))
    counted: list[int] = []
    _into_place(
        root / "cycles" / partition / name,
        lambda p: counted.append(_write_cycles(first, run_id, p)),
    )
    return Exported(run_id, partition, counted[0], bool(summary.get("cut")))
