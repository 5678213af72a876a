"""Every run in a set of log directories, from the summaries the logs carry
(rigd.replay.stored): ``rigd runs``. A run is its first file and the parts after
it (rigd.recording.parts); it is listed once, by its first file, newest first.

A run without a summary (cut in its only part, or logged before summaries were)
is still listed, by its file name's start time, and marked cut if it is;
``salvaged=True`` reads such logs whole to summarise what they hold (slow: the
log, not a few kilobytes).
"""

from __future__ import annotations

import calendar
import re
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rigd.recording.digest import RunDigest
from rigd.recording.parts import following_parts, part_of
from rigd.recording.retention import orphaned, start_s
from rigd.replay.mcapscan import McapScan
from rigd.replay.stored import is_whole, run_summary


@dataclass(frozen=True)
class Run:
    path: Path  # the run's first file
    start_s: float  # wall clock, UTC seconds (the file name's when it has no summary)
    summary: dict[str, Any] | None  # None: no part of it has one
    cut: bool

    @property
    def rig(self) -> str | None:
        return None if self.summary is None else self.summary.get("rig")

    @property
    def faulted(self) -> bool:
        return self.summary is not None and bool(self.summary.get("faulted"))


def first_files(dirs: Iterable[Path]) -> list[Path]:
    """Each run's first file once, from the ``*.mcap`` files in ``dirs``."""
    firsts: dict[Path, None] = {}
    for d in dirs:
        for path in sorted(d.glob("*.mcap")) if d.is_dir() else [d]:
            if orphaned(path):
                continue  # a later part of a run being removed (rigd.recording.retention)
            first, _ = part_of(path)
            firsts.setdefault(first if first.is_file() else path, None)
    return list(firsts)


def read_whole(first: Path) -> dict[str, Any] | None:
    """A summary made by reading the run's log (its parts, up to any cut); None
    when it holds no cycle (a service killed before the log's first flush)."""
    parts = following_parts(first)
    scan = McapScan(parts, ("/rigd/cycle", "/rigd/event", "/rigd/stats"))
    digest: RunDigest | None = None
    for topic, _, data in scan:
        if digest is None:  # the metadata precedes the chunks
            digest = RunDigest(scan.report.metadata)
        digest.add(topic, data)
    if digest is None or not digest.cycles:
        return None
    summary = digest.summary([p.name for p in parts])
    return summary | {"cut": not (scan.report.clean and summary["complete"]), "read_whole": True}


def runs(dirs: Iterable[Path], salvaged: bool = False) -> list[Run]:
    """Every run under ``dirs``, newest first."""
    out = []
    for first in first_files(dirs):
        summary = run_summary(first)
        if summary is None and salvaged:
            summary = read_whole(first)
        if summary is None:  # cut, or a whole log from before summaries
            whole = is_whole(following_parts(first)[-1])
            out.append(Run(first, start_s(first), None, not whole))
            continue
        wall_ns = summary.get("start_wall_ns")
        start = wall_ns / 1e9 if wall_ns else start_s(first)
        out.append(Run(first, start, summary, bool(summary.get("cut"))))
    out.sort(key=lambda r: (r.start_s, r.path.name), reverse=True)
    return out


def since_s(text: str, now_s: float) -> float:
    """``--since``: a date or time (``2026-12-14``, ``2026-12-14T09:30``, UTC), or an
    age (``7d``, ``12h``, ``30m``)."""
    m = re.fullmatch(r"(\d+(?:\.\d+)?)([dhm])", text.strip())
    if m:
        return now_s - float(m[1]) * {"d": 86400, "h": 3600, "m": 60}[m[2]]
    for fmt in ("%Y-%m-%dT%H:%M:%S", "%Y-%m-%dT%H:%M", "%Y-%m-%d %H:%M", "%Y-%m-%d"):
        try:
            return float(calendar.timegm(time.strptime(text.strip().rstrip("Z"), fmt)))
        except ValueError:
            continue
    raise ValueError(f"--since {text!r}: a date (2026-12-14, 2026-12-14T09:30) or an age (7d, 12h)")


def select(
    found: list[Run], rig: str | None = None, since: float | None = None, faulted: bool = False
) -> list[Run]:
    return [
        r
        for r in found
        if (rig is None or r.rig == rig)
        and (since is None or r.start_s >= since)
        and (not faulted or r.faulted)
    ]


def _first_step(s: dict[str, Any]) -> str:
    steps = [x for x in s.get("steps", []) if not x.get("landing")]
    if not steps:
        return "no step"
    st = steps[0]
    settle = st.get("settling_time_s")
    settle_text = "not settled" if settle is None else f"settles {settle:.3f} s"
    return f"{st['target_deg'] - st['from_deg']:+.0f}° {settle_text} {st['overshoot_pct']:5.1f} %"


def line(r: Run) -> str:
    """One run, as ``git log --oneline`` shows a commit."""
    when = time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(r.start_s))
    s = r.summary
    if s is None:
        what = "CUT, no summary" if r.cut else "no summary (written before rigd kept one)"
        return f"{when}  {'?':<8} {'':>8}  {'':<10}  {what}  {r.path.name}"
    rig = s.get("rig") or "-"
    duration = s.get("duration_s")
    dur = "" if duration is None else f"{duration:.1f} s"
    mode = s.get("mode") or "-"
    if s.get("experiment"):
        mode = f"{mode}/{s['experiment']}"
    fault = f"FAULT {s['faults'][-1]['code']}" if s.get("faulted") else ""
    outcome = ", ".join(x for x in (fault, "CUT" if r.cut else "") if x) or "ok"
    return f"{when}  {rig:<8} {dur:>8}  {mode:<10}  {outcome:<22}  {_first_step(s)}  {r.path.name}"
