"""The MCAP writer: readable files, no NaN, the hand-off never blocks."""

from __future__ import annotations

import json
import math
from pathlib import Path

from mcap.reader import make_reader

from rigd.mcaplog import McapSink


def test_writes_channels_metadata_and_no_nan(tmp_path: Path) -> None:
    """Every channel and the metadata are in the file; non-finite values are null."""
    path = tmp_path / "run.mcap"
    sink = McapSink(path, {"config": {"json": "{}"}}, wall_start_ns=1_700_000_000 * 10**9)
    sink.cycle(1000, {"t": 1e-6, "theta": 0.5, "u": 0.1})
    sink.event(2000, {"t": 2e-6, "kind": "fault", "values": {"x": math.nan}})
    sink.rx(500, b"\xa5\x5a\x03", 0)
    sink.tx(1000, b"\x00\x01", 0)
    sink.stats(1000, {"t": 0.0})
    sink.close()
    with path.open("rb") as fh:
        reader = make_reader(fh)
        msgs = {c.topic: (json.loads(m.data), m.log_time) for _, c, m in reader.iter_messages()}
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert msgs["/rigd/event"][0]["values"]["x"] is None
    assert msgs["/rigd/cycle"][1] == 1_700_000_000 * 10**9 + 1000
    assert msgs["/rigd/rx"][0] == {"cycle": 0, "data": "pVoD"}
    assert meta["config"] == {"json": "{}"}


def test_full_queue_drops_and_counts_instead_of_blocking(tmp_path: Path) -> None:
    """With the writer not draining and the queue full, every further hand-off
    returns (the loop below would hang otherwise) and is counted as a drop; what
    was queued is still written at close, with the drop count in the stats."""
    path = tmp_path / "run.mcap"
    sink = McapSink(path, {}, 0, max_queue=10, batch_s=3600.0)
    for k in range(5000):
        sink.cycle(k, {"t": float(k)})
    sink.stats(5000, {"t": 5000.0})  # dropped too: the queue is still full
    assert sink.dropped == 4991
    sink.close()
    with path.open("rb") as fh:
        cycles = [json.loads(m.data) for _, _, m in make_reader(fh).iter_messages()]
    assert [c["t"] for c in cycles] == [float(k) for k in range(10)]


def test_cycle_records_are_logged_to_the_precision_they_have(tmp_path: Path) -> None:
    """Times to 1 µs, values to 6 significant digits; the replay's comparison uses
    the same rounding, so re-execution still matches bit for bit."""
    from rigd.mcaplog import compact_cycle

    rec = {"t": 1.23456789, "late": 3.3333e-5, "theta": 1.2345678901, "u": None, "state": "RUN"}
    assert compact_cycle(rec) == {
        "t": 1.234568,
        "late": 3.3e-5,
        "theta": 1.23457,
        "u": None,
        "state": "RUN",
    }
    path = tmp_path / "run.mcap"
    sink = McapSink(path, {}, 0)
    sink.cycle(1, rec)
    sink.close()
    with path.open("rb") as fh:
        (logged,) = [json.loads(m.data) for _, _, m in make_reader(fh).iter_messages()]
    assert logged == compact_cycle(rec)
