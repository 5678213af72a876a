"""``rigd export RUN.mcap --to run.parquet``: the run's cycles and events as tables.

The cycles go to the file named (Parquet or CSV, by its suffix), one row per
cycle with the record's own column types; the events to ``run.events.parquet``
(or ``.csv``) beside it. A cut log exports up to its cut, and says so.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rigd.cli.replay import progress_bar
from rigd.core.runner import EXIT_USAGE
from rigd.errors import ConfigError

FORMATS = (".parquet", ".csv")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rigd export", description=__doc__)
    p.add_argument("log", type=Path, help="a run's MCAP file (complete or cut)")
    p.add_argument("--to", type=Path, required=True, metavar="FILE", help="run.parquet or run.csv")
    return p


def events_path(cycles: Path) -> Path:
    """``run.parquet`` → ``run.events.parquet``."""
    return cycles.with_name(f"{cycles.stem}.events{cycles.suffix}")


def _writer(path: Path, schema: Any) -> Any:
    if path.suffix == ".parquet":
        import pyarrow.parquet as pq

        return pq.ParquetWriter(path, schema, compression="zstd")
    import pyarrow.csv as pacsv

    return pacsv.CSVWriter(path, schema)


def export(log: Path, to: Path, show_progress: bool = False) -> tuple[int, int, str]:
    """Write the tables; the cycles, the events and how the log ended."""
    from rigd.replay.logfile import open_run
    from rigd.replay.tables import Reader

    run = open_run(log)
    with progress_bar(run.size_bytes, show_progress) as tick:
        reader = Reader(run, tick)
        writer = _writer(to, reader.schema)
        try:
            for batch in reader.cycle_batches():
                writer.write_batch(batch)
        finally:
            writer.close()
    events = reader.events()
    with _writer(events_path(to), events.schema) as ev_writer:
        ev_writer.write_table(events)
    return reader.cycles, events.num_rows, reader.scan.report.end


def main(argv: Sequence[str]) -> int:
    args = build_parser().parse_args(list(argv))
    try:
        if args.to.suffix not in FORMATS:
            raise ConfigError("--to", "", f"must end in {' or '.join(FORMATS)}")
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            raise ConfigError(
                "rigd export", "", "needs pyarrow: pip install 'rigd[export]'"
            ) from None
        cycles, events, end = export(args.log, args.to, sys.stderr.isatty())
    except (ConfigError, ValueError, OSError) as exc:
        print(f"rigd export: {exc}".splitlines()[0], file=sys.stderr)
        return EXIT_USAGE
    print(f"{args.to}: {cycles} cycles; {events_path(args.to)}: {events} events")
    if end != "clean":
        print(f"the log is cut ({end}): exported up to its cut")
    return 0
