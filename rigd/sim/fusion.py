"""The simulated device's 6-axis fusion: a Mahony filter (Mahony, Hamel &
Pflimlin, IEEE TAC 2008; the form of Madgwick's MahonyAHRSupdateIMU). The gyro
integrates the attitude; the accelerometer pulls its "up" back toward what it
reads, at ``kp`` rad/s per rad of error, and only while it reads near 1 g (a
plain gate, as many devices have; 0 turns it off). Without a magnetometer the
heading drifts with the gyro's residual bias, as on a real device.

The quaternion rotates sensor axes into the world's (north, west, up): its
matrix is the seed's M. rigd's own, written from the paper, not the reference
firmware's (that one is a second implementation of the device, rigd's is the
simulator's).
"""

from __future__ import annotations

import math

from rigd.sim.imu import Rows, Vec

Quat = tuple[float, float, float, float]


def quat_of(m: Rows) -> Quat:
    """The unit quaternion of a rotation matrix (Shepperd's method)."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = m
    trace = m00 + m11 + m22
    if trace > 0.0:
        s = 2.0 * math.sqrt(trace + 1.0)
        return (0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s)
    if m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        return ((m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s)
    if m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        return ((m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s)
    s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
    return ((m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s)


def matrix_of(q: Quat) -> Rows:
    w, x, y, z = q
    return (
        (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


class Mahony:
    def __init__(self, q: Quat, kp: float, ki: float, gate_g: float) -> None:
        self.q = q
        self.kp, self.ki, self.gate_g = kp, ki, gate_g
        self.integral: Vec = (0.0, 0.0, 0.0)
        self.rejected = 0  # samples whose accelerometer the gate left out

    def update(self, gyro: Vec, accel_g: Vec, dt_s: float) -> Quat:
        """One step: gyro in rad/s (the boot's bias estimate taken off), accelerometer
        in g, both in the sensor's axes."""
        w, x, y, z = self.q
        gx, gy, gz = gyro
        ax, ay, az = accel_g
        norm = math.sqrt(ax * ax + ay * ay + az * az)
        if norm > 0.0 and (self.gate_g <= 0.0 or abs(norm - 1.0) <= self.gate_g):
            ax, ay, az = ax / norm, ay / norm, az / norm
            # "up" as the estimate has it, in the sensor's axes: M's third row
            vx, vy, vz = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
            ex, ey, ez = ay * vz - az * vy, az * vx - ax * vz, ax * vy - ay * vx
            if self.ki > 0.0:
                ix, iy, iz = self.integral
                self.integral = (ix + ex * dt_s, iy + ey * dt_s, iz + ez * dt_s)
            ix, iy, iz = self.integral
            gx += self.kp * ex + self.ki * ix
            gy += self.kp * ey + self.ki * iy
            gz += self.kp * ez + self.ki * iz
        elif norm > 0.0:
            self.rejected += 1
        h = 0.5 * dt_s
        w, x, y, z = (
            w - h * (x * gx + y * gy + z * gz),
            x + h * (w * gx + y * gz - z * gy),
            y + h * (w * gy - x * gz + z * gx),
            z + h * (w * gz + x * gy - y * gx),
        )
        n = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
        self.q = (w * n, x * n, y * n, z * n)
        return self.q
