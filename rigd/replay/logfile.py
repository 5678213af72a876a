"""What a reader is given: a rigd log, or one line saying why it is not.

Every reader (``rigd replay`` in all its forms, ``identify``, ``export``, the
HTML report) asks :func:`open_run` first. It reads the file's head only (the
metadata rigd writes before its first chunk, then up to the first cycle), so a
long log costs one chunk, and it tells apart the three files that are not a
readable run: not MCAP at all, an MCAP that another program wrote, and a rigd
log cut before its first cycle. A log cut *after* some cycles is a run, read to
its cut.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from rigd.config import RigConfig
from rigd.recording.parts import following_parts, part_of
from rigd.replay.mcapscan import McapScan, ScanReport

CYCLE_TOPIC = "/rigd/cycle"


class NotARun(ValueError):
    """The file is no readable rigd run; ``str()`` is the one line to print."""


@dataclass(frozen=True)
class RunFile:
    path: Path  # the file the run (or the part asked for) begins in
    head: ScanReport  # the scan of the file's head, up to its first cycle
    config: RigConfig  # as run
    parts: tuple[Path, ...]  # every file to read, in order: path and the parts after it

    @property
    def size_bytes(self) -> int:
        return sum(p.stat().st_size for p in self.parts)


Source = Path | RunFile  # what a reader is given: a path, or a run already opened


def as_run(source: Source) -> RunFile:
    """The run a reader was given, opened once: a command opens its log at the start
    (to refuse it in one line) and hands the :class:`RunFile` down, so no reader
    reads the head again."""
    return source if isinstance(source, RunFile) else open_run(source)


def _one_run_in(directory: Path) -> Path:
    """Where the one run a directory holds begins: its first file, or its lowest
    part left when older parts were deleted."""
    runs: dict[Path, list[tuple[int, Path]]] = {}
    for f in directory.glob("*.mcap"):
        first, n = part_of(f)
        runs.setdefault(first, []).append((n, f))
    if len(runs) == 1:
        return min(next(iter(runs.values())))[1]
    if not runs:
        raise NotARun(f"{directory}: a directory without MCAP files")
    names = ", ".join(f.name for f in sorted(runs)[:3])
    raise NotARun(f"{directory}: {len(runs)} runs in the directory ({names}, …): name one")


def _head(path: Path) -> tuple[ScanReport, bool]:
    """The scan of a file's head, up to its first cycle; whether it has one."""
    scan = McapScan(path, (CYCLE_TOPIC,))
    for _ in scan:
        return scan.report, True
    return scan.report, False


def _parts(path: Path, rigd: dict[str, str]) -> tuple[Path, ...]:
    """``path`` and the parts of its run after it, each checked by its own metadata
    (the run it began in, its number); the first that is missing or not one ends them."""
    if "part" not in rigd:
        return (path,)  # a run that never split: no sibling is part of it
    parts = [path]
    for candidate in following_parts(path)[1:]:
        rep, _ = _head(candidate)
        theirs = rep.metadata.get("rigd", {})
        expected = int(rigd["part"]) + len(parts)
        if theirs.get("first_file") != rigd.get("first_file") or theirs.get("part") != str(
            expected
        ):
            break
        parts.append(candidate)
    return tuple(parts)


def _not_rigd(path: Path, rep: ScanReport) -> str:
    topics = sorted(set(rep.topics.values()))
    if any(t.startswith("/rigd/") for t in topics):
        return f"{path}: a damaged rigd log: its metadata is unreadable ({rep.end})"
    if rep.end.startswith("malformed") or not topics:
        return f"{path}: a damaged MCAP file ({rep.end}), no rigd run in it"
    return f"{path}: an MCAP file, but not a rigd log (its channels: {', '.join(topics[:5])})"


def open_run(path: Path) -> RunFile:
    """The run in ``path``, or :class:`NotARun` with the one line that says why.

    ``path`` is a log, the first file of a split run (its parts follow it), one
    of its parts (read from there on), or a directory holding one run."""
    if path.is_dir():
        path = _one_run_in(path)
    if not path.is_file():
        raise NotARun(f"{path}: no such file")
    rep, cycles = _head(path)
    if rep.end.startswith("not an MCAP"):
        raise NotARun(f"{path}: not an MCAP file (no MCAP magic at its start)")
    written_by_rigd = rep.library.startswith("rigd ")  # salvage writes "rigd … salvage"
    if "rigd" not in rep.metadata and not (written_by_rigd and not cycles and not rep.clean):
        raise NotARun(_not_rigd(path, rep))
    if not cycles:
        if rep.clean:
            raise NotARun(f"{path}: a complete rigd log with no cycles: the run ended first")
        raise NotARun(f"{path}: a rigd log cut before its first cycle ({rep.end})")
    try:
        config = RigConfig.model_validate_json(rep.metadata.get("config", {}).get("json", ""))
    except ValueError as exc:
        first = str(exc).splitlines()[0]
        raise NotARun(
            f"{path}: a damaged rigd log: its recorded config is unreadable ({first})"
        ) from None
    return RunFile(path, rep, config, _parts(path, rep.metadata["rigd"]))
