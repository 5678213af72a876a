"""A run of the daemon's runner against the simulated rig, on the simulated clock,
logged to MCAP as the daemon logs it: by the writer thread, or by the daemon's
own writer process (``process``), whole or split."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rigd.config import RigConfig
from rigd.recording.mcapfile import McapSink, run_metadata
from rigd.recording.parts import NO_SPLIT, Split
from rigd.recording.retention import KEEP_ALL, Keep
from rigd.recording.writer import ProcessMcapSink
from rigd.sim.faults import FaultPlan
from rigd.sim.virtual import run_virtual

WALL0 = 1_765_500_000 * 10**9


def logged_run(
    path: Path,
    cfg: RigConfig,
    duration_s: float,
    faults: FaultPlan | None = None,
    split: Split = NO_SPLIT,
    process: bool = False,
    wall0: int = WALL0,
    rig: str = "",
    keep: Keep = KEEP_ALL,
) -> Path:
    meta = run_metadata(cfg, "virtual", wall0, duration_s, rig=rig)
    raw = cfg.log.raw
    if process:
        sink: Any = ProcessMcapSink(
            path, meta, wall0, cfg.log.chunk_kib, raw=raw, split=split, keep=keep
        )
    else:
        sink = McapSink(
            path, meta, wall0, cfg.log.chunk_kib, block_when_full=True, raw=raw, split=split,
            keep=keep,
        )  # fmt: skip
    run_virtual(cfg, duration_s, faults, sink)
    return path
