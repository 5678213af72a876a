"""The stand's IMU: an MPU6050 at a pose on the moving beam, the way Gazebo's IMU
is a sensor on a link, not a copy of the truth.

The accelerometer reads specific force: gravity (1 g up at rest) plus the
sensor's own acceleration on the swinging beam, α × r + ω × (ω × r), with r the
bearing-to-sensor vector. At the seed's full thrust α ≈ 460 rad/s², so 0.24 m
out that is ≈ 11 g along the beam's tangent. The gyro reads the beam's rate
with a bias that walks. Both get the propeller's vibration (growing with
thrust), white noise at the datasheet's density, saturation at the configured
full scale, the digital low-pass filter (first order at its bandwidth) and the
16-bit quantisation. Pure: the caller passes the beam's state; the draws come
from the caller's generator.

Arithmetic on tuples of floats, not numpy: it runs at the device's 1 kHz tick,
where numpy's per-call overhead costs more than the sums.
"""

from __future__ import annotations

import math

import numpy as np

from rigd.config import ImuConfig

Vec = tuple[float, float, float]
Rows = tuple[Vec, Vec, Vec]
G_M_S2 = 9.80665
LSB = 32768.0  # 16-bit signed full scale


def rows_of(m: np.ndarray) -> Rows:
    r = [tuple(float(x) for x in row) for row in m]
    return (r[0], r[1], r[2])  # type: ignore[return-value]


def t_apply(m: Rows, v: Vec) -> Vec:
    """mᵀ·v: world (or stand) to sensor axes, for m sensor → world."""
    (a, b, c), (d, e, f), (g, h, i) = m
    x, y, z = v
    return (a * x + d * y + g * z, b * x + e * y + h * z, c * x + f * y + i * z)


def cross(u: Vec, v: Vec) -> Vec:
    return (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])


def rotate(axis: Vec, angle: float, v: Vec) -> Vec:
    """``v`` rotated by ``angle`` about the unit ``axis`` (Rodrigues)."""
    c, s = math.cos(angle), math.sin(angle)
    kx, ky, kz = axis
    k_v = kx * v[0] + ky * v[1] + kz * v[2]
    kxv = cross(axis, v)
    return (
        v[0] * c + kxv[0] * s + kx * k_v * (1.0 - c),
        v[1] * c + kxv[1] * s + ky * k_v * (1.0 - c),
        v[2] * c + kxv[2] * s + kz * k_v * (1.0 - c),
    )


class Imu:
    """The sensor's readings, one sample per :meth:`sample` (every ``dt_s``)."""

    def __init__(
        self, cfg: ImuConfig, axis: Vec, mount: Rows, dt_s: float, rng: np.random.Generator
    ):
        """``axis``: the bearing's, in the stand's axes; ``mount``: sensor → beam."""
        self.cfg, self.axis, self.mount, self.dt_s, self.rng = cfg, axis, mount, dt_s, rng
        # At rest the line to the centre of mass hangs straight down; the sensor
        # sits offset_deg off it, in the plane of the swing.
        down: Vec = (0.0, 0.0, -cfg.radius_m)
        self.r_rest = rotate(axis, math.radians(cfg.offset_deg), down)
        root_band = math.sqrt(0.5 / dt_s)  # noise density to a sample's σ
        self.gyro_sigma = math.radians(cfg.gyro_noise_dps_rthz) * root_band
        self.accel_sigma = cfg.accel_noise_ug_rthz * 1e-6 * root_band  # in g
        self.bias: list[float] = list(rng.normal(scale=math.radians(cfg.gyro_bias_dps), size=3))
        self.walk = math.radians(cfg.gyro_bias_walk_dps_rts) * math.sqrt(dt_s)
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * cfg.dlpf_hz * dt_s)
        self.accel_g: Vec = (0.0, 0.0, 1.0)
        self.gyro_rad_s: Vec = (0.0, 0.0, 0.0)
        self._first = True
        self._prop_phase = 0.0

    def specific_force_g(self, up: Vec, theta: float, omega: float, alpha: float) -> Vec:
        """Gravity plus the sensor's own acceleration, in the stand's axes, in g;
        ``up`` is the world's up in the stand's axes (a tipped stand's is not z)."""
        r = rotate(self.axis, theta, self.r_rest)
        tangential = cross(self.axis, r)  # α × r, per unit α
        w2 = omega * omega
        return (
            (alpha * tangential[0] - w2 * r[0]) / G_M_S2 + up[0],
            (alpha * tangential[1] - w2 * r[1]) / G_M_S2 + up[1],
            (alpha * tangential[2] - w2 * r[2]) / G_M_S2 + up[2],
        )

    def sample(
        self, up: Vec, theta: float, omega: float, alpha: float, thrust: float
    ) -> tuple[Vec, Vec]:
        """One sample: (accelerometer in g, gyro in rad/s) in the sensor's axes, the
        beam at (θ, θ̇, θ̈) and the propeller at ``thrust`` (a share of full)."""
        cfg, rng, axis = self.cfg, self.rng, self.axis
        # the stand's axes to the beam's (R_b(θ)ᵀ), then to the sensor's (mountᵀ)
        force = t_apply(
            self.mount, rotate(axis, -theta, self.specific_force_g(up, theta, omega, alpha))
        )
        rate = t_apply(self.mount, (omega * axis[0], omega * axis[1], omega * axis[2]))
        self.bias = [b + self.walk * float(rng.standard_normal()) for b in self.bias]
        # the propeller: its rotation rate grows with the square root of thrust, the
        # imbalance's force with thrust itself
        share = max(0.0, thrust)
        self._prop_phase += 2.0 * math.pi * cfg.prop_hz * math.sqrt(share) * self.dt_s
        shake_s, shake_c = math.sin(self._prop_phase), math.cos(self._prop_phase)
        vib_g, vib_rad = cfg.vibration_g * share, math.radians(cfg.vibration_dps) * share
        noise_a = rng.normal(scale=self.accel_sigma, size=3)
        noise_g = rng.normal(scale=self.gyro_sigma, size=3)
        a_lim, g_lim = float(cfg.accel_range_g), math.radians(cfg.gyro_range_dps)
        raw_a = (
            _clip(force[0] + vib_g * shake_s + noise_a[0], a_lim),
            _clip(force[1] + vib_g * shake_c + noise_a[1], a_lim),
            _clip(force[2] + noise_a[2], a_lim),
        )
        raw_g = (
            _clip(rate[0] + self.bias[0] + vib_rad * shake_c + noise_g[0], g_lim),
            _clip(rate[1] + self.bias[1] + vib_rad * shake_s + noise_g[1], g_lim),
            _clip(rate[2] + self.bias[2] + noise_g[2], g_lim),
        )
        if self._first:  # the filter starts on the first sample, not on zero
            self.accel_g, self.gyro_rad_s, self._first = raw_a, raw_g, False
        k = self.alpha
        fa, fg = self.accel_g, self.gyro_rad_s
        self.accel_g = (
            fa[0] + k * (raw_a[0] - fa[0]),
            fa[1] + k * (raw_a[1] - fa[1]),
            fa[2] + k * (raw_a[2] - fa[2]),
        )
        self.gyro_rad_s = (
            fg[0] + k * (raw_g[0] - fg[0]),
            fg[1] + k * (raw_g[1] - fg[1]),
            fg[2] + k * (raw_g[2] - fg[2]),
        )
        qa, qg = a_lim / LSB, g_lim / LSB
        accel = tuple(round(x / qa) * qa for x in self.accel_g)
        gyro = tuple(round(x / qg) * qg for x in self.gyro_rad_s)
        return accel, gyro  # type: ignore[return-value]


def _clip(x: float, lim: float) -> float:
    return lim if x > lim else -lim if x < -lim else x
