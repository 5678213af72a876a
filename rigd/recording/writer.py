"""The daemon's log writer: a child process, fed through a pipe.

Why a process. A writer thread shares the GIL with the loop. Each time the loop
released it (every syscall: the timer, the port write), the writer took it, and
the loop then waited up to a switch interval to get it back, mid-cycle. With no
other thread in the control process, that wait is gone.

The control path pickles each record (about 1 µs) into a bounded buffer. Once
per ``batch_s``, after a cycle has sent its command, :meth:`pump` writes the
buffer to the pipe without blocking. A full pipe keeps the bytes for the next
pump. A full buffer drops the new record and counts it. Nothing waits. Every
wake-up of the writer costs CPU (about 50 µs on the build machine's VM), so the
batch is 50 ms: 20 wake-ups a second, and at most 50 ms more in a crash.

The child does the rest: encoding, zstd, the file, a flush about once a second.
It ignores SIGINT and SIGTERM, because the daemon lands first and then closes
the pipe. On end of input, it finishes the file. So when the daemon alone dies,
even by SIGKILL, the log is complete up to its last pump. When the whole
service is killed, the file is cut and loses at most about a second.

Frames on the pipe: a 4-byte little-endian length, then a pickle. The first is
the header (path, metadata, options). The child answers ``OK`` or
``ERR <message>`` on its stdout, and ``ERR`` again if writing fails later.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import pickle
import select
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from rigd.errors import LogError, WriterStartError
from rigd.recording.live import LiveView
from rigd.recording.mcapfile import McapFile, TopicSink
from rigd.recording.parts import NO_SPLIT, Split
from rigd.recording.retention import KEEP_ALL, Keep

_LEN = struct.Struct("<I")
F_SETPIPE_SZ = 1031  # Linux: ask for a 1 MiB pipe, about 3 s of log at 1 kHz
PIPE_BYTES = 1 << 20
START_TIMEOUT_S = 15.0
# The landing takes up to landing.timeout_s (4 s); this and it stay inside the
# unit's TimeoutStopSec=15. A writer that keeps up needs well under a second.
CLOSE_TIMEOUT_S = 8.0
CHECK_NS = 1_000_000_000


class ProcessMcapSink(TopicSink):
    """A Sink whose MCAP file is written by a child process."""

    def __init__(
        self,
        path: Path,
        metadata: dict[str, dict[str, str]],
        wall_start_ns: int,
        chunk_kib: int = 128,
        flush_s: float = 1.0,
        raw: bool = True,
        zstd_level: int = 15,
        max_buffer_bytes: int = 4 << 20,
        batch_s: float = 0.05,
        live_port: int | None = None,
        split: Split = NO_SPLIT,
        nice: int = 10,
        keep: Keep = KEEP_ALL,
    ) -> None:
        self.path = path
        self.wall_start_ns = wall_start_ns
        self.dropped = 0
        self.error: str | None = None
        self._max_bytes = max_buffer_bytes
        self._batch_ns = round(batch_s * 1e9)
        self._next_write_ns = 0
        self._next_check_ns = 0
        self._buf = bytearray()
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "rigd.recording.writer"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
        )
        assert self._proc.stdin is not None and self._proc.stdout is not None
        self._out = self._proc.stdin.fileno()
        self._status = self._proc.stdout.fileno()
        header = {
            "path": str(path),
            "metadata": metadata,
            "wall_start_ns": wall_start_ns,
            "chunk_kib": chunk_kib,
            "flush_s": flush_s,
            "raw": raw,
            "zstd_level": zstd_level,
            "live_port": live_port,
            "split_s": split.s,
            "split_mib": split.mib,
            "nice": nice,
            "keep": (keep.days, keep.gib, keep.part_mib),
        }
        try:
            _write_all(self._out, _frame(header))
            answer = self._read_status(START_TIMEOUT_S)
        except OSError as exc:
            answer = f"the log writer did not start ({exc.strerror or exc})"
        if answer != "OK":
            exited = self._proc.poll()
            self._proc.kill()
            self._proc.wait()
            if answer.startswith("ERR "):  # the file itself: its directory, its permissions
                raise LogError(answer.removeprefix("ERR "))
            if not answer:
                answer = (
                    f"the log writer did not answer within {START_TIMEOUT_S:g} s"
                    if exited is None
                    else f"the log writer exited at start (status {exited})"
                )
            raise WriterStartError(answer)
        with contextlib.suppress(OSError):  # the default 64 KiB holds ~0.2 s at 1 kHz
            fcntl.fcntl(self._out, F_SETPIPE_SZ, PIPE_BYTES)
        os.set_blocking(self._out, False)
        os.set_blocking(self._status, False)

    # -- control path: never blocks -------------------------------------------
    def _put(self, item: tuple[str, int, Any]) -> None:
        if len(self._buf) >= self._max_bytes:
            self.dropped += 1
            return
        body = pickle.dumps(item, 5)
        self._buf += _LEN.pack(len(body))
        self._buf += body

    def pump(self) -> None:
        """Once per ``batch_s``: hand the buffer to the pipe, without blocking."""
        now = time.monotonic_ns()
        if now < self._next_write_ns:
            return
        self._next_write_ns = now + self._batch_ns
        if self._buf and self.error is None:
            try:
                n = os.write(self._out, self._buf)
            except BlockingIOError:
                n = 0  # the child is behind: keep the bytes for the next pump
            except OSError as exc:
                self.error = f"the log writer is gone ({exc.strerror or exc})"
                n = len(self._buf)
            del self._buf[:n]
        if now >= self._next_check_ns:
            self._next_check_ns = now + CHECK_NS
            self._poll_status()

    def close(self) -> None:
        """Hand over what is buffered, end the input, wait for the file to be finished."""
        if self.error is None and self._buf:
            os.set_blocking(self._out, True)
            try:
                _write_all(self._out, bytes(self._buf))
            except OSError as exc:
                self.error = f"the log writer is gone ({exc.strerror or exc})"
        self._buf.clear()
        assert self._proc.stdin is not None
        with contextlib.suppress(OSError):
            self._proc.stdin.close()
        try:
            self._proc.wait(CLOSE_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
            self.error = self.error or (
                f"the log writer did not finish within {CLOSE_TIMEOUT_S:g} s: the file is"
                " cut at its last flush (`rigd replay --salvage` makes it whole)"
            )
        os.set_blocking(self._status, True)
        self._poll_status()
        if self.error is None and self._proc.returncode != 0:
            self.error = f"the log writer exited with status {self._proc.returncode}"
        if self.error is not None:
            raise LogError(f"log {self.path}: {self.error}")

    # -- status from the child --------------------------------------------------
    def _read_status(self, timeout_s: float) -> str:
        ready, _, _ = select.select([self._status], [], [], timeout_s)
        if not ready:
            return ""
        line = b""
        while not line.endswith(b"\n"):
            chunk = os.read(self._status, 1)
            if not chunk:
                break
            line += chunk
        return line.decode(errors="replace").strip()

    def _poll_status(self) -> None:
        try:
            data = os.read(self._status, 4096)
        except BlockingIOError:
            return
        for line in data.decode(errors="replace").splitlines():
            if line.startswith("ERR ") and self.error is None:
                self.error = line[4:]


def _frame(obj: Any) -> bytes:
    body = pickle.dumps(obj, 5)
    return _LEN.pack(len(body)) + body


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view) :]


# -- the child ------------------------------------------------------------------


def _frames(buf: bytearray) -> list[Any]:
    """Unpickle every whole frame at the start of ``buf`` and remove them."""
    out, pos = [], 0
    while len(buf) - pos >= 4:
        (n,) = _LEN.unpack_from(buf, pos)
        if len(buf) - pos - 4 < n:
            break
        out.append(pickle.loads(buf[pos + 4 : pos + 4 + n]))
        pos += 4 + n
    del buf[:pos]
    return out


def _say(line: str) -> None:
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def _read_header(buf: bytearray) -> dict[str, Any] | None:
    """The first frame. The parent sends nothing else until the child says OK."""
    while True:
        got = _frames(buf)
        if got:
            header: dict[str, Any] = got[0]
            return header
        data = os.read(0, 1 << 16)
        if not data:
            return None
        buf += data


def _below_the_loop(nice: int) -> None:
    """An ordinary task ``nice`` steps below the daemon: the loop, which sleeps
    most of each period, wins the CPU when its timer fires, and the writer still
    gets its share beside a busy process. At nice 10 that share is a tenth of
    the weight of a nice-0 task: against two busy processes on two cores, about
    a tenth of a core, several times what it uses at 500 Hz (docs/performance.md).
    Not SCHED_IDLE, as before: that got no CPU at all while anything else wanted
    it, so the daemon's start and stop waited on a build for up to a minute.
    Done once the file is open, so that the start (the imports, the file) runs at
    the daemon's own priority. Raising one's own nice needs no privilege."""
    with contextlib.suppress(OSError):
        os.nice(nice)


def child_main() -> int:
    """Write the MCAP file that the parent streams in; finish it at end of input."""
    # The daemon lands first, then closes the pipe: a stop signal is not for us.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    # A file-size limit must be an error we report (EFBIG), like a full disk, not a kill.
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    buf = bytearray()
    header = _read_header(buf)
    if header is None:
        return 1
    try:
        log = McapFile(
            Path(header["path"]),
            header["metadata"],
            header["wall_start_ns"],
            header["chunk_kib"],
            header["raw"],
            header["zstd_level"],
            Split(header["split_s"], header["split_mib"]),
            Keep(*header["keep"]),
        )
    except LogError as exc:
        _say(f"ERR {exc}")
        return 1
    # Before the live view's threads, which inherit it (a thread's own on Linux).
    _below_the_loop(int(header["nice"]))
    live = None
    if header.get("live_port") is not None:
        try:
            live = LiveView(log.channels, int(header["live_port"]))
        except LogError as exc:
            log.abandon()
            Path(header["path"]).unlink(missing_ok=True)  # an empty file would only puzzle
            _say(f"ERR {exc}")
            return 1
        log.on_message = live.publish
    _say("OK")
    flush_s = float(header["flush_s"])
    try:
        _copy(log, buf, flush_s)
        log.finish()
    except (OSError, ValueError) as exc:
        _say(f"ERR cannot write log {header['path']}: {getattr(exc, 'strerror', None) or exc}")
        log.abandon()
        while os.read(0, 1 << 20):
            pass  # keep reading so the daemon is never blocked by us
        return 1
    finally:
        if live is not None:
            live.close()
    return 0


def _copy(log: Any, buf: bytearray, flush_s: float) -> None:
    next_flush = time.monotonic() + flush_s
    while True:
        for item in _frames(buf):
            log.write(item)
        wait = max(0.0, next_flush - time.monotonic())
        if select.select([0], [], [], wait)[0]:
            data = os.read(0, 1 << 20)
            if not data:
                for item in _frames(buf):
                    log.write(item)
                return
            buf += data
        if time.monotonic() >= next_flush:
            log.flush()  # closes the chunk: a crash of the whole service loses ≤ flush_s
            next_flush = time.monotonic() + flush_s


if __name__ == "__main__":
    sys.exit(child_main())
