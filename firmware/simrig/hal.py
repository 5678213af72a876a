# The HAL of the simulated board: the firmware's I2C reaches a simulated
# MPU6050 whose registers follow the beam, its motor output drives the beam's
# ESC, its link is whatever byte pipe it is given, and its clock is real or
# virtual. Runs in the MicroPython unix port and in CPython.

import sys
import time

from rigfw.fusion import GATE_G
from rigfw.motor import esc_pulse_us
from simrig.mpu6050 import ACCEL_XOUT_H, SimI2C, SimMPU6050

MICROPYTHON = sys.implementation.name == "micropython"


def firmware_settings(params, beam):
    """The firmware's own settings from the board's parameters: the lever arm as
    the builder measured it (``lever_arm``: true, the default, the board's true
    position; false, none), the acceleration gate (``accel_gate_g``, None: none),
    whether the frames carry the gyro's rate (``send_rate``)."""
    out = {
        "gate_g": params.get("accel_gate_g", GATE_G),
        "send_rate": params.get("send_rate", False),
    }
    for key in ("gyro_fs", "accel_fs"):  # the MPU6050's ranges, if not the firmware's own
        if key in params:
            out[key] = params[key]
    if params.get("lever_arm", True):
        out["sensor_pos_m"] = beam.sensor_position()
    return out


class VirtualClock:
    """Time that passes only when the firmware sleeps (tests: faster than real
    time, and the same every run)."""

    def __init__(self, start_us=0):
        self.now_us = start_us

    def ticks_us(self):
        return self.now_us

    def ticks_diff(self, a, b):
        return a - b

    def ticks_add(self, a, d):
        return a + d

    def sleep_us(self, n):
        self.now_us += max(0, int(n))


class BoardClock(VirtualClock):
    """The simulated MCU's clock: the firmware's own schedule, paced to the host's
    real time. It advances by what the firmware sleeps, so each iteration starts
    on its deadline, as a board's timer-driven loop does within microseconds; the
    host's scheduling delays (milliseconds on a loaded machine, which a board does
    not have) become the link's latency, not jitter or drift of the MCU's clock.
    The pacing catches up after a late wake-up, so the clock keeps real time. A
    wake-up over 20 ms late is the host (or its virtual machine) stopping us, not
    an event of the simulated world: neither the beam nor the firmware's watchdog
    lives through it. A stall of the daemon alone still trips the watchdog, as it
    must. The firmware's own cost is not modelled here (it is
    bench/firmware_cost.py's), so this board never overruns."""

    STALL_US = 20_000
    SPIN_US = 300

    def __init__(self):
        if MICROPYTHON:
            self._now, self._diff = time.ticks_us, time.ticks_diff
            self._add, self._sleep = time.ticks_add, time.sleep_us
        else:
            self._now = lambda: time.monotonic_ns() // 1000
            self._diff = lambda a, b: a - b
            self._add = lambda a, d: a + d
            self._sleep = lambda n: time.sleep(n / 1e6)
        super().__init__(0)
        self._origin = self._now()  # the host's time at which the board's is 0

    def sleep_us(self, n):
        super().sleep_us(n)
        target = self._add(self._origin, self.now_us)
        # sleep to just short of the target, then spin: a host's sleep wakes up
        # late by its scheduler's jitter
        ahead = self._diff(target, self._now())
        if ahead > self.SPIN_US:
            self._sleep(ahead - self.SPIN_US)
        while self._diff(target, self._now()) > 0:
            pass
        late = self._diff(self._now(), target)
        if late > self.STALL_US:
            self._origin = self._add(self._origin, late)


class _BeamBus(SimI2C):
    """The bus: a burst read of the data registers first brings the beam, and the
    chip's registers, up to now."""

    def __init__(self, hal):
        super().__init__({0x68: hal.chip})
        self.hal = hal

    def readfrom_mem_into(self, addr, memaddr, buf):
        if memaddr == ACCEL_XOUT_H:
            self.hal.sync()
        super().readfrom_mem_into(addr, memaddr, buf)


class SimHal:
    """``link`` has read() (bytes or None, never blocking) and write(buf);
    ``on_motor(t_s, running, quiet_s)`` hears every start and stop of the motor,
    with how long the link had been quiet then (what a scope on the wire and the
    ESC would show: the last byte in, the pulse dropping to 1000 µs)."""

    def __init__(self, beam, clock, link, on_motor=None):
        self.beam = beam
        self.clock = clock
        self.link = link
        self.on_motor = on_motor
        self.chip = SimMPU6050()
        self.i2c = _BeamBus(self)
        self.ticks_us = clock.ticks_us
        self.ticks_diff = clock.ticks_diff
        self.ticks_add = clock.ticks_add
        self.pulse_us = 1000
        self._t0 = clock.ticks_us()
        self._synced_us = self._t0
        self._last_rx_us = self._t0

    def sync(self):
        """Run the beam up to now and put its readings in the chip's registers."""
        now = self.clock.ticks_us()
        dt_us = self.clock.ticks_diff(now, self._synced_us)
        if dt_us > 0:
            self.beam.advance(dt_us * 1e-6)
            self._synced_us = now
        accel, gyro = self.beam.readings()
        beam = self.beam
        self.chip.set_motion(
            accel, gyro, dt_s=max(0, dt_us) * 1e-6, vibration=beam.vibration(), t_s=beam.t_s
        )

    def sleep_us(self, n):
        self.clock.sleep_us(n)

    def set_motor(self, throttle):
        pulse = esc_pulse_us(throttle)
        if (pulse > 1000) != (self.pulse_us > 1000) and self.on_motor is not None:
            now = self.clock.ticks_us()
            t_s = self.clock.ticks_diff(now, self._t0) * 1e-6
            self.on_motor(t_s, pulse > 1000, self.clock.ticks_diff(now, self._last_rx_us) * 1e-6)
        self.pulse_us = pulse
        # the ESC: 1000–2000 µs to 0…1 (it has its own lag: the beam's motor_tau_s)
        self.beam.u_cmd = min(1.0, max(0.0, (pulse - 1000) / 1000.0))

    def read_link(self):
        data = self.link.read()
        if data:
            self._last_rx_us = self.clock.ticks_us()
        return data

    def write_link(self, buf):
        self.link.write(bytes(buf))


class MemoryLink:
    """A link to a host in the same process (tests): bytes each way."""

    def __init__(self):
        self.to_device = bytearray()
        self.from_device = bytearray()

    def read(self):
        if not self.to_device:
            return None
        data = bytes(self.to_device)
        self.to_device = bytearray()
        return data

    def write(self, buf):
        self.from_device.extend(buf)
