"""The control socket: ``rigd/service/ctl_requests.py`` served on a Unix socket.

It runs in the daemon's event loop, beside the cycle but never inside it. A
request is answered in the slack right after a cycle, when the next deadline is
furthest away, not whenever it happens to arrive: answered as it came, a request
would land on a deadline now and then, and in the 500 Hz bench 150 bad
requests a second nearly doubled the p99 lateness. What else keeps a client
from disturbing the loop:

- one request per cycle per client (one per event-loop pass when no cycles
  run), and at most ``ctl.requests_per_s`` per client: beyond it the server
  stops reading, and the kernel's socket buffer slows the sender down;
- a request is at most ``MAX_REQUEST_BYTES``; a longer line gets an error reply
  and the connection is closed (the rest of it cannot be told from a request);
- at most ``ctl.max_clients`` connections; a client that does not read its
  replies (more than ``MAX_PENDING_BYTES`` waiting) is dropped, so replies never
  pile up in the daemon's memory.

The socket is mode 0660: the service's user and group (operators in it) only.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import socket
import stat
from pathlib import Path

import structlog

from rigd.core.clock import Clock
from rigd.core.requests import MAX_REQUEST_BYTES, RequestError, WatchRequest, parse_request
from rigd.core.runner import Runner
from rigd.errors import RigdError
from rigd.service.ctl_requests import apply, encode, error_reply, snapshot
from rigd.units import NS

log = structlog.get_logger("rigd.service.ctl_socket")

MAX_PENDING_BYTES = 256 * 1024
SOCKET_NAME = "rigd.sock"


class CtlError(RigdError, OSError):
    """The control socket could not be set up."""


def socket_path(configured: str) -> Path | None:
    """The configured path, else ``$RUNTIME_DIRECTORY/rigd.sock`` (systemd's
    RuntimeDirectory=), else none: a run by hand has no socket unless asked."""
    if configured:
        return Path(configured)
    runtime = os.environ.get("RUNTIME_DIRECTORY", "").split(":")[0]
    return Path(runtime) / SOCKET_NAME if runtime else None


def check_path(path: Path) -> None:
    """Before anything is opened: can a socket be made there (its directory exists
    and is ours to write), and is it not another rigd's. Raises :class:`CtlError`."""
    folder = path.parent
    if not folder.is_dir():
        raise CtlError(f"{path}: {folder}: no such directory")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise CtlError(f"{path}: {folder}: not writable")
    _refuse_if_live(path)


class _Bucket:
    """A token bucket on the injected clock: ``rate`` requests a second, bursts of
    ``rate`` (at most one second's worth)."""

    def __init__(self, rate: float, now_ns: int) -> None:
        self.rate = rate
        self.tokens = rate
        self.t_ns = now_ns

    def wait_s(self, now_ns: int) -> float:
        """Take one token; how long to wait first (0 when one is there)."""
        self.tokens = min(self.rate, self.tokens + self.rate * (now_ns - self.t_ns) / NS)
        self.t_ns = now_ns
        self.tokens -= 1.0
        return 0.0 if self.tokens >= 0 else -self.tokens / self.rate


class CtlServer:
    def __init__(self, runner: Runner, path: Path, clock: Clock) -> None:
        self.runner = runner
        self.path = path
        self.clock = clock
        self.requests = 0
        self.rejected = 0
        self._server: asyncio.Server | None = None
        self._clients: set[asyncio.Task[None]] = set()
        self._slot: asyncio.Future[None] | None = None
        self.waiting = asyncio.Event()  # set while requests wait for the next cycle
        self._last_cycle_ns: int | None = None
        runner.after_cycle.append(self._cycle_done)

    def _cycle_done(self, now_ns: int, late_ns: int) -> None:
        """After each cycle (the control path: one attribute test when nobody waits)."""
        self._last_cycle_ns = now_ns
        slot = self._slot
        if slot is not None:
            self._slot = None
            self.waiting.clear()
            if not slot.done():
                slot.set_result(None)

    async def _after_a_cycle(self) -> None:
        """Wait for the slack after the next cycle; at once (one loop pass) when the
        cycles are not running (not started yet, or a stall: serve anyway)."""
        last = self._last_cycle_ns
        if last is None or self.clock.now_ns() - last > 2 * self.runner.period_ns:
            await asyncio.sleep(0)
            return
        if self._slot is None:
            self._slot = asyncio.get_running_loop().create_future()
        self.waiting.set()
        await asyncio.shield(self._slot)  # shared: one waiter's cancel must not end it

    async def start(self) -> None:
        _refuse_if_live(self.path)
        old = os.umask(0o117)  # born 0660: no moment where others could connect
        try:
            self._server = await asyncio.start_unix_server(
                self._client, path=str(self.path), limit=MAX_REQUEST_BYTES
            )
        except OSError as exc:
            raise CtlError(f"{self.path}: {exc.strerror or exc}") from None
        finally:
            os.umask(old)
        log.info("ctl listening", socket=str(self.path))

    async def close(self) -> None:
        if self._server is None:
            return
        self._server.close()
        for task in list(self._clients):
            task.cancel()
        await asyncio.gather(*self._clients, return_exceptions=True)
        await self._server.wait_closed()
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()
        self._server = None

    async def _client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        assert task is not None
        if len(self._clients) >= self.runner.cfg.ctl.max_clients:
            writer.write(encode(error_reply("too many ctl clients")))
            writer.close()
            return
        self._clients.add(task)
        watch: asyncio.Task[None] | None = None
        bucket = _Bucket(self.runner.cfg.ctl.requests_per_s, self.clock.now_ns())
        rejected = 0
        try:
            while not writer.is_closing():
                try:
                    line = await reader.readuntil(b"\n")
                except asyncio.IncompleteReadError:
                    break  # the client closed
                except asyncio.LimitOverrunError:
                    rejected += 1
                    _send(writer, error_reply(f"request longer than {MAX_REQUEST_BYTES} bytes"))
                    break
                await self._after_a_cycle()
                reply, wants_watch = self._answer(line)
                rejected += not reply["ok"]
                _send(writer, reply)
                if wants_watch is not None and watch is None:
                    watch = asyncio.create_task(self._watch(writer, wants_watch.hz))
                # The rate bound, by not reading.
                wait_s = bucket.wait_s(self.clock.now_ns())
                if wait_s > 0:
                    await asyncio.sleep(wait_s)
        except ConnectionError:
            pass
        except asyncio.CancelledError:
            # close() at shutdown. Ending normally, not cancelled: asyncio's stream
            # server would otherwise report the cancellation as an error.
            pass
        finally:
            if watch is not None:
                watch.cancel()
            writer.close()
            self._clients.discard(task)
            if rejected:
                log.warning("ctl rejected", requests=rejected)

    def _answer(self, line: bytes) -> tuple[dict[str, object], WatchRequest | None]:
        self.requests += 1
        t_ns = self.clock.now_ns()
        try:
            request = parse_request(line)
            reply = apply(self.runner, request, t_ns)
        except RequestError as exc:
            self.rejected += 1
            return error_reply(str(exc)), None
        if request.cmd not in ("status", "watch"):
            log.info("ctl", **request.model_dump(exclude={"steps"}), state=reply.get("state"))
        return reply, request if isinstance(request, WatchRequest) else None

    async def _watch(self, writer: asyncio.StreamWriter, hz: float) -> None:
        """The status, ``hz`` times a second, until the client goes."""
        with contextlib.suppress(ConnectionError):
            while not writer.is_closing():
                await asyncio.sleep(1.0 / hz)
                await self._after_a_cycle()
                _send(writer, {"ok": True, "status": snapshot(self.runner, self.clock.now_ns())})


def _send(writer: asyncio.StreamWriter, reply: dict[str, object]) -> None:
    if writer.is_closing():
        return
    if writer.transport.get_write_buffer_size() > MAX_PENDING_BYTES:
        log.warning("ctl client dropped", reason="not reading its replies")
        writer.close()
        return
    writer.write(encode(reply))


def _refuse_if_live(path: Path) -> None:
    """A socket file a live daemon answers on is another rigd: refuse. One nobody
    answers on is left by a crash: remove it."""
    if not path.exists():
        return
    if not stat.S_ISSOCK(path.stat().st_mode):
        raise CtlError(f"{path}: exists and is not a socket")
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as probe:
        try:
            probe.connect(str(path))
        except ConnectionRefusedError:
            path.unlink()
            return
        except OSError as exc:
            raise CtlError(f"{path}: {exc.strerror or exc}") from None
    raise CtlError(f"{path}: another rigd is listening on it")
