"""The reference firmware on its simulated board as a device of rigd's
:class:`~rigd.sim.virtual.VirtualLink`: the daemon's runner flies the firmware on
a simulated clock, both real code, neither knowing. The board's true angle is
kept for every frame the firmware sends, keyed by the frame's own ``t_us``, so a
test judges rigd's angle the way a scope on the beam would."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from rigd.config import RigConfig, SimConfig
from rigd.core.experiments import StepFromRest
from rigd.core.protocol import FrameType
from rigd.core.records import CycleRecord
from rigd.core.sink import MemorySink
from rigd.sim import firmware
from rigd.sim.virtual import VirtualRig, frame_type_of
from rigfw.app import Firmware
from rigfw.proto import ORIENT8, ORIENT16
from simrig.beam import Beam
from simrig.hal import MemoryLink, SimHal, VirtualClock, firmware_settings


class FirmwareDevice:
    """What VirtualLink asks of a device (``advance``, ``receive``, ``closed``,
    ``cfg``), played by the firmware: its loop steps on its own µs deadlines, the
    host's bytes reach it at the step after they arrive."""

    def __init__(self, cfg: SimConfig, frame_type: FrameType, **board: Any) -> None:
        self.cfg = cfg
        params = {**firmware.beam_params(cfg, frame_type), **board}
        self.beam = Beam(params)
        self.clock = VirtualClock()
        self.link = MemoryLink()
        hal = SimHal(self.beam, self.clock, self.link)
        kind = ORIENT8 if frame_type is FrameType.ORIENT8 else ORIENT16
        settings = firmware_settings(params, self.beam)
        self.fw = Firmware(hal, frame_type=kind, rate_hz=params["rate_hz"], **settings)
        self.closed = False
        self.truth: dict[int, float] = {}  # frame t_us → the beam's true angle then (rad)
        # frame t_us → the angle between the firmware's "up" and the true one (rad)
        self.up_error: dict[int, float] = {}
        self._pending: list[tuple[int, bytes]] = []  # (arrival ns, bytes) to the device
        self._next_ns = 0

    def receive(self, data: bytes, t_ns: int) -> None:
        self._pending.append((t_ns, data))

    def advance(self, t_ns: int) -> list[tuple[int, bytes]]:
        out: list[tuple[int, bytes]] = []
        period_ns = self.fw.period_us * 1000
        while self._next_ns <= t_ns:
            now_ns = self._next_ns
            arrived = [d for t, d in self._pending if t <= now_ns]
            self._pending = [(t, d) for t, d in self._pending if t > now_ns]
            for data in arrived:
                self.link.to_device += data
            self.clock.now_us = now_ns // 1000
            sent = self.fw.frames_sent
            self.fw.step(self.clock.now_us)
            if self.fw.frames_sent != sent:
                self.truth[self.fw._t32] = self.beam.theta
                self.up_error[self.fw._t32] = self._up_error()
            if self.link.from_device:
                out.append((now_ns, bytes(self.link.from_device)))
                self.link.from_device.clear()
            self._next_ns += period_ns
        return out

    def _up_error(self) -> float:
        m, true = self.fw.fusion.m, self.beam.attitude()[2]
        dot = m[6] * true[0] + m[7] * true[1] + m[8] * true[2]
        return math.acos(max(-1.0, min(1.0, dot)))


class Steps(StepFromRest):
    """From rest, a step to each of ``targets_deg`` in turn, ``each_s`` apart, then
    land: the trajectory mode's steps as a user flies them."""

    def __init__(self, targets_deg: list[float], each_s: float) -> None:
        super().__init__(targets_deg[0], hold_s=each_s * len(targets_deg), max_wait_s=40.0)
        self.targets_deg, self.each_s = targets_deg, each_s

    def observe(self, record: CycleRecord) -> None:
        super().observe(record)
        if self.stepped_at is not None and not self.land:
            k = int((record["t"] - self.stepped_at) // self.each_s)
            self.target_rad = math.radians(self.targets_deg[min(k, len(self.targets_deg) - 1)])


@dataclass
class Flight:
    """rigd's angle against the board's true one, for every cycle in RUN from the
    first step on: (s since that step, rigd's − true angle in degrees, the angle
    between the firmware's "up" and the true one in degrees)."""

    errors: list[tuple[float, float, float]]
    faults: list[Any]
    stats: dict[str, Any]

    def during(self, start_s: float, end_s: float) -> list[tuple[float, float, float]]:
        return [e for e in self.errors if start_s <= e[0] < end_s]


def fly_steps(cfg: RigConfig, steps: Steps, **board: Any) -> Flight:
    """The daemon's runner flies ``steps`` on the firmware's simulated board."""
    dev = FirmwareDevice(cfg.sim, frame_type_of(cfg), **board)
    sink = MemorySink()
    VirtualRig(cfg, None, sink=sink, experiment=steps, device=dev).run()
    assert steps.stepped_at is not None, "the run never made its first step"
    errors = [
        (c["t"] - steps.stepped_at, math.degrees(c["theta"] - dev.truth[c["frame_us"]]),
         math.degrees(dev.up_error[c["frame_us"]]))
        for c in sink.cycles
        if c["state"] == "RUN" and c["theta"] is not None and c["frame_us"] in dev.truth
        and c["t"] >= steps.stepped_at
    ]  # fmt: skip
    faults = [e for e in sink.events if e.get("kind") == "fault"]
    return Flight(errors, faults, dev.fw.stats())
