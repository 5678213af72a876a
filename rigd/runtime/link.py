"""The hardware link: the serial port, through pyserial-asyncio-fast.

The link only moves bytes and stamps their arrival with the injected clock;
framing and policy belong to the cycle. Received chunks wait in a list until
the next cycle takes them (read → update → write).
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import Any

import serial
import serial_asyncio_fast

from rigd.core.clock import Clock
from rigd.core.protocol import FrameSpotter
from rigd.errors import LinkError


class _Protocol(asyncio.Protocol):
    def __init__(self, link: SerialLink) -> None:
        self.link = link

    def data_received(self, data: bytes) -> None:
        self.link.on_bytes(data)

    def connection_lost(self, exc: Exception | None) -> None:
        self.link.on_lost(exc)


class SerialLink:
    def __init__(self, port: str, baudrate: int, clock: Clock) -> None:
        self.port = port
        self.baudrate = baudrate
        self.clock = clock
        self.up = False
        self.lost_reason = ""
        self.bytes_rx = 0
        self.bytes_tx = 0
        self.write_errors = 0
        self._rx: list[tuple[int, bytes]] = []
        self._transport: Any = None
        self.rx_event: asyncio.Event | None = None  # set when bytes are waiting
        self.pending_bytes = 0  # received since the last take_rx
        self.last_arrival_ns = 0
        # The loops that wake on frames: called when bytes complete an orientation
        # frame (either type); frames_ready counts them since the last take_rx.
        self.on_ready: Callable[[], None] | None = None
        self.frames_ready = 0
        self._spotter = FrameSpotter()

    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        self.rx_event = asyncio.Event()
        try:
            # exclusive: a second daemon (or anything else that locks the port) on the
            # same stand is refused, not left to command the motor beside this one.
            self._transport, _ = await serial_asyncio_fast.create_serial_connection(
                loop, lambda: _Protocol(self), self.port, baudrate=self.baudrate, exclusive=True
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise LinkError(f"cannot open {self.port}: {exc}") from exc
        # Bytes the device sent before we opened are old news.
        self._transport.serial.reset_input_buffer()
        self.up = True

    def on_bytes(self, data: bytes) -> None:
        now = self.clock.now_ns()
        self._rx.append((now, data))
        self.bytes_rx += len(data)
        self.pending_bytes += len(data)
        self.last_arrival_ns = now
        if self.on_ready is not None:
            found = self._spotter.feed(data)
            self.frames_ready += found
            if found:
                self.on_ready()
        if self.rx_event is not None:
            self.rx_event.set()

    @property
    def newest_frame_seq(self) -> int | None:
        """The sequence number of the newest orientation frame in (the spotter's)."""
        return self._spotter.newest_seq

    def on_lost(self, exc: Exception | None) -> None:
        self.up = False
        self.lost_reason = str(exc) if exc else "closed"
        if self.rx_event is not None:
            self.rx_event.set()  # wake anyone waiting: there is news

    def take_rx(self) -> list[tuple[int, bytes]]:
        chunks, self._rx = self._rx, []
        self.pending_bytes = 0
        self.frames_ready = 0
        if self.rx_event is not None:
            self.rx_event.clear()
        return chunks

    def send(self, data: bytes) -> None:
        if not self.up or self._transport is None:
            return
        try:
            self._transport.write(data)
            self.bytes_tx += len(data)
        except (serial.SerialException, OSError):
            self.write_errors += 1

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None


def check_port(path: str) -> None:
    """Fail early, with a clear reason, on a port that is missing or not a tty."""
    import os

    try:
        fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    except OSError as exc:
        raise LinkError(f"cannot open: {exc.strerror or exc}") from None
    try:
        if not os.isatty(fd):
            raise LinkError("not a tty")
    finally:
        os.close(fd)
