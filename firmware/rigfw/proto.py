# Protocol v1, the device's side, written from docs/protocol.md alone (it never
# imports rigd): the second implementation, which keeps the document honest.
# Runs under MicroPython (board and unix port) and CPython: plain classes,
# struct and bytearray, no allocation per frame on the send path.

import struct
from array import array

from rigfw.compat import micropython, ptr8, ptr16

SYNC = b"\xa5\x5a"
ORIENT8 = 0x01
ORIENT16 = 0x02
STATUS = 0x03
# ORIENT8 and ORIENT16 with the gyro's rate (bias removed) after the matrix,
# three int16 in units of 1/500 rad/s about the sensor's x, y, z
ORIENT8_RATE = 0x11
ORIENT16_RATE = 0x12
WITH_RATE = {ORIENT8: ORIENT8_RATE, ORIENT16: ORIENT16_RATE}
RATE_SCALE = 500
COMMAND = 0x81
# The type fixes the body's length: there is no length byte.
BODY_LEN = {ORIENT8: 13, ORIENT16: 22, STATUS: 3, ORIENT8_RATE: 19, ORIENT16_RATE: 28, COMMAND: 3}
_COMMAND_LEN = 9  # sync, type, seq, body, CRC

FLAG_ARMED = 0x01
FLAG_WATCHDOG = 0x02
FLAG_SENSOR_FAULT = 0x04
FLAG_OVERRUN = 0x08  # the loop missed a deadline since the previous STATUS
CMD_ARM = 0x01
THROTTLE_FULL = 10000
SCALE = {ORIENT8: 127, ORIENT16: 16384}
LIMIT = {ORIENT8: 127, ORIENT16: 32767}


def _crc_table():
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return table


_TABLE = array("H", _crc_table())


@micropython.viper
def _crc16(data: ptr8, start: int, end: int, crc: int, table: ptr16) -> int:
    # viper: machine-word integers and raw loads, 4x the native emitter's speed
    # on a frame (the CRC was half of an ORIENT16 frame's cost)
    for k in range(start, end):
        crc = ((crc << 8) & 0xFFFF) ^ table[((crc >> 8) ^ data[k]) & 0xFF]
    return crc


def crc16(data, start=0, end=None, crc=0xFFFF):
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final xor)
    over data[start:end]."""
    return _crc16(data, start, len(data) if end is None else end, crc, _TABLE)


class Encoder:
    """Frames from the device: one buffer a type, reused, and a sequence counter
    a type (each wraps at 256)."""

    def __init__(self):
        self._seq = {ORIENT8: 0, ORIENT16: 0, STATUS: 0, ORIENT8_RATE: 0, ORIENT16_RATE: 0}
        self._buf = {t: bytearray(6 + BODY_LEN[t]) for t in self._seq}
        self._vals = [0] * 9
        for t, buf in self._buf.items():
            buf[0], buf[1], buf[2] = 0xA5, 0x5A, t

    @micropython.native
    def _finish(self, ftype):
        buf = self._buf[ftype]
        buf[3] = self._seq[ftype]
        self._seq[ftype] = (self._seq[ftype] + 1) & 0xFF
        n = 4 + BODY_LEN[ftype]
        struct.pack_into("<H", buf, n, crc16(buf, 2, n))
        return buf

    @micropython.native
    def orientation(self, ftype, t_us, m, rate=None):
        """ORIENT8 or ORIENT16: ``t_us`` (wrapped to 32 bits) and the matrix ``m``,
        nine floats row-major, each rounded to the type's scale and clamped; with
        ``rate`` (rad/s about x, y, z) the same type with the rate."""
        wire = ftype if rate is None else WITH_RATE[ftype]
        buf, vals = self._buf[wire], self._vals
        scale, limit = SCALE[ftype], LIMIT[ftype]
        for k in range(9):
            v = round(m[k] * scale)
            vals[k] = limit if v > limit else (-limit if v < -limit else v)
        fmt = "<I9b" if ftype == ORIENT8 else "<I9h"
        struct.pack_into(fmt, buf, 4, t_us & 0xFFFFFFFF, *vals)
        if rate is not None:
            at = 4 + BODY_LEN[ftype]
            for k in range(3):
                v = round(rate[k] * RATE_SCALE)
                struct.pack_into(
                    "<h", buf, at + 2 * k, 32767 if v > 32767 else (-32768 if v < -32768 else v)
                )
        return self._finish(wire)

    @micropython.native
    def status(self, flags, throttle_applied):
        buf = self._buf[STATUS]
        struct.pack_into("<BH", buf, 4, flags & 0xFF, throttle_applied)
        return self._finish(STATUS)


class CommandParser:
    """COMMAND frames from the host, out of any chunking of the byte stream. A bad
    CRC, a type not for the device or garbage drops one byte, and the parser scans
    for the next sync; the counters say where every byte went."""

    def __init__(self):
        self._buf = bytearray()
        self.frames = 0
        self.crc_errors = 0
        self.unknown_type = 0
        self.skipped_bytes = 0
        self.seq_gaps = 0
        self._last_seq = -1

    @micropython.native
    def feed(self, data):
        """The commands completed by ``data``: a list of (throttle, flags)."""
        if not self._buf and len(data) == _COMMAND_LEN:
            one = self._one(data)  # the usual read: exactly one whole frame
            if one is not None:
                return [one]
        buf = self._buf
        buf.extend(data)
        out = []
        pos, n = 0, len(buf)
        while n - pos >= 2:
            if buf[pos] != 0xA5 or buf[pos + 1] != 0x5A:
                pos += 1
                self.skipped_bytes += 1
                continue
            if n - pos < 3:
                break
            if buf[pos + 2] != COMMAND:
                self.unknown_type += 1
                pos += 1
                continue
            end = pos + 6 + BODY_LEN[COMMAND]
            if end > n:
                break
            crc = buf[end - 2] | (buf[end - 1] << 8)
            if crc16(buf, pos + 2, end - 2) != crc:
                self.crc_errors += 1
                pos += 1
                continue
            self._count_seq(buf[pos + 3])
            throttle = buf[pos + 4] | (buf[pos + 5] << 8)
            out.append((throttle, buf[pos + 6]))
            self.frames += 1
            pos = end
        if pos:
            self._buf = buf[pos:]
        return out

    @micropython.native
    def _one(self, data):
        """``data`` as one valid COMMAND frame, or None (then the general path
        scans it, and counts what it skips)."""
        if data[0] != 0xA5 or data[1] != 0x5A or data[2] != COMMAND:
            return None
        if crc16(data, 2, _COMMAND_LEN - 2) != data[7] | (data[8] << 8):
            return None
        self._count_seq(data[3])
        self.frames += 1
        return (data[4] | (data[5] << 8), data[6])

    def _count_seq(self, seq):
        if self._last_seq >= 0:
            self.seq_gaps += (seq - self._last_seq - 1) & 0xFF
        self._last_seq = seq
