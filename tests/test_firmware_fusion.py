"""The reference firmware's fusion (firmware/rigfw/fusion.py) on synthetic IMU
readings: a sensor at a random mounting, a gyro with bias and noise."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rigfw.fusion import GyroBias, Mahony

RATE_HZ = 200
DT_S = 1.0 / RATE_HZ
UP = np.array([0.0, 0.0, 1.0])


def matrix(f: Mahony) -> np.ndarray:
    return np.array(f.matrix()).reshape(3, 3)


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(
        math.acos(np.clip(np.dot(a, b) / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))
    )


class Imu:
    """The readings of a sensor whose attitude (sensor → world) is ``r``."""

    def __init__(self, r: Rotation, bias: np.ndarray, seed: int) -> None:
        self.r = r
        self.bias = bias
        self.rng = np.random.default_rng(seed)

    def read(self, omega_sensor: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        gyro = omega_sensor + self.bias + self.rng.normal(0, 0.001, 3)  # ~0.06 °/s
        accel = self.r.inv().apply(UP) + self.rng.normal(0, 0.004, 3)  # g
        return gyro, accel

    def turn(self, omega_sensor: np.ndarray, dt_s: float) -> None:
        self.r = self.r * Rotation.from_rotvec(omega_sensor * dt_s)


def boot(imu: Imu) -> tuple[GyroBias, Mahony]:
    """What the firmware does at boot: the gyro's bias at rest, then align."""
    bias, fusion = GyroBias(), Mahony()
    while True:
        gyro, accel = imu.read(np.zeros(3))
        if bias.add(*gyro, *accel):
            fusion.align(*bias.gravity)
            return bias, fusion


def run(imu: Imu, bias: GyroBias, fusion: Mahony, seconds: float, omega: np.ndarray) -> None:
    for _ in range(round(seconds * RATE_HZ)):
        imu.turn(omega, DT_S)
        gyro, accel = imu.read(omega)
        fusion.update(*(gyro - np.array(bias.bias)), *accel, DT_S)


@pytest.mark.parametrize("seed", range(12))
def test_static_orientation_within_a_degree_at_any_mounting(seed: int) -> None:
    imu = Imu(Rotation.random(random_state=seed), np.array([0.02, -0.03, 0.01]), seed)
    bias, fusion = boot(imu)
    run(imu, bias, fusion, 3.0, np.zeros(3))
    m = matrix(fusion)
    assert np.allclose(m @ m.T, np.eye(3), atol=1e-9) and np.linalg.det(m) == pytest.approx(1)
    # "up" in sensor coordinates is M's third row; the heading is not observable
    assert angle_deg(m[2], imu.r.inv().apply(UP)) < 1.0


@pytest.mark.parametrize(("axis", "seed"), [((1, 0, 0), 1), ((0, 1, 0), 2), ((0.6, 0, 0.8), 3)])
def test_a_rotation_about_a_known_axis_is_recovered(axis: tuple[float, ...], seed: int) -> None:
    """90° at 90°/s about a sensor axis: the attitude before and after differ by
    that rotation, in the sensor's coordinates (M0ᵀ·M1), whatever the heading."""
    imu = Imu(Rotation.random(random_state=seed), np.array([0.01, 0.02, -0.02]), seed)
    bias, fusion = boot(imu)
    run(imu, bias, fusion, 0.5, np.zeros(3))
    m0 = matrix(fusion)
    n = np.array(axis) / np.linalg.norm(axis)
    run(imu, bias, fusion, 1.0, n * math.radians(90.0))
    seen = Rotation.from_matrix(m0.T @ matrix(fusion))
    want = Rotation.from_rotvec(n * math.radians(90.0))
    assert math.degrees((seen * want.inv()).magnitude()) < 1.0


def test_the_gyros_bias_is_removed() -> None:
    """3 °/s of bias on the vertical axis: the heading, which nothing else
    corrects, drifts less than 1° in a minute (without the bias: 180°)."""
    imu = Imu(Rotation.identity(), np.array([0.01, -0.02, math.radians(3.0)]), 5)
    bias, fusion = boot(imu)
    assert bias.bias[2] == pytest.approx(math.radians(3.0), abs=math.radians(0.02))
    m0 = matrix(fusion)
    run(imu, bias, fusion, 60.0, np.zeros(3))
    drift = Rotation.from_matrix(m0.T @ matrix(fusion)).magnitude()
    assert math.degrees(drift) < 1.0


def test_the_bias_waits_for_the_sensor_to_be_still() -> None:
    bias = GyroBias(samples=50)
    rng = np.random.default_rng(0)
    for k in range(50):  # swinging: ±0.2 rad/s
        assert not bias.add(0.2 * math.sin(k / 5), 0.0, 0.0, 0.0, 0.0, 9.8)
    assert bias.bias is None and bias.attempts == 1
    done = [bias.add(*rng.normal(0.05, 0.001, 3), 0.1, 0.0, 9.8) for _ in range(50)]
    assert done[-1] and not any(done[:-1]) and bias.attempts == 2
    assert bias.bias == pytest.approx((0.05, 0.05, 0.05), abs=0.001)
    assert bias.gravity == pytest.approx((0.1, 0.0, 9.8))
