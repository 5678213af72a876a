"""An independent protocol-v1 device on a pty, written from docs/protocol.md alone.

It shares no code with rigd (stdlib only: its own CRC, packing, rotation maths
and integrator), so the end-to-end test against it checks the wire contract and
the daemon's robustness, not rigd's simulator agreeing with itself. Compared to
rigd's simulator it uses a different beam, ORIENT16 frames at 250 Hz (the loop
runs at 200 Hz), a random sensor mounting, a different bearing azimuth and a
faster heading drift.

Run: ``python tests/independent_rig.py --seed 3``; prints ``PORT <path>`` and
serves until stdin closes or SIGTERM.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import random
import select
import signal
import struct
import sys
import time
import tty

# --- wire protocol v1, from the document ------------------------------------


def crc_ccitt_false(data: bytes) -> int:
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else crc << 1
            crc &= 0xFFFF
    return crc


def frame(ftype: int, seq: int, body: bytes) -> bytes:
    inner = bytes([ftype, seq & 0xFF]) + body
    return b"\xa5\x5a" + inner + struct.pack("<H", crc_ccitt_false(inner))


def parse_commands(buf: bytearray) -> list[tuple[int, int]]:
    """(throttle, flags) of every valid COMMAND in ``buf``; consumes what it used."""
    out = []
    while True:
        i = buf.find(b"\xa5\x5a")
        if i < 0:
            del buf[: max(0, len(buf) - 1)]
            return out
        del buf[:i]
        if len(buf) < 9:
            return out
        if buf[2] == 0x81 and crc_ccitt_false(bytes(buf[2:7])) == struct.unpack("<H", buf[7:9])[0]:
            throttle, flags = struct.unpack("<HB", buf[4:7])
            out.append((throttle, flags))
            del buf[:9]
        else:
            del buf[:1]


# --- rotations as nested lists -------------------------------------------------


def matmul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def axis_angle(axis, ang):
    x, y, z = axis
    n = math.sqrt(x * x + y * y + z * z)
    x, y, z = x / n, y / n, z / n
    c, s, t = math.cos(ang), math.sin(ang), 1 - math.cos(ang)
    return [
        [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
        [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
        [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
    ]


def random_mounting(rng: random.Random):
    # A random rotation from a random unit quaternion (Shoemake).
    u1, u2, u3 = rng.random(), rng.random(), rng.random()
    a, b = math.sqrt(1 - u1), math.sqrt(u1)
    w, x, y, z = (
        a * math.sin(2 * math.pi * u2),
        a * math.cos(2 * math.pi * u2),
        b * math.sin(2 * math.pi * u3),
        b * math.cos(2 * math.pi * u3),
    )
    return [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]


# --- the device ------------------------------------------------------------------

BEAM = {
    "m": 0.25,
    "l_m": 0.12,
    "J": 0.0062,
    "F_max": 8.0,
    "l_T": 0.23,
    "k_v": 5e-4,
    "k_a": 2e-4,
    "tau": 0.04,
    "g": 9.81,
}


class Device:
    def __init__(self, seed: int) -> None:
        rng = random.Random(seed)
        self.rng = rng
        self.mount = random_mounting(rng)
        az = rng.uniform(0, 2 * math.pi)
        self.axis = [math.cos(az), math.sin(az), 0.0]
        self.drift_rad_s = math.radians(rng.choice([-1, 1]) * 0.5)
        self.theta = self.omega = self.u_motor = 0.0
        self.armed = False
        self.wd_flag = True
        self.throttle = 0
        self.last_cmd = 0.0
        self.seq_o = self.seq_s = 0

    def command(self, throttle: int, flags: int, now: float) -> None:
        self.last_cmd = now
        if not flags & 1:
            self.armed, self.throttle = False, 0
        elif not self.armed:
            if throttle == 0:
                self.armed, self.wd_flag = True, False
        else:
            self.throttle = min(10000, throttle)

    def step(self, dt: float, now: float) -> None:
        if now - self.last_cmd > 0.100:
            self.armed, self.throttle, self.wd_flag = False, 0, True
        b = BEAM
        u = self.throttle / 10000 if self.armed else 0.0
        self.u_motor += (u - self.u_motor) * dt / b["tau"]
        torque = (
            b["F_max"] * self.u_motor * b["l_T"]
            - b["m"] * b["g"] * b["l_m"] * math.sin(self.theta)
            - b["k_v"] * self.omega
            - b["k_a"] * self.omega * abs(self.omega)
        )
        self.omega += torque / b["J"] * dt  # semi-implicit Euler, unlike rigd's RK4
        self.theta += self.omega * dt

    def orient16(self, t: float) -> bytes:
        m = matmul(
            axis_angle([0, 0, 1], self.drift_rad_s * t),
            matmul(axis_angle(self.axis, self.theta), self.mount),
        )
        raw = [
            max(-32767, min(32767, round((m[i][j] + self.rng.gauss(0, 0.001)) * 16384)))
            for i in range(3)
            for j in range(3)
        ]
        body = struct.pack("<I9h", int(t * 1e6) & 0xFFFFFFFF, *raw)
        self.seq_o += 1
        return frame(0x02, self.seq_o, body)

    def status(self) -> bytes:
        flags = (1 if self.armed else 0) | (2 if self.wd_flag else 0)
        self.seq_s += 1
        return frame(
            0x03, self.seq_s, struct.pack("<BH", flags, self.throttle if self.armed else 0)
        )


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seed", type=int, default=3)
    args = ap.parse_args()
    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    print(f"PORT {os.ttyname(slave)}", flush=True)
    dev = Device(args.seed)
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    t0 = time.monotonic()
    sim_t = next_frame = next_status = 0.0
    last_wall = 0.0
    buf = bytearray()
    while not stop:
        wall = time.monotonic() - t0
        if wall - last_wall > 0.03:  # we were paused ourselves: not the host's fault
            dev.last_cmd += wall - last_wall
        last_wall = wall
        while sim_t + 0.0005 <= wall:
            sim_t += 0.0005
            dev.step(0.0005, sim_t)
            out = b""
            if sim_t >= next_frame:
                next_frame += 0.004
                out += dev.orient16(sim_t)
            if sim_t >= next_status:
                next_status += 0.05
                out += dev.status()
            if out:
                with contextlib.suppress(BlockingIOError):
                    os.write(master, out)
        with contextlib.suppress(BlockingIOError, OSError):
            buf += os.read(master, 4096)
        for throttle, flags in parse_commands(buf):
            dev.command(throttle, flags, wall)
        ready, _, _ = select.select([master, sys.stdin], [], [], 0.001)
        if sys.stdin in ready and not os.read(sys.stdin.fileno(), 64):
            break
    return 0


if __name__ == "__main__":
    sys.exit(main())
