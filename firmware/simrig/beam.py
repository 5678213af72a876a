# The beam the simulated MPU6050 sits on: the seed's equation with a
# first-order motor behind an ESC, RK4 at 1 kHz, pure Python (math only) so it
# runs in the MicroPython unix port. The sensor sits on the beam at a radius
# from the bearing axis, at any mounting; it feels gravity, the beam's rotation
# and the acceleration of its own point (centripetal and tangential).
#
#   J·θ̈ = F·l_T·u_m − m·g·l_m·sin θ − k_v·θ̇ − k_a·θ̇·|θ̇|,   τ·u̇_m = u − u_m
#
# θ from rest (hanging). World axes: north, west, up.

import math

G = 9.80665
STEP_S = 0.001
RADIUS_M = 0.24  # the seed's sensor, beside the motor at the beam's end
# The seed's beam (rigd's [sim.plant] defaults), for whatever the caller leaves out.
DEFAULTS = {
    "j_kgm2": 0.0055247,
    "mgl_nm": 0.24649,
    "thrust_nm": 2.54,
    "k_v": 0.000185,
    "k_a": 0.0001058,
    "motor_tau_s": 0.03,
}


def _mat_vec(m, v):
    return [m[r][0] * v[0] + m[r][1] * v[1] + m[r][2] * v[2] for r in range(3)]


def _mat_t_vec(m, v):
    return [m[0][c] * v[0] + m[1][c] * v[1] + m[2][c] * v[2] for c in range(3)]


def _mat_mul(a, b):
    return [[sum(a[r][k] * b[k][c] for k in range(3)) for c in range(3)] for r in range(3)]


def _cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def axis_rotation(axis, angle):
    """Rodrigues: the rotation by ``angle`` about the unit vector ``axis``."""
    x, y, z = axis
    c, s = math.cos(angle), math.sin(angle)
    t = 1.0 - c
    return [
        [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
        [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
        [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
    ]


def random_mounting(rng):
    """A uniformly random rotation (a random unit quaternion; Shoemake 1992)."""
    u1, u2, u3 = rng.random(), rng.random(), rng.random()
    a, b = math.sqrt(1.0 - u1), math.sqrt(u1)
    q0, q1 = a * math.sin(2 * math.pi * u2), a * math.cos(2 * math.pi * u2)
    q2, q3 = b * math.sin(2 * math.pi * u3), b * math.cos(2 * math.pi * u3)
    return [
        [1 - 2 * (q2 * q2 + q3 * q3), 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2)],
        [2 * (q1 * q2 + q0 * q3), 1 - 2 * (q1 * q1 + q3 * q3), 2 * (q2 * q3 - q0 * q1)],
        [2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), 1 - 2 * (q1 * q1 + q2 * q2)],
    ]


class Rng:
    """xorshift32: the same draws in MicroPython and CPython (MicroPython's random
    module has no Random class and no gauss())."""

    def __init__(self, seed):
        self.state = (seed * 2654435761 + 1) & 0xFFFFFFFF or 1
        self._spare = None

    def random(self):
        x = self.state
        x ^= (x << 13) & 0xFFFFFFFF
        x ^= x >> 17
        x ^= (x << 5) & 0xFFFFFFFF
        self.state = x
        return x / 4294967296.0

    def gauss(self, sigma):
        """Box–Muller."""
        if self._spare is not None:
            z, self._spare = self._spare, None
            return z * sigma
        r = math.sqrt(-2.0 * math.log(max(1e-12, self.random())))
        a = 2.0 * math.pi * self.random()
        self._spare = r * math.sin(a)
        return r * math.cos(a) * sigma


class Beam:
    """The beam, its motor and the sensor's true readings. ``p`` holds the
    plant: j_kgm2, mgl_nm (m·g·l_m), thrust_nm (F_max·l_T), k_v, k_a, motor_tau_s,
    stop_deg, heading_deg, sensor_radius_m (the seed's sensor is beside the motor,
    0.24 m out), sensor_offset_deg (off the line down from the bearing, in the
    swing's plane), gyro_bias_rad_s (3), gyro_noise_rad_s, accel_noise_g, seed; and
    the propeller's vibration at full thrust (vibration_g, vibration_dps, prop_hz:
    the force grows with the square of its speed, so with thrust)."""

    def __init__(self, p):
        p = dict(DEFAULTS, **p)
        self.p = p
        self.rng = Rng(p.get("seed", 1))
        self.theta = 0.0
        self.omega = 0.0
        self.alpha = 0.0
        self.u_motor = 0.0
        self.u_cmd = 0.0  # what the ESC is told, 0…1
        self.t_s = 0.0
        h = math.radians(p.get("heading_deg", 30.0))
        self.axis = [math.cos(h), math.sin(h), 0.0]  # horizontal, in the world
        self.mount = random_mounting(self.rng)
        self.bias = p.get("gyro_bias_rad_s", (0.01, -0.015, 0.02))
        radius = p.get("sensor_radius_m", RADIUS_M)
        offset = math.radians(p.get("sensor_offset_deg", 0.0))
        # where the sensor is with the beam hanging, in the world (from the bearing)
        self.pos0 = _mat_vec(axis_rotation(self.axis, offset), [0.0, 0.0, -radius])

    def _accel(self, theta, omega, u_m):
        p = self.p
        torque = (
            p["thrust_nm"] * u_m
            - p["mgl_nm"] * math.sin(theta)
            - p["k_v"] * omega
            - p["k_a"] * omega * abs(omega)
        )
        return torque / p["j_kgm2"]

    def advance(self, dt_s):
        """Run the beam ``dt_s`` further, in 1 ms RK4 steps."""
        p, stop = self.p, math.radians(self.p.get("stop_deg", 170.0))
        tau = p["motor_tau_s"]
        while dt_s > 1e-9:
            h = STEP_S if dt_s > STEP_S else dt_s
            dt_s -= h
            u_next = self.u_cmd + (self.u_motor - self.u_cmd) * math.exp(-h / tau)
            u = 0.5 * (self.u_motor + u_next)  # the lag exactly, its mean over the step
            self.u_motor = u_next
            th, om = self.theta, self.omega
            k1 = self._accel(th, om, u)
            o2 = om + 0.5 * h * k1
            k2 = self._accel(th + 0.5 * h * om, o2, u)
            o3 = om + 0.5 * h * k2
            k3 = self._accel(th + 0.5 * h * o2, o3, u)
            o4 = om + h * k3
            a4 = self._accel(th + h * o3, o4, u)
            self.theta = th + h / 6.0 * (om + 2.0 * o2 + 2.0 * o3 + o4)
            self.omega = om + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + a4)
            self.alpha = a4
            if abs(self.theta) > stop:  # the end stop: inelastic
                self.theta = math.copysign(stop, self.theta)
                self.omega = 0.0
            self.t_s += h

    def attitude(self):
        """Sensor → world: the beam's rotation about the axis, after the mounting."""
        return _mat_mul(axis_rotation(self.axis, self.theta), self.mount)

    def sensor_position(self):
        """The sensor's position from the bearing axis in its own axes (m): what a
        builder measures for the firmware's lever-arm compensation."""
        return _mat_t_vec(self.mount, self.pos0)

    def vibration(self):
        """(g, rad/s, Hz): the propeller's shaking now, at the motor's speed."""
        p, u = self.p, self.u_motor
        return (
            p.get("vibration_g", 0.3) * u,
            math.radians(p.get("vibration_dps", 2.0)) * u,
            p.get("prop_hz", 150.0) * math.sqrt(max(u, 0.0)),
        )

    def readings(self):
        """(accel in g, gyro in rad/s) in the sensor's axes, with bias and noise."""
        p, r = self.p, self.attitude()
        w = [a * self.omega for a in self.axis]
        al = [a * self.alpha for a in self.axis]
        pos = _mat_vec(axis_rotation(self.axis, self.theta), self.pos0)
        acc = _cross(al, pos)
        wxp = _cross(w, pos)
        acc = [acc[k] + v for k, v in enumerate(_cross(w, wxp))]
        force = [acc[0] / G, acc[1] / G, acc[2] / G + 1.0]  # specific force, in g
        an, gn = p.get("accel_noise_g", 0.003), p.get("gyro_noise_rad_s", 0.001)
        accel = [v + self.rng.gauss(an) for v in _mat_t_vec(r, force)]
        gyro = [v + self.bias[k] + self.rng.gauss(gn) for k, v in enumerate(_mat_t_vec(r, w))]
        return accel, gyro
