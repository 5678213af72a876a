"""The MCAP writers, thread and process, against one contract: readable files,
no NaN, the precision records have, a hand-off that never blocks."""

from __future__ import annotations

import json
import math
import os
import signal
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader

from rigd.recording.mcapfile import McapSink
from rigd.recording.writer import ProcessMcapSink

BACKENDS: dict[str, Callable[..., Any]] = {"thread": McapSink, "process": ProcessMcapSink}
backend = pytest.mark.parametrize("make", BACKENDS.values(), ids=BACKENDS.keys())


@backend
def test_writes_channels_metadata_and_no_nan(tmp_path: Path, make: Callable[..., Any]) -> None:
    """Every channel and the metadata are in the file; non-finite values are null."""
    path = tmp_path / "run.mcap"
    sink = make(path, {"config": {"json": "{}"}}, wall_start_ns=1_700_000_000 * 10**9)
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
        cycles = [
            json.loads(m.data) for _, _, m in make_reader(fh).iter_messages(topics=["/rigd/cycle"])
        ]
    assert [c["t"] for c in cycles] == [float(k) for k in range(10)]


@backend
def test_cycle_records_are_logged_to_the_precision_they_have(
    tmp_path: Path, make: Callable[..., Any]
) -> None:
    """Times to 1 µs, the angle to 6 significant digits, the values derived from it
    to 5; the replay's comparison uses the same rounding, so re-execution still
    matches bit for bit."""
    from rigd.recording.mcapfile import compact_cycle

    rec = {
        "t": 1.23456789,
        "late": 3.3333e-5,
        "theta": 1.2345678901,
        "omega": -0.0123456789,
        "u": None,
        "state": "RUN",
    }
    assert compact_cycle(rec) == {
        "t": 1.234568,
        "late": 3.3e-5,
        "theta": 1.23457,
        "omega": -0.012346,
        "u": None,
        "state": "RUN",
    }
    path = tmp_path / "run.mcap"
    sink = make(path, {}, 0)
    sink.cycle(1, rec)
    sink.close()
    with path.open("rb") as fh:
        reader = make_reader(fh)
        (logged,) = [json.loads(m.data) for _, _, m in reader.iter_messages(topics=["/rigd/cycle"])]
    assert logged == compact_cycle(rec)


def test_chunk_compression_caps_the_search_depth_and_keeps_the_level() -> None:
    """The chunks are zstd frames any reader decompresses, with their size in the
    header. Level 15 searches at most 2² candidates; a level that searches fewer
    (level 1) is used as zstd defines it."""
    import zstandard

    from rigd.recording.mcapfile import ZSTD_MAX_SEARCH_LOG, _LevelledZstd

    data = b"".join(
        json.dumps({"t": k / 500, "theta": math.sin(k / 50), "state": "RUN"}).encode()
        for k in range(2000)
    )
    level = _LevelledZstd.level
    try:
        _LevelledZstd.level = 15
        capped = _LevelledZstd.compress(data)
        params = zstandard.ZstdCompressionParameters.from_level(
            15, source_size=len(data), search_log=ZSTD_MAX_SEARCH_LOG
        )
        assert capped == zstandard.ZstdCompressor(compression_params=params).compress(data)
        assert capped != zstandard.ZstdCompressor(level=15).compress(data)
        _LevelledZstd.level = 1
        assert _LevelledZstd.compress(data) == zstandard.ZstdCompressor(level=1).compress(data)
    finally:
        _LevelledZstd.level = level
    assert zstandard.frame_content_size(capped) == len(data)
    assert zstandard.ZstdDecompressor().decompress(capped) == data


def _cycles_in(path: Path) -> list[float]:
    with path.open("rb") as fh:
        messages = make_reader(fh).iter_messages(topics=["/rigd/cycle"])
        return [json.loads(m.data)["t"] for _, _, m in messages]


def test_stalled_writer_process_never_blocks_the_hand_off(tmp_path: Path) -> None:
    """With the writer process stopped (SIGSTOP), 20 000 hand-offs and pumps all
    return: the pipe fills, then the buffer, then each new record is dropped and
    counted. After SIGCONT the file holds exactly the records kept, in order."""
    path = tmp_path / "run.mcap"
    sink = ProcessMcapSink(path, {}, 0, max_buffer_bytes=64 << 10, batch_s=0.0)
    os.kill(sink._proc.pid, signal.SIGSTOP)  # the one way to stall a real process
    try:
        for k in range(20_000):
            sink.cycle(k, {"t": float(k), "theta": 0.5 + k * 1e-4, "state": "RUN"})
            sink.pump()
    finally:
        os.kill(sink._proc.pid, signal.SIGCONT)
    assert 0 < sink.dropped < 20_000
    sink.close()
    kept = 20_000 - sink.dropped
    assert _cycles_in(path) == [float(k) for k in range(kept)]


def test_buffer_limit_drops_and_counts_before_any_pump(tmp_path: Path) -> None:
    """Without a pump, the buffer stops at its limit: every further record is
    dropped and counted, and close() still writes all that was kept."""
    path = tmp_path / "run.mcap"
    sink = ProcessMcapSink(path, {}, 0, max_buffer_bytes=4096)
    for k in range(5000):
        sink.cycle(k, {"t": float(k)})
    assert 0 < sink.dropped < 5000
    sink.close()
    assert _cycles_in(path) == [float(k) for k in range(5000 - sink.dropped)]


def test_unwritable_log_is_a_clear_error_at_start(tmp_path: Path) -> None:
    """A log path that cannot be created fails at construction with LogError, and
    the writer process does not linger."""
    from rigd.errors import LogError

    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(LogError, match="cannot create log"):
        ProcessMcapSink(blocker / "sub" / "run.mcap", {}, 0)


def test_process_hand_off_makes_no_syscall_only_pump_writes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Handing records to the writer process touches no fd (the cycle never waits on
    the pipe); the pump, after the command is sent, is what writes. The same guard
    catches the pump, so it can fail."""
    sink = ProcessMcapSink(tmp_path / "run.mcap", {}, 0, batch_s=0.0)
    calls: list[str] = []
    real_write = os.write

    def spy(fd: int, data: bytes) -> int:
        calls.append("write")
        return real_write(fd, data)

    monkeypatch.setattr(os, "write", spy)
    for k in range(100):
        sink.cycle(k, {"t": float(k)})
        sink.event(k, {"t": float(k), "kind": "x"})
    assert calls == []
    sink.pump()
    assert calls == ["write"]
    monkeypatch.undo()
    sink.close()
    assert _cycles_in(tmp_path / "run.mcap") == [float(k) for k in range(100)]


ABANDON_ON_A_FULL_DISK = """
import resource, signal, sys
from pathlib import Path
from rigd.recording.mcapfile import McapFile
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
log = McapFile(Path(sys.argv[1]), {}, 0, chunk_kib=1, raw=False)
resource.setrlimit(resource.RLIMIT_FSIZE, (20_000, resource.RLIM_INFINITY))
try:
    for k in range(100_000):
        log.write(("/rigd/cycle", k, {"t": k / 500, "theta": k * 1e-4, "state": "RUN"}))
except OSError as exc:
    print("write failed:", exc.errno)
log.abandon()
print("abandoned")
"""


def test_abandon_after_a_full_disk_closes_without_raising(tmp_path: Path) -> None:
    """Once a write failed for a full disk (RLIMIT_FSIZE, as in the fault matrix),
    abandoning the file closes it without a second error from its buffer's flush
    (it raised EFBIG again, and the log writer died with a traceback)."""
    import subprocess
    import sys

    r = subprocess.run(
        [sys.executable, "-c", ABANDON_ON_A_FULL_DISK, str(tmp_path / "full.mcap")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.split("\n")[:2] == ["write failed: 27", "abandoned"]


def test_the_writer_runs_below_the_daemon_but_is_never_idle(tmp_path: Path) -> None:
    """The writer process is an ordinary task ``nice`` steps below its parent: not
    SCHED_IDLE, which a busy process starved of all CPU (a start refused, a stop
    that took a minute)."""
    sink = ProcessMcapSink(tmp_path / "run.mcap", {}, 0, nice=7)
    try:
        pid = sink._proc.pid
        assert os.sched_getscheduler(pid) == os.SCHED_OTHER
        assert os.getpriority(os.PRIO_PROCESS, pid) == os.getpriority(os.PRIO_PROCESS, 0) + 7
    finally:
        sink.close()


def test_a_writer_that_does_not_answer_is_not_a_log_dir_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A writer process too slow to answer (here its interpreter sleeps at start-up,
    as one starved by a busy host would) is a WriterStartError, which `rigd run`
    reports as the host's failure (exit 1, retried by the unit), not as a config
    error naming log.dir (exit 2, never retried). The process does not linger."""
    from rigd.errors import WriterStartError
    from rigd.recording import writer

    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text("import time\ntime.sleep(30)\n")  # allowed: the child
    monkeypatch.setenv("PYTHONPATH", f"{site}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    monkeypatch.setattr(writer, "START_TIMEOUT_S", 0.5)
    with pytest.raises(WriterStartError, match="did not answer within"):
        ProcessMcapSink(tmp_path / "run.mcap", {}, 0)


def test_a_writer_that_cannot_finish_is_cut_within_the_bound(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """close() waits CLOSE_TIMEOUT_S at most (the unit's stop budget), then ends the
    writer and says the file is cut and salvageable: it never waits on a writer
    that gets no CPU."""
    from rigd.errors import LogError
    from rigd.recording import writer

    monkeypatch.setattr(writer, "CLOSE_TIMEOUT_S", 0.3)
    sink = ProcessMcapSink(tmp_path / "run.mcap", {}, 0, batch_s=0.0)
    sink.cycle(0, {"t": 0.0})
    sink.pump()
    os.kill(sink._proc.pid, signal.SIGSTOP)  # a writer that gets no CPU
    with pytest.raises(LogError, match=r"did not finish within 0\.3 s: the file is cut"):
        sink.close()
    assert sink._proc.returncode is not None
