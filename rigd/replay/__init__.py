"""Reading runs back: ``rigd replay``, ``rigd export`` and, for notebooks, tables.

>>> from rigd.replay import dataframe, read_run     # doctest: +SKIP
>>> cycles = dataframe("run.mcap")                   # pandas; library="polars" too
>>> run = read_run("run.mcap")                       # pyarrow tables, run.cut if cut
>>> for part in dataframes("week.mcap"): ...         # a split run, a part at a time

Both need pyarrow (``pip install 'rigd[export]'``); they are imported on first use
so that the rest of the package does not pay for it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rigd.replay.logfile import NotARun
    from rigd.replay.tables import RunTables, dataframe, dataframes, read_run

__all__ = ["NotARun", "RunTables", "dataframe", "dataframes", "read_run"]


def __getattr__(name: str) -> Any:
    if name == "NotARun":
        from rigd.replay import logfile

        return logfile.NotARun
    if name in ("RunTables", "dataframe", "dataframes", "read_run"):
        from rigd.replay import tables

        return getattr(tables, name)
    raise AttributeError(f"module 'rigd.replay' has no attribute {name!r}")
