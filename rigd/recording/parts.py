"""A run split into files, as rosbag2 splits a bag: by duration or by size.

A daemon that flies for days must not keep one file's index in memory until the
file closes, nor leave one unbounded file whose summary a crash loses. So the
writer closes the file (summary, footer) and goes on in the next one. Each is a
complete MCAP with the run's metadata; the first keeps the run's name and the
others add ``_0001``, ``_0002``, … before ``.mcap``, which sorts them after it and
before the next run (``_`` sorts after ``.``). The metadata of each says which
part it is and which file the run began in.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

_PART = re.compile(r"^(?P<stem>.+)_(?P<n>\d{4,})$")


@dataclass(frozen=True)
class Split:
    """When to start the next file: after ``s`` seconds of the run's time or ``mib``
    MiB in the file, whichever comes first (0: never by that measure)."""

    s: float = 0.0
    mib: float = 0.0

    @property
    def enabled(self) -> bool:
        return self.s > 0 or self.mib > 0

    def due(self, elapsed_ns: int, size_bytes: int) -> bool:
        return (self.s > 0 and elapsed_ns >= self.s * 1e9) or (
            self.mib > 0 and size_bytes >= self.mib * 2**20
        )


NO_SPLIT = Split()


def part_path(first: Path, n: int) -> Path:
    """The ``n``-th file of the run that began in ``first`` (0 is ``first`` itself)."""
    return first if n == 0 else first.with_name(f"{first.stem}_{n:04d}{first.suffix}")


def part_of(path: Path) -> tuple[Path, int]:
    """The run's first file and this file's part number, from the name alone."""
    m = _PART.match(path.stem)
    if m is None:
        return path, 0
    return path.with_name(m["stem"] + path.suffix), int(m["n"])


def following_parts(path: Path) -> list[Path]:
    """``path`` and the run's parts after it that exist, in order."""
    first, n = part_of(path)
    parts = [path]
    while (nxt := part_path(first, n + len(parts))).is_file():
        parts.append(nxt)
    return parts


def part_metadata(
    metadata: dict[str, dict[str, str]], first: Path, n: int, split: Split
) -> dict[str, dict[str, str]]:
    """The run's metadata for its ``n``-th file (unchanged when the run never splits)."""
    if not split.enabled:
        return metadata
    rigd = dict(metadata.get("rigd", {}))
    rigd.update(part=str(n), first_file=first.name, split_s=str(split.s), split_mib=str(split.mib))
    return {**metadata, "rigd": rigd}
