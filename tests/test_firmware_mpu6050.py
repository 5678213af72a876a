"""The reference firmware's MPU6050 driver against the simulated chip
(firmware/simrig/mpu6050.py): boot checks, scales, and the sensor's faults."""

from __future__ import annotations

import math

import pytest

from rigfw.mpu6050 import BUS_ERRORS, MPU6050, STUCK_READS, SensorFault
from simrig.mpu6050 import SimI2C, SimMPU6050


def booted(chip: SimMPU6050) -> MPU6050:
    imu = MPU6050(SimI2C({0x68: chip}))
    imu.init()
    return imu


def test_boot_wakes_the_chip_and_the_readings_are_in_g_and_rad_s() -> None:
    chip = SimMPU6050()
    imu = booted(chip)
    chip.set_motion((0.1, -0.5, 0.85), (0.5, -1.0, math.radians(100)))
    assert imu.read()
    # one count at the firmware's ranges, ±16 g and ±2000 °/s
    assert imu.accel == pytest.approx((0.1, -0.5, 0.85), abs=1 / 2048)
    assert imu.gyro == pytest.approx((0.5, -1.0, math.radians(100)), abs=math.radians(1 / 16.4))


def test_the_ranges_are_what_the_driver_asked_and_saturate_beyond() -> None:
    """±4 g and ±500 °/s (the firmware's former ranges) clip what the seed's stand
    does 0.24 m out at full thrust (11 g, 900 °/s); ±16 g and ±2000 °/s do not."""
    chip = SimMPU6050()
    imu = MPU6050(SimI2C({0x68: chip}))
    imu.init(gyro_fs=1, accel_fs=1)
    chip.set_motion((11.0, 0.0, 1.0), (math.radians(900), 0.0, 0.0))
    assert imu.read()
    assert imu.accel[0] == pytest.approx(4.0, abs=1e-3)
    assert imu.gyro[0] == pytest.approx(math.radians(500), rel=1e-3)
    assert imu.gyro_range_rad_s == pytest.approx(math.radians(500))
    imu = booted(chip)
    chip.set_motion((11.0, 0.0, 1.0), (math.radians(900), 0.0, 0.0))
    assert imu.read()
    assert imu.accel[0] == pytest.approx(11.0, abs=1e-3)
    assert imu.gyro[0] == pytest.approx(math.radians(900), abs=math.radians(0.1))


def test_a_chip_that_is_not_an_mpu6050_or_not_there_fails_at_boot() -> None:
    with pytest.raises(SensorFault, match="WHO_AM_I 0x70"):
        booted(SimMPU6050(who_am_i=0x70))  # an MPU6500
    with pytest.raises(SensorFault, match="no MPU6050"):
        MPU6050(SimI2C({})).init()


def test_a_bus_glitch_skips_a_read_and_a_dead_bus_is_a_fault() -> None:
    chip = SimMPU6050()
    imu = booted(chip)
    chip.fail_reads = BUS_ERRORS - 1
    assert not any(imu.read() for _ in range(BUS_ERRORS - 1))
    chip.set_motion((0, 0, 1), (0, 0, 0))
    assert imu.read()  # recovered: the count restarts
    chip.dead = True
    for _ in range(BUS_ERRORS - 1):
        assert not imu.read()
    with pytest.raises(SensorFault, match="failed reads"):
        imu.read()


def test_a_frozen_sensor_is_a_fault() -> None:
    chip = SimMPU6050()
    imu = booted(chip)
    for k in range(100):  # a live sensor's low bits always move
        chip.set_motion((0, 0, 1 + (k % 3) / 2048), (0, 0, 0))
        assert imu.read()
    chip.frozen = True
    for _ in range(STUCK_READS - 1):
        imu.read()
    with pytest.raises(SensorFault, match="stuck"):
        imu.read()
