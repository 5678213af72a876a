"""One contract, every link backend: the in-process virtual rig and a serial port
to `rigd sim` on a real pty, each with the ideal device and with a stand drawn
from the population (an IMU through a fusion, a soft-timed loop with pauses,
USB-CDC's delivery). The runner must not be able to tell them apart."""

from __future__ import annotations

import asyncio
import subprocess
import sys
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import AbstractAsyncContextManager, asynccontextmanager
from dataclasses import dataclass
from typing import Protocol

import pytest

from rigd.config import RigConfig
from rigd.core.clock import SimClock
from rigd.core.protocol import Decoder, FrameType, Orientation, Status, encode_command
from rigd.runtime.hostclock import MonotonicClock
from rigd.runtime.link import SerialLink
from rigd.sim import population
from rigd.sim.device import SimDevice
from rigd.sim.virtual import VirtualLink


class AnyLink(Protocol):
    @property
    def up(self) -> bool: ...
    def take_rx(self) -> list[tuple[int, bytes]]: ...
    def send(self, data: bytes) -> None: ...


@dataclass
class Backend:
    link: AnyLink
    wait: Callable[[], Awaitable[None]]  # until more bytes may be there


STAND = 0  # a soft-timed loop with pauses, the sensor beside the motor (docs/stands.md)


@asynccontextmanager
async def virtual(stand: int | None = None) -> AsyncIterator[Backend]:
    clock = SimClock()
    cfg = RigConfig() if stand is None else population.draw(stand).apply(RigConfig())
    link = VirtualLink(SimDevice(cfg.sim, FrameType.orientation(cfg.serial.frame_type)), clock)

    async def wait() -> None:
        clock.advance(1_000_000)

    yield Backend(link, wait)


@asynccontextmanager
async def serial_pty(stand: int | None = None) -> AsyncIterator[Backend]:
    flags = [] if stand is None else ["--stand", f"random:{stand}"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "rigd", "sim", "--lifeline", *flags],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        port = proc.stdout.readline().split()[1]
        link = SerialLink(port, 115200, MonotonicClock())
        await link.open()

        async def wait() -> None:
            assert link.rx_event is not None
            await asyncio.wait_for(link.rx_event.wait(), 5.0)

        yield Backend(link, wait)
        link.close()
    finally:
        assert proc.stdin is not None
        proc.stdin.close()
        proc.wait(10)


BACKENDS: dict[str, Callable[[], AbstractAsyncContextManager[Backend]]] = {
    "virtual": virtual,
    "serial-pty": serial_pty,
    "virtual-stand": lambda: virtual(STAND),
    "serial-pty-stand": lambda: serial_pty(STAND),
}


async def exchange(
    b: Backend, until: Callable[[list[object]], bool], arm: bool, max_waits: int = 2000
) -> tuple[list[object], list[int], Decoder]:
    """Answer every chunk with a command, as the daemon does, until ``until(frames)``."""
    dec = Decoder()
    frames: list[object] = []
    arrivals: list[int] = []
    for _ in range(max_waits):
        await b.wait()
        for t, chunk in b.link.take_rx():
            arrivals.append(t)
            frames += dec.feed(chunk)
        b.link.send(encode_command(0, 0, arm))
        if until(frames):
            break
    return frames, arrivals, dec


@pytest.mark.parametrize("backend", BACKENDS)
def test_frames_arrive_intact_and_in_order(backend: str) -> None:
    """The device's orientation and status frames arrive CRC-clean, in sequence,
    with non-decreasing arrival times."""

    async def scenario() -> None:
        async with BACKENDS[backend]() as b:
            frames, arrivals, dec = await exchange(
                b, lambda fs: sum(isinstance(f, Orientation) for f in fs) >= 100, arm=False
            )
            orient = [f for f in frames if isinstance(f, Orientation)]
            assert len(orient) >= 100
            assert any(isinstance(f, Status) for f in frames)
            assert dec.stats.crc_errors == 0 and dec.stats.seq_gaps == 0
            assert arrivals == sorted(arrivals)
            assert b.link.up

    asyncio.run(scenario())


@pytest.mark.parametrize("backend", BACKENDS)
def test_arm_handshake_is_acknowledged(backend: str) -> None:
    """ARM with throttle 0, repeated, makes the device report armed; ARM clear
    makes it report disarmed again."""

    def armed(fs: list[object]) -> bool:
        return any(isinstance(f, Status) and f.armed for f in fs)

    async def scenario() -> None:
        async with BACKENDS[backend]() as b:
            frames, _, _ = await exchange(b, armed, arm=True)
            assert armed(frames)
            frames, _, _ = await exchange(
                b, lambda fs: any(isinstance(f, Status) and not f.armed for f in fs), arm=False
            )
            assert not [f for f in frames if isinstance(f, Status)][-1].armed

    asyncio.run(scenario())
