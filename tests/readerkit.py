"""What tests/test_readers.py and bench/fuzz_readers.py share: every way to read a
log, an MCAP file's top-level records, and what a reader may answer a damaged log."""

from __future__ import annotations

import struct
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MAGIC = b"\x89MCAP0\r\n"


def readers(tmp: Path) -> dict[str, list[str]]:
    """Every way to read a log, as arguments before the log's path."""
    return {
        "summary": ["replay"],
        "json": ["replay", "--json"],
        "plot": ["replay", "--plot", str(tmp / "run.png")],
        "html": ["replay", "--html", str(tmp / "run.html")],
        "verify": ["replay", "--verify"],
        "what-if": ["replay", "--what-if", str(ROOT / "config" / "sim.toml")],
        "identify": ["identify"],
        "export": ["export", "--to", str(tmp / "run.parquet")],
    }


def records(data: bytes) -> list[tuple[int, int, int]]:
    """Each top-level record of an MCAP file: its opcode, first and past-last byte."""
    out, pos = [], len(MAGIC)
    while pos + 9 <= len(data):
        op, length = struct.unpack_from("<BQ", data, pos)
        out.append((op, pos, pos + 9 + length))
        pos += 9 + length
    return out


def verdict(rc: int, out: str, err: str, reader: str) -> str:
    """ "" when the answer is one a reader may give a damaged log (a real answer, or
    one line on stderr and exit 2), else what is wrong with it."""
    if rc == -1 or "Traceback" in out + err:  # the bench runs readers in-process: -1 is a raise
        return "traceback"
    if rc == 2:
        return "" if out == "" and len(err.strip().splitlines()) == 1 else "not one line"
    if rc not in ((0, 1) if reader == "verify" else (0,)):
        return f"exit {rc}"
    if "None" in out:
        return "None in the output"
    if reader == "summary" and not (out.startswith("rigd ") and " cycles" in out):
        return "no summary"
    return ""
