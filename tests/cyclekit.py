"""Drive a ControlCycle tick by tick with exact, hand-made wire frames.

For the boundary tests: every frame, arrival time and lateness is chosen by
the test, so a limit can be approached to the nanosecond.
"""

from __future__ import annotations

import math

import numpy as np

from rigd.config import RigConfig
from rigd.core.cycle import ControlCycle, CycleOutput
from rigd.core.inputs import CycleInput, RunInputs
from rigd.core.orientation import rot
from rigd.core.protocol import (
    PC_TO_MCU,
    STATUS_ARMED,
    Command,
    Decoder,
    FrameType,
    encode_orientation,
    encode_status,
)
from rigd.core.safety import State
from rigd.sim.device import random_rotation

UP = np.array([0.0, 0.0, 1.0])
AXIS = np.array([math.cos(0.4), math.sin(0.4), 0.0])
ACROSS = np.cross(UP, AXIS)


class Driver:
    def __init__(self, cfg: RigConfig | None = None, mounting_seed: int = 11) -> None:
        self.cfg = cfg or RigConfig()
        self.cycle = ControlCycle(self.cfg)
        self.period_ns = self.cfg.loop.period_ns
        self.t_ns = 0
        self.mount = random_rotation(mounting_seed)
        self.axis = AXIS
        self.seq = 0
        self.t_us = 0
        self.status_flags = 0
        self.commands: list[Command] = []
        self._dec = Decoder(PC_TO_MCU)

    def pose_frame(
        self,
        theta_rad: float,
        tip: float = 0.0,
        advance_us: int = 5000,
        frame_type: str = "orient16",
    ) -> bytes:
        m = rot(ACROSS, tip) @ rot(self.axis, theta_rad) @ self.mount
        ft = FrameType.orientation(frame_type)
        scale, lim = (127, 127) if ft is FrameType.ORIENT8 else (16384, 32767)
        raw = np.clip(np.rint(m * scale), -lim, lim).astype(int).ravel().tolist()
        self.t_us += advance_us
        self.seq = (self.seq + 1) & 0xFF
        return encode_orientation(self.seq, self.t_us, raw, ft)

    def raw_frame(self, raw: list[int], advance_us: int = 5000) -> bytes:
        self.t_us += advance_us
        self.seq = (self.seq + 1) & 0xFF
        return encode_orientation(self.seq, self.t_us, raw, FrameType.ORIENT16)

    def status(self, flags: int) -> bytes:
        return encode_status(0, flags, 0)

    def tick(
        self,
        *chunks: bytes,
        late_ns: int = 0,
        link_up: bool = True,
        stop: int = 0,
        dt_ns: int | None = None,
        arrival_ns: int | None = None,
        locked: str = "",
    ) -> CycleOutput:
        """One cycle, ``dt_ns`` after the previous one; ``chunks`` arrive just before it."""
        self.t_ns += self.period_ns if dt_ns is None else dt_ns
        at = self.t_ns - 1000 if arrival_ns is None else arrival_ns
        out = self.cycle.step(
            CycleInput(
                t_ns=self.t_ns,
                late_ns=late_ns,
                rx=[(at, c) for c in chunks],
                run=RunInputs(link_up=link_up, stop=stop, locked=locked),
            )
        )
        (cmd,) = self._dec.feed(out.tx)
        assert isinstance(cmd, Command)
        self.commands.append(cmd)
        return out

    @property
    def state(self) -> State:
        return self.cycle.snapshot.state

    def to_run(self, lift_step_rad: float = 0.004) -> None:
        """Rest until still, acknowledge ARM, lift until RUN: the normal start."""
        for _ in range(400):
            if self.state is State.ARMING:
                break
            self.tick(self.pose_frame(0.0))
        assert self.state is State.ARMING, self.state
        self.tick(self.pose_frame(0.0), self.status(STATUS_ARMED))
        assert self.state is State.LIFT
        theta = 0.0
        while self.state is State.LIFT:
            theta += lift_step_rad
            self.tick(self.pose_frame(theta), self.status(STATUS_ARMED))
        assert self.state is State.RUN, self.cycle.snapshot.fault
        self.theta = theta

    def hold(self, n: int, theta: float | None = None, **kw: float) -> CycleOutput:
        out = None
        for _ in range(n):
            out = self.tick(
                self.pose_frame(self.theta if theta is None else theta, **kw),
                self.status(STATUS_ARMED),
            )
        assert out is not None
        return out
