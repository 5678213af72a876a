# The sensor's own motion, taken out of the accelerometer: lever-arm
# compensation (PX4's EKF2_IMU_POS_X/Y/Z, ArduPilot's INS_POS1_*).
#
# The accelerometer sits at r from the bearing axis and reads, besides gravity,
# the acceleration of its own point on a beam that turns about that axis:
#     a = α × r + ω × (ω × r)
# with ω the beam's rate and α its angular acceleration. Every vector here is in
# the sensor's axes: ω is what the gyro reads (its bias removed), α its change
# from the last reading, and r the sensor's position from any point of the axis
# (a point of the axis does not move), as the builder measures it along the axes
# printed on the board. At full thrust on the seed's beam with the sensor 0.24 m
# out, a is about 11 g; the Mahony filter would take its direction for "up".

from rigfw.compat import micropython

G = 9.80665


class LeverArm:
    """``compensate`` takes the accelerometer's reading (g) and the gyro's (rad/s,
    bias removed) and gives the specific force of gravity alone (g)."""

    def __init__(self, position_m):
        self.rx, self.ry, self.rz = position_m
        self._w = None  # the last rate, for α

    @micropython.native
    def compensate(self, ax, ay, az, gx, gy, gz, dt_s):
        rx, ry, rz = self.rx, self.ry, self.rz
        last = self._w
        self._w = (gx, gy, gz)
        if last is None or dt_s <= 0.0:
            ex = ey = ez = 0.0
        else:
            inv = 1.0 / dt_s
            ex, ey, ez = (gx - last[0]) * inv, (gy - last[1]) * inv, (gz - last[2]) * inv
        # ω × r, then ω × (ω × r) + α × r
        cx = gy * rz - gz * ry
        cy = gz * rx - gx * rz
        cz = gx * ry - gy * rx
        lx = gy * cz - gz * cy + ey * rz - ez * ry
        ly = gz * cx - gx * cz + ez * rx - ex * rz
        lz = gx * cy - gy * cx + ex * ry - ey * rx
        k = 1.0 / G
        return ax - lx * k, ay - ly * k, az - lz * k
