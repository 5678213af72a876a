# Six-axis fusion: a Mahony filter (Mahony, Hamel & Pflimlin, "Nonlinear
# complementary filters on the special orthogonal group", IEEE TAC 2008), the
# form of Madgwick's MahonyAHRSupdateIMU. The gyro integrates the attitude; the
# accelerometer pulls its "up" back to gravity. There is no magnetometer, so the
# heading drifts with the gyro's residual bias: rigd's checks are built for
# that (they use "up", and the bearing axis it calibrates in the lift).
#
# The quaternion q rotates sensor coordinates into the world's (north, west,
# up), so its matrix is the seed's M: columns the sensor axes, rows their
# projections on north, west and up, v_world = M · v_sensor.

import math

from rigfw.compat import const, micropython

BIAS_SAMPLES = const(200)  # 1 s at 200 Hz
STILL_RAD_S = 0.01  # a gyro axis's standard deviation below this: at rest
# Acceleration rejection (x-io's Fusion AHRS; Betaflight's accelerometer health
# gate): a specific force further than this from 1 g is not gravity alone, and
# the attitude then runs on the gyro...
GATE_G = 0.1
# ...but not for ever: rejected this long, the accelerometer is trusted again
# (recovery) until a reading passes the gate, so that a wrong attitude (a clipped
# gyro, a sensor that was knocked) cannot shut out the one thing that corrects it.
RECOVERY_S = 1.0


class GyroBias:
    """The gyro's offsets, measured at boot while the sensor is still: the mean
    of :data:`BIAS_SAMPLES` readings, accepted only if none of the axes moved
    (standard deviation below :data:`STILL_RAD_S`); otherwise it starts over.

    Gravity is measured over the same still readings (``gravity``, their mean
    specific force), for the attitude to start from: one reading's noise
    (≈ 0.2° on the MPU6050 at its DLPF) would be the start's tilt error, and
    the filter takes seconds (1/kp) to pull it out, while rigd takes its rest
    pose as soon as the frames are still."""

    def __init__(self, samples=BIAS_SAMPLES, still_rad_s=STILL_RAD_S):
        self.samples = samples
        self.still_rad_s = still_rad_s
        self.bias = None  # (x, y, z) rad/s, once measured
        self.gravity = None  # (x, y, z) the mean specific force then (any unit)
        self.attempts = 0
        self._reset()

    def _reset(self):
        self._n = 0
        self._sum = [0.0, 0.0, 0.0]
        self._sq = [0.0, 0.0, 0.0]
        self._accel = [0.0, 0.0, 0.0]

    def add(self, gx, gy, gz, ax, ay, az):
        """One reading (gyro in rad/s, accelerometer in any unit); True once the
        bias is known."""
        if self.bias is not None:
            return True
        for k, g in enumerate((gx, gy, gz)):
            self._sum[k] += g
            self._sq[k] += g * g
        acc = self._accel
        acc[0] += ax
        acc[1] += ay
        acc[2] += az
        self._n += 1
        if self._n < self.samples:
            return False
        n = self._n
        mean = [s / n for s in self._sum]
        var = [max(0.0, self._sq[k] / n - mean[k] * mean[k]) for k in range(3)]
        self.attempts += 1
        if max(var) < self.still_rad_s * self.still_rad_s:
            self.bias = (mean[0], mean[1], mean[2])
            acc = self._accel
            self.gravity = (acc[0] / n, acc[1] / n, acc[2] / n)
            return True
        self._reset()  # it moved: measure again
        return False


class Mahony:
    """Attitude from gyro (rad/s, bias removed) and accelerometer (any unit).

    The matrix is computed once per update and kept (``m``): the frames need it,
    and its third row is the "up" that the next update compares with gravity, so
    the update does not compute it again from the quaternion."""

    # No integral term by default: the bias is measured at boot, and what is left
    # of it (≈ 0.001 rad/s) tilts "up" by only bias/kp ≈ 0.06°; the term's nine
    # float operations a step are 10 % of the update on the board's budget.
    def __init__(self, kp=1.0, ki=0.0, gate_g=GATE_G, recovery_s=RECOVERY_S):
        self.kp = kp
        self.ki = ki
        self.gate_g = gate_g  # None: every reading is taken for gravity
        self.recovery_s = recovery_s
        self.q = [1.0, 0.0, 0.0, 0.0]
        self._ie = [0.0, 0.0, 0.0]  # the integral of the error (a slow bias trim)
        self.m = [0.0] * 9
        self.rejected = 0  # readings the gate kept out, for the stats
        self.recoveries = 0
        self._rejecting_s = 0.0  # how long the gate has kept the accelerometer out
        self._refresh()

    def recover(self):
        """Trust the accelerometer now, whatever the gate says (the gyro clipped:
        the attitude it integrated is wrong)."""
        self._rejecting_s = self.recovery_s

    @micropython.native
    def _accepts(self, n, dt_s):
        """Is a reading of magnitude ``n`` (g) gravity enough to correct "up"?"""
        if self.gate_g is None or abs(n - 1.0) <= self.gate_g:
            self._rejecting_s = 0.0
            return True
        if self._rejecting_s >= self.recovery_s:
            if self._rejecting_s < self.recovery_s + dt_s:
                self.recoveries += 1
            self._rejecting_s += dt_s
            return True  # recovering: until a reading passes the gate
        self._rejecting_s += dt_s
        self.rejected += 1
        return False

    def align(self, ax, ay, az):
        """Start from the attitude that gravity gives alone, heading zero: the
        shortest rotation taking the measured "up" to the world's."""
        n = math.sqrt(ax * ax + ay * ay + az * az)
        if n == 0.0:
            return
        ax, ay, az = ax / n, ay / n, az / n
        # axis = a × z, cos(angle) = a · z
        cx, cy = ay, -ax
        s = math.sqrt(cx * cx + cy * cy)
        if s < 1e-9:  # already up, or upside down (a turn about x)
            self.q = [1.0, 0.0, 0.0, 0.0] if az > 0 else [0.0, 1.0, 0.0, 0.0]
        else:
            half = 0.5 * math.atan2(s, az)
            k = math.sin(half) / s
            self.q = [math.cos(half), cx * k, cy * k, 0.0]
        self._refresh()

    @micropython.native
    def update(self, gx, gy, gz, ax, ay, az, dt_s):
        n = math.sqrt(ax * ax + ay * ay + az * az)
        if n > 0.0 and self._accepts(n, dt_s):
            ax, ay, az = ax / n, ay / n, az / n
            # "up" as the attitude predicts it, in sensor coordinates: M's third row
            m = self.m
            vx, vy, vz = m[6], m[7], m[8]
            ex = ay * vz - az * vy
            ey = az * vx - ax * vz
            ez = ax * vy - ay * vx
            ie = self._ie
            if self.ki > 0.0:
                ie[0] += self.ki * ex * dt_s
                ie[1] += self.ki * ey * dt_s
                ie[2] += self.ki * ez * dt_s
            gx += self.kp * ex + ie[0]
            gy += self.kp * ey + ie[1]
            gz += self.kp * ez + ie[2]
        q0, q1, q2, q3 = self.q
        h = 0.5 * dt_s
        gx, gy, gz = gx * h, gy * h, gz * h
        r0 = q0 - q1 * gx - q2 * gy - q3 * gz
        r1 = q1 + q0 * gx + q2 * gz - q3 * gy
        r2 = q2 + q0 * gy - q1 * gz + q3 * gx
        r3 = q3 + q0 * gz + q1 * gy - q2 * gx
        inv = 1.0 / math.sqrt(r0 * r0 + r1 * r1 + r2 * r2 + r3 * r3)
        self.q = [r0 * inv, r1 * inv, r2 * inv, r3 * inv]
        self._refresh()

    @micropython.native
    def _refresh(self):
        # M from the unit quaternion with the doubled components shared (24 float
        # operations, not 45: each one allocates under MicroPython)
        q0, q1, q2, q3 = self.q
        x2, y2, z2 = q1 + q1, q2 + q2, q3 + q3
        xx, yy, zz = q1 * x2, q2 * y2, q3 * z2
        xy, xz, yz = q1 * y2, q1 * z2, q2 * z2
        wx, wy, wz = q0 * x2, q0 * y2, q0 * z2
        m = self.m
        m[0] = 1.0 - (yy + zz)
        m[1] = xy - wz
        m[2] = xz + wy
        m[3] = xy + wz
        m[4] = 1.0 - (xx + zz)
        m[5] = yz - wx
        m[6] = xz - wy
        m[7] = yz + wx
        m[8] = 1.0 - (xx + yy)

    def matrix(self, out=None):
        """M, nine floats row-major (into ``out`` when given: no allocation)."""
        m = out if out is not None else [0.0] * 9
        m[:] = self.m
        return m
