"""``rigd export RUN.mcap --to run.parquet``: the run's cycles and events as tables.
``rigd export --dataset DIR LOGS…``: runs into a lab's Parquet dataset.

The cycles go to the file named (Parquet or CSV, by its suffix), one row per
cycle with the record's own column types; the events to ``run.events.parquet``
(or ``.csv``) beside it. A cut log exports up to its cut, and says so.

With ``--dataset``, every run in the logs given (files, or directories of
them) goes into DIR's three tables, runs, steps and cycles, partitioned by rig
and date the Hive way (rigd.replay.dataset); a run exported again replaces its
own files. DuckDB (``pip install 'rigd[lab]'``), Spark or Trino query it in place.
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
    p.add_argument(
        "log", type=Path, nargs="+",
        help="a run's MCAP file (complete or cut); with --dataset, files or directories",
    )  # fmt: skip
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--to", type=Path, metavar="FILE", help="run.parquet or run.csv")
    where.add_argument(
        "--dataset", type=Path, metavar="DIR", help="add the runs to a Parquet dataset"
    )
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


def _to_dataset(logs: list[Path], root: Path) -> None:
    from rigd.replay.dataset import export_run
    from rigd.replay.logfile import NotARun
    from rigd.replay.runindex import first_files

    missing = [str(p) for p in logs if not p.exists()]
    if missing:
        raise ConfigError("log", "", f"no such file or directory: {', '.join(missing)}")
    firsts = first_files(logs)
    cycles = cut = 0
    skipped: list[str] = []
    for first in firsts:
        try:
            done = export_run(first, root)
        except NotARun as exc:  # a service killed before its log's first flush, say
            skipped.append(str(exc))
            continue
        cycles, cut = cycles + done.cycles, cut + done.cut
    n = len(firsts) - len(skipped)
    print(f"{root}: {n} runs, {cycles} cycles (runs/, steps/, cycles/ by rig and date)")
    if cut:
        print(f"{cut} of them cut: exported up to their cut")
    for why in skipped:
        print(f"skipped, no run in it: {why}")


def main(argv: Sequence[str]) -> int:
    args = build_parser().parse_args(list(argv))
    try:
        if args.to is not None and args.to.suffix not in FORMATS:
            raise ConfigError("--to", "", f"must end in {' or '.join(FORMATS)}")
        if args.to is not None and len(args.log) != 1:
            raise ConfigError("log", "", "--to takes one run; --dataset DIR takes many")
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            raise ConfigError(
                "rigd export", "", "needs pyarrow: pip install 'rigd[export]'"
            ) from None
        if args.dataset is not None:
            _to_dataset(args.log, args.dataset)
            return 0
        cycles, events, end = export(args.log[0], args.to, sys.stderr.isatty())
    except (ConfigError, ValueError, OSError) as exc:
        print(f"rigd export: {exc}".splitlines()[0], file=sys.stderr)
        return EXIT_USAGE
    print(f"{args.to}: {cycles} cycles; {events_path(args.to)}: {events} events")
    if end != "clean":
        print(f"the log is cut ({end}): exported up to its cut")
    return 0
