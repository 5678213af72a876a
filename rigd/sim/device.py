"""The simulated MCU, sans-I/O: bytes in, bytes out, time passed in.

It plays the firmware's side of protocol v1 (see docs/protocol.md, "Device
rules") and drives :class:`BeamPlant` at 1 kHz. Its orientation matrix is, with
``device = "ideal"``, the true attitude of a randomly mounted sensor with white
noise and a slow heading drift; with ``device = "imu"``, what an MPU6050 at its
pose on the beam reads, through a 6-axis fusion (rigd.sim.attitude). Either way
the frame type quantises it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rigd.config import SimConfig
from rigd.core.beam import curve
from rigd.core.orientation import Mat3, rot
from rigd.core.protocol import (
    PC_TO_MCU,
    STATUS_ARMED,
    STATUS_SENSOR_FAULT,
    STATUS_WATCHDOG,
    THROTTLE_FULL,
    Command,
    Decoder,
    FrameType,
    encode_orientation,
    encode_status,
    rate_counts,
)
from rigd.sim.attitude import ImuAttitude
from rigd.sim.faults import FaultPlan
from rigd.sim.imu import rows_of
from rigd.sim.plant import BeamPlant
from rigd.sim.timing import SoftLoop
from rigd.units import NS

STEP_NS = 1_000_000  # plant integration step: 1 kHz
RateCounts = tuple[int, int, int]  # a frame's rate, RATE_SCALE counts about x, y, z
UP = np.array([0.0, 0.0, 1.0])


def random_rotation(seed: int | None) -> Mat3:
    """A uniformly random sensor mounting (identity when ``seed`` is None)."""
    if seed is None:
        return np.eye(3)
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return np.asarray(q, dtype=np.float64)


@dataclass(slots=True)
class DeviceCounters:
    commands: int = 0
    ignored_throttle: int = 0  # non-zero throttle refused until a re-arm
    watchdog_trips: int = 0
    frames_sent: int = 0
    frames_dropped: int = 0
    frames_corrupted: int = 0
    bytes_corrupted: int = 0
    motor_cut_ns: int = -1  # device time the watchdog last cut a running motor


class SimDevice:
    def __init__(self, cfg: SimConfig, frame_type: FrameType, faults: FaultPlan | None = None):
        self.cfg = cfg
        self.frame_type = frame_type
        self.faults = faults or FaultPlan()
        self.plant = BeamPlant(cfg.plant)
        self.plant.blocked = self.faults.blocked
        self.plant.s.theta = math.radians(self.faults.start_deg)
        self.rng = np.random.default_rng(cfg.seed)
        self.mount = random_rotation(cfg.mounting_seed)
        h = math.radians(cfg.heading_deg)
        self._across = np.array([-math.sin(h), math.cos(h), 0.0])
        axis0 = np.array([math.cos(h), math.sin(h), 0.0])
        self.axis_world = rot(self._across, math.radians(self.faults.mount_tilt_deg)) @ axis0
        self.decoder = Decoder(accept=PC_TO_MCU)
        self.counters = DeviceCounters()
        self.t_ns = 0
        self.armed = False
        self.watchdog_flag = False
        self.throttle = 0  # applied, 0…10000
        self.last_cmd_ns = 0
        self.closed = False
        self._seq = {FrameType.STATUS: 0, frame_type: 0}
        # The MCU runs on its own crystal: its loop ticks, frame schedule and
        # timestamps are in device time, clock_ppm off the host's.
        self._dev_ns = 0
        self._rate = 1.0 + cfg.clock_ppm * 1e-6
        self._next_frame_ns = round(NS / cfg.frame_rate_hz)  # device time, as scheduled
        # a soft-timed loop samples each frame late, or after a pause (its own draws)
        self.soft = SoftLoop(cfg.timing, np.random.default_rng(cfg.seed + 0x50F7))
        self._frame_at_ns = self.soft.sample_ns(self._next_frame_ns)
        self._theta_before = 0.0  # the beam at the tick before (a sample between ticks)
        self._rate_from: tuple[float, int] | None = None  # (θ, device ns) at the last frame
        self._next_status_ns = round(NS / cfg.status_rate_hz)
        # (t_us, raw, rate) of a frozen sensor; (raw, rate) of a stuck one
        self._frozen: tuple[int, list[int], RateCounts | None] | None = None
        self._stuck: tuple[list[int], RateCounts | None] | None = None
        self._invalid_left = self.faults.invalid_frames
        # Every frame as it was before any corruption, and the true beam angle at each
        # orientation frame (MCU µs, degrees), when a test asks for them.
        self.sent_clean: list[bytes] | None = None
        self.trace: list[tuple[int, float]] | None = None
        self.imu: ImuAttitude | None = None
        if cfg.device == "imu":
            axis = (float(self.axis_world[0]), float(self.axis_world[1]), float(self.axis_world[2]))
            boot = self.true_matrix(0.0)
            self.imu = ImuAttitude(cfg.imu, axis, self.mount, boot, STEP_NS / NS, self.rng)

    # -- host → device --------------------------------------------------------
    def receive(self, data: bytes, t_ns: int) -> None:
        for frame in self.decoder.feed(data):
            if isinstance(frame, Command):
                self._on_command(frame, t_ns)

    def _on_command(self, cmd: Command, t_ns: int) -> None:
        self.counters.commands += 1
        self.last_cmd_ns = t_ns
        if not cmd.arm:
            self.armed, self.throttle = False, 0
            return
        if not self.armed:
            if cmd.throttle == 0 or self.faults.arm_any_throttle:  # the re-arm handshake
                self.armed, self.watchdog_flag = True, False
                self.throttle = cmd.throttle
            else:
                self.counters.ignored_throttle += 1
            return
        self.throttle = cmd.throttle

    # -- device → host --------------------------------------------------------
    def _host_ns(self, dev_ns: int) -> int:
        """The host's time of a device time (they differ by clock_ppm)."""
        return dev_ns if self._rate == 1.0 else round(dev_ns / self._rate)

    def next_tick_ns(self) -> int:
        """When (host time) the MCU's loop next ticks (every 1 ms of device time)."""
        return self._host_ns(self._dev_ns + STEP_NS)

    def advance(self, t_ns: int) -> list[tuple[int, bytes]]:
        """Run the MCU up to host time ``t_ns``; the frames it sent, with their send times."""
        out: list[tuple[int, bytes]] = []
        while not self.closed:
            tick_ns = self._host_ns(self._dev_ns + STEP_NS)
            if tick_ns > t_ns:
                break
            self._dev_ns += STEP_NS
            self.t_ns = tick_ns
            self._tick(out)
        return out

    def _tick(self, out: list[tuple[int, bytes]]) -> None:
        t_ns, t_s, f = self.t_ns, self._dev_ns / NS, self.faults
        if f.active(f.close_at_s, t_s):
            self.closed = True
            return
        if t_ns - self.last_cmd_ns > self.cfg.watchdog_ms * 1e6 and not f.no_watchdog:
            if self.armed:
                self.counters.watchdog_trips += 1
                if self.throttle > 0:
                    self.counters.motor_cut_ns = t_ns
            self.armed, self.throttle, self.watchdog_flag = False, 0, True
        self.plant.gravity_scale = math.cos(f.tip_rad(t_s))
        omega_before, self._theta_before = self.plant.s.omega, self.plant.s.theta
        self.plant.step(self.throttle / THROTTLE_FULL if self.armed else 0.0, STEP_NS / NS)
        if f.pushing(t_s):
            self._push()
        if self.imu is not None:
            self._sense(t_s, omega_before)
        if self.soft.ideal:  # sampled at the tick its schedule falls in
            if self._dev_ns >= self._next_frame_ns:
                self._next_frame_ns += round(NS / self.cfg.frame_rate_hz)
                if not f.active(f.stop_at_s, t_s):
                    self._emit(out, self._orientation_frame(t_s, self._dev_ns, 1.0))
        else:
            self._soft_frames(out, t_s)
        if self._dev_ns >= self._next_status_ns:
            self._next_status_ns += round(NS / self.cfg.status_rate_hz)
            self._emit(out, self._status_frame())

    def _soft_frames(self, out: list[tuple[int, bytes]], t_s: float) -> None:
        """The frames a soft-timed loop sampled since the last tick, each at its own
        time (the beam's state between the ticks, linearly), sent when sampled."""
        f = self.faults
        while self._frame_at_ns <= self._dev_ns:
            at = self._frame_at_ns
            self._next_frame_ns += round(NS / self.cfg.frame_rate_hz)
            self._frame_at_ns = self.soft.sample_ns(self._next_frame_ns)
            if not f.active(f.stop_at_s, t_s):
                share = 1.0 - (self._dev_ns - at) / STEP_NS
                frame = self._orientation_frame(at / NS, at, max(0.0, share))
                self._emit(out, frame, self._host_ns(at))

    def _push(self) -> None:
        """A hand moves the beam up at a fixed rate, whatever the thrust, to the stop:
        from where the tick began (the plant's own step already moved it; adding the
        hand's on top flew it at twice its rate, while the gyro read the hand's)."""
        s, stop = self.plant.s, math.radians(self.cfg.plant.stop_deg)
        rate = math.radians(self.faults.push_deg_s)
        s.theta = min(stop, self._theta_before + rate * STEP_NS / NS)
        s.omega = rate if s.theta < stop else 0.0

    def _emit(self, out: list[tuple[int, bytes]], frame: bytes, sent_ns: int | None = None) -> None:
        f = self.faults
        if f.drop_rate and self.rng.random() < f.drop_rate:
            self.counters.frames_dropped += 1
            return
        if self.sent_clean is not None:
            self.sent_clean.append(frame)
        if f.corrupt_rate:
            damaged = self._corrupt(frame)
            self.counters.frames_corrupted += damaged is not frame
            frame = damaged
        self.counters.frames_sent += 1
        out.append((self.t_ns if sent_ns is None else sent_ns, frame))

    def summary(self) -> dict[str, int | float | bool]:
        """What the device did, for whoever ran it (``rigd sim`` prints it at exit)."""
        c = self.counters
        return {
            "t_s": self.t_ns / NS,
            "armed": self.armed,
            "throttle": self.throttle,
            "last_command_s": self.last_cmd_ns / NS,
            "motor_cut_s": c.motor_cut_ns / NS if c.motor_cut_ns >= 0 else -1.0,
            "watchdog_trips": c.watchdog_trips,
            "commands": c.commands,
            "frames_sent": c.frames_sent,
            "frames_dropped": c.frames_dropped,
            "frames_corrupted": c.frames_corrupted,
            "bytes_corrupted": c.bytes_corrupted,
        }

    def _corrupt(self, frame: bytes) -> bytes:
        hits = self.rng.random(len(frame)) < self.faults.corrupt_rate
        if not hits.any():
            return frame
        buf = bytearray(frame)
        for k in np.flatnonzero(hits):
            buf[k] ^= 1 << int(self.rng.integers(8))
            self.counters.bytes_corrupted += 1
        return bytes(buf)

    def _status_frame(self) -> bytes:
        flags = (STATUS_ARMED if self.armed else 0) | (STATUS_WATCHDOG if self.watchdog_flag else 0)
        if self.faults.active(self.faults.sensor_fault_at_s, self.t_ns / NS):
            flags |= STATUS_SENSOR_FAULT
        seq = self._next_seq(FrameType.STATUS)
        return encode_status(seq, flags, self.throttle if self.armed else 0)

    def _next_seq(self, ft: FrameType) -> int:
        seq = self._seq[ft]
        self._seq[ft] = (seq + 1) & 0xFF
        return seq

    def _stand(self, t_s: float) -> Mat3 | None:
        """The stand's rotation in the world: tipped, shaken; None while upright."""
        tip_rad = self.faults.tip_rad(t_s)
        across_rad, along_rad = self.faults.shake(t_s)
        if not (tip_rad or across_rad or along_rad):
            return None
        tip = rot(self._across, tip_rad)
        if across_rad or along_rad:
            tip = rot(self._across, across_rad) @ rot(self.axis_world, along_rad) @ tip
        return tip

    def _sense(self, t_s: float, omega_before: float) -> None:
        """The IMU's sample of this tick and the fusion's step on it."""
        assert self.imu is not None
        s, dt_s = self.plant.s, STEP_NS / NS
        stand = self._stand(t_s)
        rows = (
            ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)) if stand is None else rows_of(stand)
        )
        alpha = (s.omega - omega_before) / dt_s  # an end stop's impact too
        self.imu.tick(
            rows, s.theta, s.omega, alpha, curve(self.cfg.plant.thrust_k or None, s.u_motor)
        )

    @property
    def device_ns(self) -> int:
        """The device's own clock (its frames' ``t_us`` is this in µs, wrapped)."""
        return self._dev_ns

    def true_matrix(self, t_s: float, theta: float | None = None) -> Mat3:
        """Sensor→world rotation at time ``t_s`` (the beam at ``theta``, else where it
        is): the true attitude, with the ideal device's heading drift."""
        stand = self._stand(t_s)
        drift = rot(UP, math.radians(self.cfg.heading_drift_deg_s * t_s))
        beam = rot(self.axis_world, self.plant.s.theta if theta is None else theta)
        if stand is not None:
            beam = stand @ beam
        return np.asarray(drift @ beam @ self.mount, dtype=np.float64)

    def _orientation_frame(self, t_s: float, at_ns: int, share: float) -> bytes:
        """The frame sampled at device time ``at_ns``, ``share`` of the way from the
        last tick to this one (1: at this tick)."""
        f = self.faults
        seq = self._next_seq(self.frame_type)
        theta = self.plant.s.theta
        if share < 1.0:
            theta = self._theta_before + share * (theta - self._theta_before)
        if self.trace is not None:
            self.trace.append((at_ns // 1000, math.degrees(theta)))
        if self._frozen is not None:  # the link still works; clock and content do not
            t_us, raw, rate = self._frozen
            return encode_orientation(seq, t_us, raw, self.frame_type, rate)
        m = self.true_matrix(t_s, theta) if self.imu is None else self.imu.matrix(share)
        if f.active(f.invalid_at_s, t_s) and self._invalid_left > 0:
            self._invalid_left -= 1
            m = 0.6 * m  # CRC-valid, but not a rotation
        if self.cfg.noise and self.imu is None:  # the IMU's noise is its sensors'
            m = m + self.rng.normal(scale=self.cfg.noise, size=(3, 3))
        scale, lim = (127.0, 127) if self.frame_type is FrameType.ORIENT8 else (16384.0, 32767)
        raw = np.clip(np.rint(m * scale), -lim, lim).astype(int).ravel().tolist()
        rate = self._rate_counts(theta, at_ns) if self.cfg.send_rate else None
        if f.active(f.freeze_at_s, t_s):  # the whole reading freezes, the gyro's too
            self._frozen = (at_ns // 1000, raw, rate)
        if f.active(f.stick_at_s, t_s):  # the content sticks; the timestamps do not
            self._stuck = self._stuck or (raw, rate)
            raw, rate = self._stuck
        return encode_orientation(seq, at_ns // 1000, raw, self.frame_type, rate)

    def _rate_counts(self, theta: float, at_ns: int) -> RateCounts:
        """The rate the frame carries (sensor axes), the mean over the interval since
        the last frame (docs/protocol.md): the IMU's, its bias estimate removed; the
        ideal device's, the beam's own turn about the bearing over the interval plus
        the gyro's white noise through its filter (the heading drift is the
        fusion's, not a motion a gyro sees)."""
        last, self._rate_from = self._rate_from, (theta, at_ns)
        if self.imu is not None:
            w = self.imu.rate()
        else:
            omega = 0.0
            if last is not None and at_ns > last[1]:
                omega = (theta - last[0]) / ((at_ns - last[1]) / NS)
            a = self.mount.T @ self.axis_world * omega
            sigma = math.radians(self.cfg.imu.gyro_noise_dps_rthz) * math.sqrt(self.cfg.imu.dlpf_hz)
            n = self.rng.normal(scale=sigma, size=3)
            w = (float(a[0] + n[0]), float(a[1] + n[1]), float(a[2] + n[2]))
        k = self.faults.rate_scale
        return rate_counts((w[0] * k, w[1] * k, w[2] * k))
