"""Keep a service's log directory within its bounds: ``[log] keep_days`` and
``keep_gib``.

When a part of a run opens (the run's first file, and each split after it), the
writer removes the oldest whole runs of its directory, every part of a split
run together, never the run it is writing: first those that began more than
``keep_days`` ago, then, oldest first, as many as it takes for the directory,
with room for one more part (``split_mib`` and a chunk, else the largest part
in the directory), to fit in ``keep_gib``. If the run being written is alone over the bound,
nothing else is left to remove: the removal says so, and the run goes on.

A run is removed so that no reader ever sees half of it: its first file is
renamed out of the ``*.mcap`` names first (``….mcap.removing``), then its other
parts are deleted, last first, then the marker. A crash in between leaves later
parts whose first file is a marker: :func:`orphaned` says so, ``rigd runs``
skips them, and the next removal finishes the job.

:func:`plan` is pure (files, times and sizes in; runs to remove out); the rest
touches the directory.
"""

from __future__ import annotations

import calendar
import contextlib
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from rigd.recording.parts import part_of

if TYPE_CHECKING:  # rigd runs imports this: not pydantic's 0.1 s
    from rigd.config import LogConfig

MARK = ".removing"
_STAMP = re.compile(r"^rigd-(\d{8}-\d{6})\.(\d{3})Z$")  # mcapfile.log_path's names
GIB = 2**30


@dataclass
class RunFiles:
    first: Path
    start_s: float
    parts: list[tuple[Path, int]] = field(default_factory=list)  # (path, bytes), in order

    @property
    def size(self) -> int:
        return sum(n for _, n in self.parts)


@dataclass(frozen=True)
class Removal:
    removed: list[RunFiles]
    reason: str  # "", "older than keep_days", "over keep_gib", or both
    left_bytes: int  # what the directory holds after
    still_over: bool  # the run being written alone is over keep_gib


def start_s(first: Path) -> float:
    """A run's start from its first file's name (its mtime for another name)."""
    m = _STAMP.match(first.stem)
    if m is None:
        return first.stat().st_mtime
    return calendar.timegm(time.strptime(m[1], "%Y%m%d-%H%M%S")) + int(m[2]) / 1000


def orphaned(path: Path) -> bool:
    """A later part of a run being removed (its first file is a marker)."""
    first, n = part_of(path)
    return n > 0 and first.with_name(first.name + MARK).exists()


def runs_in(log_dir: Path) -> list[RunFiles]:
    """The runs of ``log_dir``, oldest first, each with its parts and sizes."""
    runs: dict[Path, RunFiles] = {}
    for path in sorted(log_dir.glob("*.mcap")):
        first, _ = part_of(path)
        try:
            size = path.stat().st_size
        except FileNotFoundError:
            continue  # removed meanwhile
        if first not in runs:
            runs[first] = RunFiles(first, start_s(first) if first.exists() else 0.0)
        runs[first].parts.append((path, size))
    return sorted(runs.values(), key=lambda r: (r.start_s, r.first.name))


def plan(
    runs: list[RunFiles],
    current: Path,
    now_s: float,
    keep_days: float,
    keep_gib: float,
    reserve_bytes: int,
) -> Removal:
    """Which runs to remove (oldest first), never ``current`` (its first file)."""
    others = [r for r in runs if r.first != current]
    total = sum(r.size for r in runs)
    removed: list[RunFiles] = []
    reasons = []
    if keep_days > 0:
        old = [r for r in others if r.start_s < now_s - keep_days * 86400]
        if old:
            reasons.append("older than keep_days")
        removed += old
        total -= sum(r.size for r in old)
    still_over = False
    if keep_gib > 0:
        bound = keep_gib * GIB
        rest = [r for r in others if r not in removed]
        over = False
        while rest and total + reserve_bytes > bound:
            run = rest.pop(0)
            removed.append(run)
            total -= run.size
            over = True
        if over:
            reasons.append("over keep_gib")
        still_over = total + reserve_bytes > bound
    return Removal(removed, ", ".join(reasons), total, still_over)


def remove(run: RunFiles) -> None:
    """Every part of ``run``, so that no reader sees half of it (module docstring)."""
    marker = run.first.with_name(run.first.name + MARK)
    with contextlib.suppress(FileNotFoundError):
        run.first.rename(marker)
    for path, _ in reversed(run.parts):
        if path != run.first:
            path.unlink(missing_ok=True)
    marker.unlink(missing_ok=True)


def leftovers(log_dir: Path) -> list[RunFiles]:
    """Runs whose removal a crash interrupted: their marker and any later parts."""
    out = []
    for marker in sorted(log_dir.glob(f"*.mcap{MARK}")):
        first = marker.with_name(marker.name.removesuffix(MARK))
        parts = [(p, 0) for p in sorted(log_dir.glob(f"{first.stem}_*.mcap"))]
        out.append(RunFiles(first, 0.0, [(first, 0), *parts]))
    return out


@dataclass(frozen=True)
class Keep:
    """``[log] keep_days`` and ``keep_gib`` (0: no bound by that measure), and the
    room one more part needs (``part_mib``: a size split's ``split_mib`` and the
    chunk it may pass it by; 0: the largest part in the directory)."""

    days: float = 0.0
    gib: float = 0.0
    part_mib: float = 0.0

    @property
    def enabled(self) -> bool:
        return self.days > 0 or self.gib > 0


KEEP_ALL = Keep()


def keep_of(log: LogConfig) -> Keep:
    """The bounds of ``[log]``; a part's room is ``split_mib`` and one chunk."""
    part = log.split_mib + log.chunk_kib / 1024 if log.split_mib > 0 else 0.0
    return Keep(log.keep_days, log.keep_gib, part)


def enforce(log_dir: Path, current: Path, now_s: float, keep: Keep) -> Removal:
    """Remove what :func:`plan` says, after finishing any interrupted removal."""
    for run in leftovers(log_dir):
        remove(run)
    runs = runs_in(log_dir)
    largest = max((n for r in runs for _, n in r.parts), default=0)
    reserve = round(keep.part_mib * 2**20) if keep.part_mib > 0 else largest
    removal = plan(runs, current, now_s, keep.days, keep.gib, reserve)
    for run in removal.removed:
        remove(run)
    return removal
