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
from rigd.sim.imu import Imu, Rows, Vec, rows_of, t_apply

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

    def tick(self, stand: Rows, theta: float, omega: float, alpha: float, thrust: float) -> None:
        """One sample and one fusion step; ``stand`` is the stand's rotation in the
        world (tipped, shaken), (θ, θ̇, θ̈) the beam's, ``thrust`` a share of full."""
        up = t_apply(stand, (0.0, 0.0, 1.0))
        accel, gyro = self.imu.sample(up, theta, omega, alpha, thrust)
        b = self.bias_estimate
        self.q_before = self.fusion.q
        self.accel_g, self.gyro_rad_s = accel, gyro
        self.fusion.update((gyro[0] - b[0], gyro[1] - b[1], gyro[2] - b[2]), accel, self.dt_s)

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
