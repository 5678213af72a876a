# An MPU6050 on a simulated I2C bus, at the register level: the firmware's
# driver configures it and reads it as it would the chip, so a wrong register
# or a wrong scale shows. Registers: InvenSense RM-MPU-6000A-00 rev 4.2.

import math
import struct

WHO_AM_I = 0x75
ACCEL_XOUT_H = 0x3B
GYRO_CONFIG = 0x1B
ACCEL_CONFIG = 0x1C
PWR_MGMT_1 = 0x6B
CONFIG = 0x1A
# The digital low-pass filter's delay by DLPF_CFG 0…6 (register map, CONFIG),
# accelerometer and gyro, in s. The chip filters at 1 kHz before the host reads;
# here each is a first-order lag of that delay, applied between reads (exact for
# a reading held between them), and the vibration, which a 1 kHz filter meets
# before any read could alias it, is attenuated by that lag's gain at its own
# frequency and added after.
DLPF_DELAY_S = (
    (0.0, 0.00098),
    (0.0020, 0.0019),
    (0.0030, 0.0028),
    (0.0049, 0.0048),
    (0.0085, 0.0083),
    (0.0138, 0.0134),
    (0.0190, 0.0186),
)
RAD_S_PER_DEG_S = 3.141592653589793 / 180.0
EIO = 5


def _clamp16(v):
    v = round(v)
    return 32767 if v > 32767 else (-32768 if v < -32768 else v)


class SimMPU6050:
    """Registers in a bytearray; :meth:`set_motion` writes the data registers
    from true readings, scaled by the full-scale ranges the driver configured."""

    def __init__(self, who_am_i=0x68):
        self.regs = bytearray(128)
        self.regs[WHO_AM_I] = who_am_i
        self.regs[PWR_MGMT_1] = 0x40  # asleep at power-on, as the chip is
        self.fail_reads = 0  # the next this many reads raise OSError (a bus glitch)
        self.dead = False  # every transfer fails (unplugged)
        self.frozen = False  # the data registers stop changing
        self._accel = None  # the filters' state
        self._gyro = None

    def set_motion(self, accel_g, gyro_rad_s, temp_c=25.0, dt_s=None, vibration=None, t_s=0.0):
        """The true readings (``dt_s`` after the last), through the configured
        low-pass (``dt_s`` None: the readings as they are, held); ``vibration``
        (g, rad/s, Hz) on top; saturated at the ranges."""
        if self.frozen or self.regs[PWR_MGMT_1] & 0x40:
            return  # asleep: the data registers hold
        a_lsb = 16384 >> ((self.regs[ACCEL_CONFIG] >> 3) & 3)  # LSB per g
        g_lsb = 131.0 / (1 << ((self.regs[GYRO_CONFIG] >> 3) & 3))  # LSB per °/s
        delay_a, delay_g = DLPF_DELAY_S[min(6, self.regs[CONFIG] & 7)]
        self._accel = _lag(self._accel, accel_g, dt_s, delay_a)
        self._gyro = _lag(self._gyro, gyro_rad_s, dt_s, delay_g)
        accel, gyro = self._accel, self._gyro
        if vibration is not None and vibration[2] > 0.0:
            vib_g, vib_rad_s, hz = vibration
            w = 2.0 * math.pi * hz
            accel = _shaken(accel, vib_g / math.sqrt(1.0 + (w * delay_a) ** 2), w * t_s)
            gyro = _shaken(gyro, vib_rad_s / math.sqrt(1.0 + (w * delay_g) ** 2), w * t_s)
        values = [_clamp16(a * a_lsb) for a in accel]
        values.append(_clamp16((temp_c - 36.53) * 340.0))
        values += [_clamp16(g / RAD_S_PER_DEG_S * g_lsb) for g in gyro]
        struct.pack_into(">7h", self.regs, ACCEL_XOUT_H, *values)

    def read(self, reg, buf):
        if self.dead or self.fail_reads > 0:
            self.fail_reads = max(0, self.fail_reads - 1)
            raise OSError(EIO)
        for k in range(len(buf)):
            buf[k] = self.regs[(reg + k) & 0x7F]

    def write(self, reg, data):
        if self.dead:
            raise OSError(EIO)
        for k in range(len(data)):
            self.regs[(reg + k) & 0x7F] = data[k]


def _lag(state, x, dt_s, tau_s):
    if state is None or dt_s is None or tau_s <= 0.0:
        return list(x)
    k = 1.0 - math.exp(-dt_s / tau_s)
    return [state[i] + k * (x[i] - state[i]) for i in range(3)]


def _shaken(v, amplitude, phase):
    """Each axis shaken at the propeller's frequency, a third of a turn apart."""
    return [v[k] + amplitude * math.sin(phase + 2.0944 * k) for k in range(3)]


class SimI2C:
    """machine.I2C's memory methods over simulated devices (address → device); a
    missing address fails as a real bus does (no acknowledge)."""

    def __init__(self, devices):
        self.devices = devices

    def _dev(self, addr):
        dev = self.devices.get(addr)
        if dev is None:
            raise OSError(EIO)
        return dev

    def readfrom_mem_into(self, addr, memaddr, buf):
        self._dev(addr).read(memaddr, buf)

    def readfrom_mem(self, addr, memaddr, nbytes):
        buf = bytearray(nbytes)
        self._dev(addr).read(memaddr, buf)
        return bytes(buf)

    def writeto_mem(self, addr, memaddr, buf):
        self._dev(addr).write(memaddr, buf)
