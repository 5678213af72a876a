# One loop iteration of the firmware, and its parts, timed one call at a time
# in MicroPython (bench/firmware_cost.py runs this and keeps the numbers).
# Prints one JSON line: per part, the median and p99 over N calls, in µs.
# The parts are timed from functions at module level: the same calls made from
# a closure took twice as long in the unix port (a benchmark's artefact).

import gc
import json
import time

from rigfw.app import Firmware
from rigfw.fusion import Mahony
from rigfw.motion import LeverArm
from rigfw.motor import MotorGate
from rigfw.mpu6050 import MPU6050
from rigfw.proto import COMMAND, ORIENT8, ORIENT16, CommandParser, Encoder, crc16

N = 2000
_body = bytes((COMMAND, 0, 0xC4, 0x09, 1))
_crc = crc16(_body)
FRAME = b"\xa5\x5a" + _body + bytes((_crc & 0xFF, _crc >> 8))


class QuietBus:
    """A bus that answers at once with bytes that move (the transfer itself is
    the I2C hardware's on the board: ≈ 0.38 ms at 400 kHz, counted apart)."""

    def __init__(self):
        self.k = 0

    def readfrom_mem_into(self, addr, reg, buf):
        if len(buf) == 1:  # WHO_AM_I
            buf[0] = 0x68
            return
        self.k += 1
        buf[0] = self.k & 0xFF
        buf[4] = 0x20  # ~1 g on z

    def writeto_mem(self, addr, reg, buf):
        pass


class BenchHal:
    """The board's HAL minus the board: one COMMAND per read, writes dropped, the
    clock real (the firmware's own work only)."""

    def __init__(self):
        self.i2c = QuietBus()
        self.ticks_us, self.ticks_diff = time.ticks_us, time.ticks_diff
        self.ticks_add, self.sleep_us = time.ticks_add, time.sleep_us

    def read_link(self):
        return FRAME

    def write_link(self, buf):
        pass

    def set_motor(self, throttle):
        pass


fusion, enc, parser, gate = Mahony(), Encoder(), CommandParser(), MotorGate(0)
m = fusion.m  # the frames encode a real rotation
imu = MPU6050(QuietBus())
# configured as on the seed's stand: the sensor 0.24 m from the bearing
fw = Firmware(BenchHal(), frame_type=ORIENT16, sensor_pos_m=(0.05, -0.2, 0.12))
lever = LeverArm((0.05, -0.2, 0.12))


def stats(samples):
    s = sorted(samples)
    return {"median_us": s[len(s) // 2], "p99_us": s[(len(s) * 99) // 100]}


def timed(fn):
    out = []
    ticks, diff = time.ticks_us, time.ticks_diff
    for k in range(N):
        t0 = ticks()
        fn(k)
        out.append(diff(ticks(), t0))
    return stats(out)


def mahony(k):
    fusion.update(0.01, -0.02, 0.3, 0.1, 0.7, 0.7, 0.005)  # the matrix with it


def lever_arm(k):
    lever.compensate(0.1, 0.7, 0.7, 0.01, -0.02, 0.3 + k * 1e-6, 0.005)


def orient8(k):
    enc.orientation(ORIENT8, k, m)


def orient16(k):
    enc.orientation(ORIENT16, k, m)


def status(k):
    enc.status(1, 2500)


def command(k):
    parser.feed(FRAME)


def gate_step(k):
    gate.tick(k * 5000)
    gate.command(0, 1, k * 5000)


def sensor(k):
    imu.read()


_raw = bytearray(14)


def bus(k):  # the stand-in bus alone: on the board, C and the transfer (counted apart)
    imu.i2c.readfrom_mem_into(0x68, 0x3B, _raw)


def iteration(k):
    fw.step(time.ticks_us())


def collect_after_ten():
    """A collection of ten iterations' garbage (what Firmware.run collects in
    its slack every ten), timed alone."""
    for _ in range(10):
        fw.step(time.ticks_us())
    t0 = time.ticks_us()
    gc.collect()
    return time.ticks_diff(time.ticks_us(), t0)


def add_test(p):  # the cited benchmark's loop, as it is written there
    for _i in range(p[0]):
        C = p[1] + p[2]  # noqa: F841


def reference_s(args, n=100_000, runs=3):
    """Seconds for 1 M iterations of the benchmark's add loop (median of runs of
    ``n``): the yardstick that turns this machine's times into a board's."""
    out = []
    for _ in range(runs):
        t0 = time.ticks_us()
        add_test([n, args[0], args[1]])
        out.append(time.ticks_diff(time.ticks_us(), t0))
    return sorted(out)[runs // 2] * (1_000_000 / n) * 1e-6


def main():
    for _ in range(300):  # past the gyro's bias at boot: fusion and frames run
        iteration(0)
    parts = {
        "iteration": timed(iteration),
        "mahony_update": timed(mahony),
        "lever_arm": timed(lever_arm),
        "orient8": timed(orient8),
        "orient16": timed(orient16),
        "status": timed(status),
        "command": timed(command),
        "gate": timed(gate_step),
        "sensor": timed(sensor),
        "bus": timed(bus),
        "collect": stats([collect_after_ten() for _ in range(N // 10)]),
    }
    assert fw.frames_sent > N and fw.fault is None
    parts["reference_s"] = {
        "float_add_1m": reference_s((12345678.1234, 56781234.5678)),
        "int_add_1m": reference_s((12345678, 56781234)),
    }
    print(json.dumps(parts))


if __name__ == "__main__":
    main()
