"""The attitude a ``device = "imu"`` simulated rig sends: its IMU's readings
(rigd.sim.imu) through its fusion (rigd.sim.fusion), one sample per 1 kHz tick.

At boot the device measures the gyro's bias while the beam hangs still, as
firmware does (the reference firmware averages 200 samples): what is left is
that average's error, and the bias' walk since. The fusion starts at the true
attitude: a real one starts from its first accelerometer reading with an
arbitrary heading, which the host never uses.
"""

from __future__ import annotations

import math

import numpy as np

from rigd.config import ImuConfig
from rigd.core.orientation import Mat3
from rigd.sim.fusion import Mahony, matrix_of, quat_of
from rigd.sim.imu import G_M_S2, Imu, Rows, Vec, cross, rows_of, t_apply

BOOT_SAMPLES = 200  # the bias measured at boot over this many samples


class ImuAttitude:
    def __init__(
        self,
        cfg: ImuConfig,
        axis: Vec,
        mount: Mat3,
        attitude: Mat3,
        dt_s: float,
        rng: np.random.Generator,
    ) -> None:
        """``axis``: the bearing's in the stand's axes; ``mount``: sensor → beam;
        ``attitude``: sensor → world at boot."""
        self.imu = Imu(cfg, axis, rows_of(mount), dt_s, rng)
        self.dt_s = dt_s
        error = rng.normal(scale=self.imu.gyro_sigma / math.sqrt(BOOT_SAMPLES), size=3)
        self.bias_estimate = [b + float(e) for b, e in zip(self.imu.bias, error, strict=True)]
        self.fusion = Mahony(
            quat_of(rows_of(attitude)), cfg.fusion_kp, cfg.fusion_ki, cfg.accel_gate_g
        )
        self.q_before = self.fusion.q  # at the tick before (a frame sampled between)
        self.accel_g: Vec = (0.0, 0.0, 1.0)
        self.gyro_rad_s: Vec = (0.0, 0.0, 0.0)
        # the sensor's position from the bearing in its own axes, for the lever arm
        self.r_sensor: Vec | None = (
            t_apply(rows_of(mount), self.imu.r_rest) if cfg.lever_arm else None
        )
        self._w_before: Vec | None = None
        self._w_sum, self._w_count = [0.0, 0.0, 0.0], 0  # the rates since the last frame

    def tick(self, stand: Rows, theta: float, omega: float, alpha: float, thrust: float) -> None:
        """One sample and one fusion step; ``stand`` is the stand's rotation in the
        world (tipped, shaken), (θ, θ̇, θ̈) the beam's, ``thrust`` a share of full."""
        up = t_apply(stand, (0.0, 0.0, 1.0))
        accel, gyro = self.imu.sample(up, theta, omega, alpha, thrust)
        b = self.bias_estimate
        self.q_before = self.fusion.q
        self.accel_g, self.gyro_rad_s = accel, gyro
        w = (gyro[0] - b[0], gyro[1] - b[1], gyro[2] - b[2])
        ws = self._w_sum
        ws[0], ws[1], ws[2] = ws[0] + w[0], ws[1] + w[1], ws[2] + w[2]
        self._w_count += 1
        if self.r_sensor is not None:
            accel = self._compensated(accel, w)
        self.fusion.update(w, accel, self.dt_s)

    def _compensated(self, accel: Vec, w: Vec) -> Vec:
        """The accelerometer less the sensor's own acceleration on the turning beam,
        α × r + ω × (ω × r), from the measured rate (α: its change since the last
        sample), in g."""
        r = self.r_sensor
        assert r is not None
        last, self._w_before = self._w_before, w
        if last is None:
            return accel
        k = 1.0 / self.dt_s
        alpha = ((w[0] - last[0]) * k, (w[1] - last[1]) * k, (w[2] - last[2]) * k)
        a1, a2 = cross(alpha, r), cross(w, cross(w, r))
        return tuple(accel[i] - (a1[i] + a2[i]) / G_M_S2 for i in range(3))  # type: ignore[return-value]

    def rate(self) -> Vec:
        """The mean rate since the last frame, its bias estimate removed (rad/s,
        sensor axes): what the fusion integrated over the frame's interval, as the
        device sends it (a device fusing faster than it sends averages, as PX4's
        delta angles do); the last sample's if none came since."""
        n, ws = self._w_count, self._w_sum
        if n == 0:
            g, b = self.gyro_rad_s, self.bias_estimate
            return (g[0] - b[0], g[1] - b[1], g[2] - b[2])
        self._w_sum, self._w_count = [0.0, 0.0, 0.0], 0
        return (ws[0] / n, ws[1] / n, ws[2] / n)

    def matrix(self, share: float = 1.0) -> Mat3:
        """The fusion's sensor → world, as the device sends it: ``share`` of the way
        from the last tick's to this one's (a sample between ticks)."""
        q = self.fusion.q
        if share < 1.0:
            p = self.q_before
            q = tuple(a + share * (c - a) for a, c in zip(p, q, strict=True))  # type: ignore[assignment]
            n = 1.0 / math.sqrt(sum(c * c for c in q))
            q = (q[0] * n, q[1] * n, q[2] * n, q[3] * n)
        return np.array(matrix_of(q), dtype=np.float64)
