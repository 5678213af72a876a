# The firmware's main loop: read the host's commands, apply the motor rules,
# read the sensor, fuse, send frames; on absolute µs deadlines. Everything that
# touches the board comes in through ``hal`` (hal_rp2.py on the Pico; a
# simulated one in the unix port and in CPython), so this file runs on all three.

from rigfw.compat import collect_garbage, micropython
from rigfw.fusion import GATE_G, GyroBias, Mahony
from rigfw.motion import LeverArm
from rigfw.motor import MotorGate
from rigfw.mpu6050 import ACCEL_16G, GYRO_2000DPS, MPU6050, SensorFault
from rigfw.proto import (
    CMD_ARM,
    FLAG_ARMED,
    FLAG_OVERRUN,
    FLAG_SENSOR_FAULT,
    FLAG_WATCHDOG,
    ORIENT16,
    CommandParser,
    Encoder,
)

RATE_HZ = 200
STATUS_HZ = 20
MAX_DT_S = 0.05  # a longer gap between sensor reads is not integrated as one step
CLIP_SHARE = 0.98  # a gyro axis this near its full scale has clipped
# An iteration allocates about 5.5 KB (every float is a heap object under
# MicroPython: some 300 of them); ten are 55 KB of a Pico's 190 KB heap, and a
# collection of a heap that holds little else takes about 25 µs in the unix port
# (2.2 ms by bench/firmware_cost.py's RP2040 estimate), which fits the slack of
# a 200 Hz period beside a 2.7 ms iteration (bench/firmware_gc.py). The longest
# collection seen decides whether the slack holds one: a host's stall inside one
# (not a board's) postpones the later ones, at most to the twentieth iteration.
COLLECT_EVERY = 10
COLLECT_MARGIN_US = 200  # the slack left after a collection, for the wake-up


class Firmware:
    """One device: ``step()`` is one loop iteration, ``run()`` the fixed-rate loop.

    The HAL provides ticks_us(), ticks_diff(a, b), ticks_add(a, d), sleep_us(n),
    ``i2c`` (machine.I2C's readfrom_mem_into / writeto_mem), read_link() (the
    bytes the host sent since the last call, or None), write_link(buf) and
    set_motor(throttle 0…10000).

    ``sensor_pos_m``: where the sensor is from the bearing axis, in its own axes
    (x, y, z in metres, docs/firmware.md); the accelerometer's reading of the
    beam's own motion is taken out with it. ``gate_g``: the acceleration
    rejection's bound (None: no gate). ``gyro_fs``, ``accel_fs``: the MPU6050's
    FS_SEL and AFS_SEL (rigfw.mpu6050). ``send_rate``: each orientation frame
    carries the gyro's rate, its bias removed (types 0x11, 0x12).
    """

    def __init__(
        self,
        hal,
        frame_type=ORIENT16,
        rate_hz=RATE_HZ,
        status_hz=STATUS_HZ,
        sensor_pos_m=None,
        gate_g=GATE_G,
        gyro_fs=GYRO_2000DPS,
        accel_fs=ACCEL_16G,
        send_rate=False,
    ):
        self.hal = hal
        self.frame_type = frame_type
        self.period_us = 1_000_000 // rate_hz
        self.status_every = max(1, rate_hz // status_hz)
        now = hal.ticks_us()
        hal.set_motor(0)  # the disarmed output from power-on
        self.gate = MotorGate(now, diff=hal.ticks_diff)
        self.parser = CommandParser()
        self.encoder = Encoder()
        self.imu = MPU6050(hal.i2c)
        self.bias = GyroBias()
        self.fusion = Mahony(gate_g=gate_g)
        self.lever = LeverArm(sensor_pos_m) if sensor_pos_m is not None else None
        self.send_rate = send_rate
        self.rate = (0.0, 0.0, 0.0)  # the last reading's, bias removed (rad/s)
        self.gyro_clipped = 0  # readings with an axis at the gyro's full scale
        self.aligned = False
        self.fault = None  # the sensor's failure, once it failed
        self.iterations = 0
        self.overruns = 0  # iterations that ended after the next one's deadline
        self._overruns_sent = 0  # as of the last STATUS (its overrun bit: any since)
        self.frames_sent = 0
        self.collect_every = COLLECT_EVERY
        self.collections = 0  # in the slack, by run()
        self.collect_us_max = 0
        self.collect_us_sum = 0
        self._since_collect = 0
        self._last_read_us = now
        self._read_us = now  # when the last burst was read
        # The frames' t_us wraps at 2³² (protocol v1); MicroPython's ticks wrap
        # at 2³⁰ on the board, so the frames carry a 32-bit count of our own.
        self._t32 = 0
        self._last_tick = now
        self._sent_state = -1  # the flags of the last STATUS sent
        try:
            self.imu.init(rate_divider=0, gyro_fs=gyro_fs, accel_fs=accel_fs)
        except SensorFault as exc:
            self._sensor_failed(exc)

    def _sensor_failed(self, exc):
        self.fault = str(exc)
        self.gate.fault()

    @micropython.native
    def step(self, now_us):
        hal, gate = self.hal, self.gate
        # the watchdog first: a command that arrives after a gap (this loop stalled)
        # must not hide the gap
        gate.tick(now_us)
        # then the sensor, stamped as it is read: the iteration starts on the
        # timer's deadline, so the frames' t_us keep its schedule whatever the
        # commands below cost
        fresh = self.fault is None and self._read()
        data = hal.read_link()
        if data:
            for throttle, flags in self.parser.feed(data):
                gate.command(throttle, flags & CMD_ARM, now_us)
        hal.set_motor(gate.applied())
        if fresh and self._fuse():
            m = self.fusion.m  # the update's own matrix, not a copy
            rate = self.rate if self.send_rate else None
            hal.write_link(self.encoder.orientation(self.frame_type, self._t32, m, rate))
            self.frames_sent += 1
        # STATUS at its rate, and at once when the motor's state changes (a cut by
        # the watchdog is seen in one loop period, not in up to one STATUS period)
        state = self._flags()
        if self.iterations % self.status_every == 0 or state != self._sent_state:
            # an overrun is reported in the next STATUS, not one of its own
            late = FLAG_OVERRUN if self.overruns != self._overruns_sent else 0
            self._overruns_sent = self.overruns
            hal.write_link(self.encoder.status(state | late, gate.applied()))
            self._sent_state = state
        self.iterations += 1

    @micropython.native
    def _read(self):
        """One burst from the sensor, its time kept; True when it came."""
        now = self.hal.ticks_us()
        try:
            fresh = self.imu.read()
        except SensorFault as exc:
            self._sensor_failed(exc)
            return False
        if fresh:
            self._t32 = (self._t32 + self.hal.ticks_diff(now, self._last_tick)) & 0xFFFFFFFF
            self._last_tick = now
            self._read_us = now
        return fresh

    @micropython.native
    def _fuse(self):
        """The last reading into the attitude; True when there is one to send."""
        now_us = self._read_us
        gx, gy, gz = self.imu.gyro
        ax, ay, az = self.imu.accel
        dt_s = self.hal.ticks_diff(now_us, self._last_read_us) * 1e-6
        self._last_read_us = now_us
        if not self.bias.add(gx, gy, gz, ax, ay, az):
            return False  # still measuring the gyro's bias (and gravity) at rest
        if not self.aligned:
            self.fusion.align(*self.bias.gravity)
            self.aligned = True
            return True
        bx, by, bz = self.bias.bias
        dt_s = dt_s if 0.0 < dt_s < MAX_DT_S else self.period_us * 1e-6
        clip = CLIP_SHARE * self.imu.gyro_range_rad_s
        if abs(gx) > clip or abs(gy) > clip or abs(gz) > clip:
            self.gyro_clipped += 1
            self.fusion.recover()  # what it integrated is short: gravity decides
        gx, gy, gz = gx - bx, gy - by, gz - bz
        self.rate = (gx, gy, gz)
        if self.lever is not None:
            ax, ay, az = self.lever.compensate(ax, ay, az, gx, gy, gz, dt_s)
        self.fusion.update(gx, gy, gz, ax, ay, az, dt_s)
        return True

    def _flags(self):
        gate = self.gate
        flags = (FLAG_ARMED if gate.armed else 0) | (FLAG_WATCHDOG if gate.watchdog_flag else 0)
        return flags | (FLAG_SENSOR_FAULT if self.fault is not None else 0)

    def run(self, should_stop=None):
        """The fixed-rate loop on absolute deadlines (a late iteration does not
        shift the ones after it; one a whole period late skips ahead), with the
        heap's garbage collected in the slack after an iteration, never inside one."""
        hal, period = self.hal, self.period_us
        deadline = hal.ticks_add(hal.ticks_us(), period)
        while should_stop is None or not should_stop():
            self.step(hal.ticks_us())
            self._collect_in_slack(deadline)
            wait = hal.ticks_diff(deadline, hal.ticks_us())
            if wait > 0:
                hal.sleep_us(wait)
            else:
                self.overruns += 1
                if wait < -period:
                    deadline = hal.ticks_us()
            deadline = hal.ticks_add(deadline, period)

    def _collect_in_slack(self, deadline):
        """Every :data:`COLLECT_EVERY` iterations, a collection, if the time left
        before the next deadline holds the longest one so far (else the next
        iteration's slack, and at twice the interval whatever is left): the heap
        never fills, so MicroPython's own collection, which runs inside whatever
        allocation finds the heap full (the sensor read, a frame), never comes."""
        self._since_collect += 1
        if self._since_collect < self.collect_every:
            return
        hal = self.hal
        start = hal.ticks_us()
        if (
            hal.ticks_diff(deadline, start) < self.collect_us_max + COLLECT_MARGIN_US
            and self._since_collect < 2 * self.collect_every
        ):
            return
        collect_garbage()
        took = hal.ticks_diff(hal.ticks_us(), start)
        self.collect_us_max = max(self.collect_us_max, took)
        self.collect_us_sum += took
        self.collections += 1
        self._since_collect = 0

    def stats(self):
        p, g = self.parser, self.gate
        return {
            "iterations": self.iterations,
            "overruns": self.overruns,
            "frames_sent": self.frames_sent,
            "commands": p.frames,
            "crc_errors": p.crc_errors,
            "unknown_type": p.unknown_type,
            "skipped_bytes": p.skipped_bytes,
            "seq_gaps": p.seq_gaps,
            "ignored_throttle": g.ignored_throttle,
            "refused_arm": g.refused_arm,
            "watchdog_trips": g.watchdog_trips,
            "bus_errors": self.imu.bus_errors,
            "bias_attempts": self.bias.attempts,
            "collections": self.collections,
            "collect_us_max": self.collect_us_max,
            "accel_rejected": self.fusion.rejected,
            "accel_recoveries": self.fusion.recoveries,
            "gyro_clipped": self.gyro_clipped,
            "sensor_fault": self.fault,
        }
