"""The reference firmware's whole loop under CPython, on a virtual clock: the
simulated beam and MPU6050 behind its HAL, a host in the test that speaks
protocol v1 through rigd's own encoder and decoder (the two implementations
meet here before they meet over a pty)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from rigd.config import SimConfig
from rigd.core.protocol import Decoder, FrameType, Orientation, Status, encode_command
from rigd.sim import firmware
from rigfw.app import Firmware
from rigfw.proto import ORIENT16
from simrig.beam import Beam
from simrig.hal import MemoryLink, SimHal, VirtualClock

PERIOD_US = 5000


def beam_params(seed: int = 3) -> dict[str, Any]:
    """The seed's beam, as `rigd sim --firmware` hands it to the simulated board."""
    return {**firmware.beam_params(SimConfig(), FrameType.ORIENT16), "seed": seed}


class Host:
    """The test's side of the cable: one COMMAND a period (when ``sending``)."""

    def __init__(self, seed: int = 3) -> None:
        self.clock = VirtualClock()
        self.link = MemoryLink()
        self.cuts: list[tuple[float, bool]] = []
        self.beam = Beam(beam_params(seed))
        hal = SimHal(
            self.beam, self.clock, self.link, lambda t, on, quiet: self.cuts.append((t, on))
        )
        self.fw = Firmware(hal, frame_type=ORIENT16)
        self.decoder = Decoder()
        self.seq = 0
        self.sending = True
        self.frames: list[tuple[int, Orientation]] = []
        self.status: list[tuple[int, Status]] = []

    def run(self, seconds: float, throttle: int = 0, arm: bool = False) -> None:
        for _ in range(round(seconds * 1e6 / PERIOD_US)):
            if self.sending:
                self.link.to_device += encode_command(self.seq & 0xFF, throttle, arm)
                self.seq += 1
            self.fw.step(self.clock.ticks_us())
            for f in self.decoder.feed(bytes(self.link.from_device)):
                box = self.frames if isinstance(f, Orientation) else self.status
                box.append((self.clock.now_us, f))  # type: ignore[arg-type]
            self.link.from_device.clear()
            self.clock.sleep_us(PERIOD_US)

    def armed(self) -> bool:
        return bool(self.status[-1][1].flags & 0x01)


def matrix(f: Orientation) -> np.ndarray:
    return np.array(f.raw, dtype=float).reshape(3, 3) / 16384.0


def test_boot_then_frames_that_rigd_decodes_and_that_track_the_beam() -> None:
    host = Host()
    host.run(0.9)
    assert not host.frames  # measuring the gyro's bias at rest
    host.run(2.0)
    assert host.decoder.stats.crc_errors == 0 and host.decoder.stats.seq_gaps == 0
    assert 380 <= len(host.frames) <= 400 and 55 <= len(host.status) <= 60
    t_us = [f.t_us for _, f in host.frames]
    assert set(np.diff(t_us)) == {PERIOD_US}  # the MCU's clock in every frame
    m = matrix(host.frames[-1][1])
    assert np.allclose(m @ m.T, np.eye(3), atol=2e-4)
    true_up = np.array(host.beam.attitude()).T @ [0, 0, 1]
    assert math.degrees(math.acos(np.clip(m[2] @ true_up, -1, 1))) < 1.0


def test_arming_lift_and_the_watchdog_cut() -> None:
    host = Host()
    host.run(1.5)
    host.run(0.2, throttle=0, arm=True)
    assert host.armed()
    host.run(1.0, throttle=3000, arm=True)
    assert host.fw.gate.applied() == 3000 and host.beam.theta > math.radians(20)
    assert host.cuts == [(pytest.approx(1.705, abs=0.006), True)]
    host.sending = False  # the host freezes
    last_command_s = (host.clock.now_us - PERIOD_US) / 1e6
    host.run(0.3)
    off_s, on = host.cuts[-1]
    # off after 100 ms without a command, at the loop iteration that notices
    assert not on and 0.100 < off_s - last_command_s <= 0.100 + PERIOD_US / 1e6 + 1e-9
    assert host.status[-1][1].flags == 0x02 and host.status[-1][1].throttle_applied == 0
    host.sending = True
    host.run(0.5, throttle=3000, arm=True)  # a throttle without the re-arm: ignored
    assert not host.armed() and host.beam.u_cmd == 0
    host.run(0.2, throttle=0, arm=True)  # the re-arm handshake
    host.run(0.1, throttle=3000, arm=True)
    assert host.armed() and host.cuts[-1][1]


def test_a_sensor_fault_stops_the_frames_raises_the_bit_and_cuts_the_motor() -> None:
    host = Host()
    host.run(1.5)
    host.run(0.2, throttle=0, arm=True)
    host.run(0.5, throttle=3000, arm=True)
    frames_before = len(host.frames)
    host.fw.hal.chip.dead = True  # the I2C bus is gone
    host.run(0.5, throttle=3000, arm=True)
    assert len(host.frames) - frames_before <= 10  # 10 failed reads in a row, then none
    last = host.status[-1][1]
    assert last.flags & 0x04 and not last.armed and last.throttle_applied == 0
    assert host.beam.u_cmd == 0 and host.fw.stats()["sensor_fault"].startswith("I2C")
    host.run(0.5, throttle=0, arm=True)  # and no re-arm, ever
    assert not host.armed()


class StallOnce(SimHal):  # type: ignore[misc]
    """A board whose USB read blocks once for 8 ms (longer than a loop period)."""

    stall_at_us = 2_000_000

    def read_link(self) -> bytes | None:
        if self.stall_at_us is not None and self.clock.now_us >= self.stall_at_us:
            self.stall_at_us = None
            self.clock.sleep_us(8000)
        return super().read_link()  # type: ignore[no-any-return]


def test_a_missed_deadline_is_counted_and_reported_in_the_next_status() -> None:
    """The fixed-rate loop counts an iteration that ends after the next deadline,
    and the next STATUS carries bit 3 (docs/protocol.md); the one after is clear
    again, and the loop keeps its deadlines (no drift from the stall)."""
    clock, link = VirtualClock(), MemoryLink()
    hal = StallOnce(Beam(beam_params()), clock, link, lambda t, on, quiet: None)
    fw = Firmware(hal, frame_type=ORIENT16)
    fw.run(should_stop=lambda: clock.now_us >= 3_000_000)
    assert fw.overruns == 1
    status = [f for f in Decoder().feed(bytes(link.from_device)) if isinstance(f, Status)]
    late = [k for k, s in enumerate(status) if s.overrun]
    assert len(late) == 1 and not status[late[0] + 1].overrun
    assert 595 <= fw.iterations <= 601  # 3 s at 200 Hz: the stall cost no iteration
