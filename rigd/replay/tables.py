"""A run as tables: one row per cycle, one per event, typed from the records.

The cycle table's columns are :class:`~rigd.core.records.CycleRecord`'s fields
with their own types (float64, int64, bool, string; a value the cycle did not
have is null), after ``log_time``, the message's wall-clock time (UTC, ns). The
events have one column per key any event carries; a key whose values are not
all of one scalar type (a fault's ``values``, a calibration's vectors) is its
JSON text. The cycles arrive in record batches, so an export of an hour at
500 Hz streams to its file instead of holding the run as Python objects.
"""

from __future__ import annotations

import typing
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import orjson
import pyarrow as pa

from rigd.core.records import CycleRecord
from rigd.replay.logfile import CYCLE_TOPIC, Source, as_run, open_run
from rigd.replay.mcapscan import McapScan, ScanReport

EVENT_TOPIC = "/rigd/event"
BATCH_ROWS = 65_536
_SCALARS: dict[type, pa.DataType] = {
    float: pa.float64(),
    int: pa.int64(),
    bool: pa.bool_(),
    str: pa.string(),
}


def _arrow_type(hint: Any) -> pa.DataType:
    """The column type of one CycleRecord field: its type, or its one non-None type."""
    kinds = [a for a in typing.get_args(hint) if a is not type(None)] or [hint]
    if len(kinds) != 1 or kinds[0] not in _SCALARS:
        raise TypeError(f"CycleRecord field of type {hint!r} has no column type")
    return _SCALARS[kinds[0]]


def cycle_schema() -> pa.Schema:
    hints = typing.get_type_hints(CycleRecord)  # NotRequired and Annotated stripped
    fields = [pa.field(name, _arrow_type(hint)) for name, hint in hints.items()]
    return pa.schema([pa.field("log_time", pa.timestamp("ns", tz="UTC")), *fields])


@dataclass
class RunTables:
    """What :func:`read_run` returns: the tables, and how the log ended."""

    cycles: pa.Table
    events: pa.Table
    report: ScanReport

    @property
    def cut(self) -> bool:
        return not self.report.clean


class Reader:
    """One pass over a run: :meth:`cycle_batches` yields the cycles in batches and
    gathers the events, which :meth:`events` then returns as a table."""

    def __init__(
        self,
        path: Source,
        progress: Callable[[int], None] | None = None,
        parts: Sequence[Path] | None = None,
        columns: Sequence[str] | None = None,
    ) -> None:
        # one line for a file that is no run, before anything is written
        self.run = as_run(path)
        files = self.run.parts if parts is None else parts
        self.scan = McapScan(files, (CYCLE_TOPIC, EVENT_TOPIC), progress=progress)
        self.schema = _chosen(cycle_schema(), columns)
        self._events: list[tuple[int, dict[str, Any]]] = []
        self.cycles = 0

    def cycle_batches(self) -> Iterator[pa.RecordBatch]:
        names = self.schema.names
        cols: dict[str, list[Any]] = {n: [] for n in names}
        for topic, log_time, data in self.scan:
            rec = orjson.loads(data)
            if topic == EVENT_TOPIC:
                self._events.append((log_time, rec))
                continue
            rec["log_time"] = log_time
            for name in names:
                cols[name].append(rec.get(name))
            self.cycles += 1
            if len(cols["log_time"]) >= BATCH_ROWS:
                yield pa.RecordBatch.from_pydict(cols, schema=self.schema)
                cols = {n: [] for n in names}
        if cols["log_time"] or not self.cycles:
            yield pa.RecordBatch.from_pydict(cols, schema=self.schema)

    def events(self) -> pa.Table:
        return events_table(self._events)


def _chosen(schema: pa.Schema, columns: Sequence[str] | None) -> pa.Schema:
    """``log_time`` and the columns asked for, in the record's order (all of them
    when ``columns`` is None); a name that is no column is refused."""
    if columns is None:
        return schema
    unknown = [c for c in columns if c not in schema.names]
    if unknown:
        raise ValueError(f"no cycle column {unknown[0]!r}; the columns: {', '.join(schema.names)}")
    wanted = {"log_time", *columns}
    return pa.schema([f for f in schema if f.name in wanted])


def _event_column(values: list[Any]) -> pa.Array:
    kinds = {type(v) for v in values if v is not None}
    if kinds == {int, float}:
        kinds = {float}  # a number logged as 1 in one event and 1.5 in the next
    if len(kinds) == 1 and (kind := kinds.pop()) in _SCALARS:
        return pa.array(values, type=_SCALARS[kind])
    return pa.array(
        [None if v is None else orjson.dumps(v).decode() for v in values], type=pa.string()
    )


def events_table(events: list[tuple[int, dict[str, Any]]]) -> pa.Table:
    """The events as a table: ``log_time``, then every key in the order first seen."""
    keys: dict[str, None] = {}
    for _, ev in events:
        keys.update(dict.fromkeys(ev))
    columns: dict[str, pa.Array] = {
        "log_time": pa.array([lt for lt, _ in events], type=pa.timestamp("ns", tz="UTC"))
    }
    for key in keys:
        columns[key] = _event_column([ev.get(key) for _, ev in events])
    return pa.table(columns)


def read_run(path: str | Source, progress: Callable[[int], None] | None = None) -> RunTables:
    """The run in ``path`` as Arrow tables (a cut log: up to its cut; see ``.cut``).

    Raises :class:`rigd.replay.logfile.NotARun` for a file that holds no rigd run.
    """
    reader = Reader(Path(path) if isinstance(path, str) else path, progress)
    cycles = pa.Table.from_batches(list(reader.cycle_batches()), schema=reader.schema)
    return RunTables(cycles, reader.events(), reader.scan.report)


def dataframe(
    path: str | Path,
    table: str = "cycles",
    library: str = "pandas",
    columns: Sequence[str] | None = None,
) -> Any:
    """The run's ``"cycles"`` or ``"events"`` as a pandas or polars DataFrame;
    ``columns`` (of the cycles) reads only those, with ``log_time``.

    The frame holds the whole run: making the one of an hour at 500 Hz, every
    column, peaks at about 800 MB. A longer run is read a part at a time with
    :func:`dataframes`.

    >>> df = dataframe("run.mcap")                      # doctest: +SKIP
    >>> df.set_index("t")[["theta", "setpoint", "u"]].plot()  # doctest: +SKIP
    """
    _check(table, library)
    reader = Reader(Path(path), columns=columns)
    return _frame(reader, table, library)


def dataframes(
    path: str | Path,
    table: str = "cycles",
    library: str = "pandas",
    columns: Sequence[str] | None = None,
) -> Iterator[Any]:
    """The run as :func:`dataframe` gives it, one DataFrame per part of a split run
    (``[log] split_mib``), each read when asked for and let go after: a run of
    days in the memory of one part.

    >>> parts = dataframes("run.mcap", columns=["late"])  # doctest: +SKIP
    >>> worst_s = max(df["late"].max() for df in parts)  # doctest: +SKIP
    """
    _check(table, library)
    run = open_run(Path(path))
    for part in run.parts:
        yield _frame(Reader(run, parts=(part,), columns=columns), table, library)


def _check(table: str, library: str) -> None:
    if table not in ("cycles", "events"):
        raise ValueError(f"table must be 'cycles' or 'events', not {table!r}")
    if library not in ("pandas", "polars"):
        raise ValueError(f"library must be 'pandas' or 'polars', not {library!r}")


def _frame(reader: Reader, table: str, library: str) -> Any:
    if table == "events":
        for _ in reader.cycle_batches():
            pass  # the events are gathered on the way
        arrow = reader.events()
    else:
        arrow = pa.Table.from_batches(list(reader.cycle_batches()), schema=reader.schema)
    if library == "pandas":
        return arrow.to_pandas()
    import polars

    return polars.from_arrow(arrow)
