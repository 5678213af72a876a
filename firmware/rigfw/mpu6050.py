# The MPU6050 (GY-521 module) over I2C: checked and configured at boot, read
# in one burst of 14 bytes a loop. The bus object is the HAL's: anything with
# MicroPython's machine.I2C methods readfrom_mem_into and writeto_mem.
#
# Registers and scales: InvenSense, "MPU-6000 and MPU-6050 Register Map and
# Descriptions", RM-MPU-6000A-00 rev 4.2.

import math
import struct

from rigfw.compat import const, micropython

ADDRESS = const(0x68)  # AD0 low (the GY-521's default)
WHO_AM_I = const(0x75)
WHO_AM_I_VALUE = const(0x68)
PWR_MGMT_1 = const(0x6B)
SMPLRT_DIV = const(0x19)
CONFIG = const(0x1A)
GYRO_CONFIG = const(0x1B)
ACCEL_CONFIG = const(0x1C)
ACCEL_XOUT_H = const(0x3B)

CLOCK_PLL_X = const(0x01)  # wake, clock from the X gyro's PLL (better than the RC)
DLPF_44HZ = const(0x03)  # accel 44 Hz, gyro 42 Hz; the gyro's output rate is 1 kHz
# The ranges the stand needs, not the finest: the trajectory mode's steps reach
# 900 °/s on the seed's beam, and at 0.24 m from the bearing full thrust's angular
# acceleration (≈ 460 rad/s²) alone is 11 g. At ±500 °/s and ±4 g both clipped, and
# the attitude was 36° off (docs/firmware.md). The cost is resolution: 0.061 °/s
# and 0.49 mg a count (from 0.015 °/s and 0.12 mg), below the gyro's own noise
# through the 42 Hz filter (≈ 0.03 °/s rms) and far below what the fusion's gain
# lets through of the accelerometer's.
GYRO_2000DPS = const(3)  # FS_SEL: 131 / 2^3 = 16.4 LSB per °/s
ACCEL_16G = const(3)  # AFS_SEL: 16384 / 2^3 = 2048 LSB per g

STUCK_READS = const(50)  # identical bursts in a row: the sensor has frozen
BUS_ERRORS = const(10)  # failed reads in a row: the bus is gone


class SensorFault(Exception):
    pass


class MPU6050:
    """Reads give (gx, gy, gz) in rad/s and (ax, ay, az) in g, the sensor's axes.

    A real MPU6050's readings always carry noise in their low bits, so
    :data:`STUCK_READS` identical bursts mean a frozen sensor (or a bus that
    answers with stale bytes); :data:`BUS_ERRORS` failed reads in a row mean
    the bus is gone. Either raises :class:`SensorFault`, for good: the
    firmware then stops its orientation frames and raises the STATUS bit.
    """

    def __init__(self, i2c, address=ADDRESS):
        self.i2c = i2c
        self.address = address
        self._raw = bytearray(14)
        self._last = bytearray(14)
        self._same = 0
        self._errors = 0
        self.bus_errors = 0  # all of them, for the stats
        self.gyro = (0.0, 0.0, 0.0)
        self.accel = (0.0, 0.0, 0.0)
        self.gyro_range_rad_s = 0.0  # the full scale, once set up
        self._g_scale = 0.0  # rad/s per LSB
        self._a_scale = 0.0  # g per LSB

    def init(self, rate_divider=4, gyro_fs=GYRO_2000DPS, accel_fs=ACCEL_16G):
        """Check the chip and set it up: 1 kHz / (1 + divider) samples a second
        (200 Hz by default); FS_SEL and AFS_SEL 0…3 (±250·2^fs °/s, ±2·2^fs g)."""
        who = bytearray(1)
        try:
            self.i2c.readfrom_mem_into(self.address, WHO_AM_I, who)
        except OSError as exc:
            raise SensorFault(f"no MPU6050 at 0x{self.address:02x}: {exc}") from exc
        if who[0] != WHO_AM_I_VALUE:
            raise SensorFault(f"WHO_AM_I 0x{who[0]:02x}, not an MPU6050")
        for reg, value in (
            (PWR_MGMT_1, CLOCK_PLL_X),
            (SMPLRT_DIV, rate_divider),
            (CONFIG, DLPF_44HZ),
            (GYRO_CONFIG, gyro_fs << 3),
            (ACCEL_CONFIG, accel_fs << 3),
        ):
            self.i2c.writeto_mem(self.address, reg, bytes((value,)))
        self._g_scale = math.radians((1 << gyro_fs) / 131.0)
        self._a_scale = (1 << accel_fs) / 16384.0
        self.gyro_range_rad_s = math.radians(250.0 * (1 << gyro_fs))

    def read(self):
        """One burst: accel, temperature, gyro. Updates ``gyro`` and ``accel``."""
        raw = self._raw
        try:
            self.i2c.readfrom_mem_into(self.address, ACCEL_XOUT_H, raw)
        except OSError as exc:
            self.bus_errors += 1
            self._errors += 1
            if self._errors >= BUS_ERRORS:
                raise SensorFault(f"I2C: {self._errors} failed reads in a row") from exc
            return False
        self._errors = 0
        if self._decode():
            self._same += 1
            if self._same >= STUCK_READS:
                raise SensorFault(f"{self._same} identical readings: the sensor is stuck")
        else:
            self._same = 0
        return True

    @micropython.native
    def _decode(self):
        """The burst into ``gyro`` and ``accel``; True when it is the last one again."""
        raw = self._raw
        same = raw == self._last
        if not same:
            self._last[:] = raw
        ax, ay, az, _t, gx, gy, gz = struct.unpack(">hhhhhhh", raw)
        g, a = self._g_scale, self._a_scale
        self.gyro = (gx * g, gy * g, gz * g)
        self.accel = (ax * a, ay * a, az * a)
        return same
