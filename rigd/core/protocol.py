"""Wire protocol v1: framing, CRC and a sans-I/O decoder (see docs/protocol.md).

Every frame is ``A5 5A | type u8 | seq u8 | body | crc u16`` (little-endian).
The type fixes the body length, so there is no length byte a corrupt byte could
turn into a request to swallow the following frames.
"""

from __future__ import annotations

import binascii
import struct
from collections.abc import Iterable
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Final

SYNC: Final = b"\xa5\x5a"
HEADER_LEN: Final = 4  # sync (2) + type + seq
CRC_LEN: Final = 2


class FrameType(IntEnum):
    ORIENT8 = 0x01
    ORIENT16 = 0x02
    STATUS = 0x03
    ORIENT8_RATE = 0x11  # ORIENT8 and the gyro's rate (optional, docs/protocol.md)
    ORIENT16_RATE = 0x12
    COMMAND = 0x81

    @classmethod
    def orientation(cls, name: str) -> FrameType:
        """The orientation frame a config names (``serial.frame_type``: "orient8", "orient16")."""
        frame_type = cls[name.upper()]
        if frame_type not in (cls.ORIENT8, cls.ORIENT16):
            raise ValueError(f"{name}: not an orientation frame")
        return frame_type

    @property
    def config_name(self) -> str:
        """As ``serial.frame_type`` spells it."""
        return self.name.lower()

    @property
    def with_rate(self) -> FrameType:
        """The wire type of this orientation frame with the rate in it."""
        return FrameType(int(self) | _RATE_BIT)


_RATE_BIT: Final = 0x10  # an orientation type with this bit carries the rate


BODY_LEN: Final[dict[int, int]] = {
    FrameType.ORIENT8: 4 + 9,
    FrameType.ORIENT16: 4 + 18,
    FrameType.STATUS: 1 + 2,
    FrameType.ORIENT8_RATE: 4 + 9 + 6,
    FrameType.ORIENT16_RATE: 4 + 18 + 6,
    FrameType.COMMAND: 2 + 1,
}
ORIENTATION_TYPES: Final = frozenset(
    {FrameType.ORIENT8, FrameType.ORIENT16, FrameType.ORIENT8_RATE, FrameType.ORIENT16_RATE}
)
MCU_TO_PC: Final = ORIENTATION_TYPES | {FrameType.STATUS}
PC_TO_MCU: Final = frozenset({FrameType.COMMAND})

ORIENT8_SCALE: Final = 127.0
ORIENT16_SCALE: Final = 16384.0
US_WRAP: Final = 1 << 32  # the frames' t_us: a uint32 count of µs, wrapping every 71.6 min


def us_elapsed(t_us: float, since_us: float) -> float:
    """µs from ``since_us`` to ``t_us`` on the device's wrapping clock (0 … 2³²)."""
    return (t_us - since_us) % US_WRAP


RATE_SCALE: Final = 500.0  # LSB per rad/s: 2 mrad/s a count, ±65.5 rad/s
THROTTLE_FULL: Final = 10000

STATUS_ARMED: Final = 0x01
STATUS_WATCHDOG: Final = 0x02
STATUS_SENSOR_FAULT: Final = 0x04
STATUS_OVERRUN: Final = 0x08  # optional: the device's loop missed a deadline
COMMAND_ARM: Final = 0x01

_ORIENT8 = struct.Struct("<I9b")
_ORIENT16 = struct.Struct("<I9h")
_RATE = struct.Struct("<3h")
_STATUS = struct.Struct("<BH")
_COMMAND = struct.Struct("<HB")


def crc16(data: bytes | bytearray | memoryview) -> int:
    """CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no final xor."""
    # binascii.crc_hqx is exactly this polynomial, unreflected, in C.
    return binascii.crc_hqx(data, 0xFFFF)


def frame_size(frame_type: int) -> int:
    return HEADER_LEN + BODY_LEN[frame_type] + CRC_LEN


@dataclass(frozen=True, slots=True)
class Orientation:
    """An orientation frame: MCU time and the raw matrix elements, row-major;
    ``frame_type`` the matrix's resolution (ORIENT8 or ORIENT16), and
    ``rate_raw`` the gyro's rate in RATE_SCALE counts about the sensor's axes
    when the device sent it (types 0x11, 0x12)."""

    seq: int
    t_us: int
    raw: tuple[int, ...]
    frame_type: FrameType
    rate_raw: tuple[int, int, int] | None = None

    @property
    def wire_type(self) -> FrameType:
        """The type byte it came with."""
        return self.frame_type if self.rate_raw is None else self.frame_type.with_rate

    def rate_rad_s(self) -> tuple[float, float, float] | None:
        """The device's rate about its sensor's x, y, z (rad/s), if it sent one."""
        r = self.rate_raw
        return None if r is None else (r[0] / RATE_SCALE, r[1] / RATE_SCALE, r[2] / RATE_SCALE)

    @property
    def scale(self) -> float:
        return ORIENT8_SCALE if self.frame_type is FrameType.ORIENT8 else ORIENT16_SCALE

    def matrix(self) -> list[list[float]]:
        s = self.scale
        r = self.raw
        return [
            [r[0] / s, r[1] / s, r[2] / s],
            [r[3] / s, r[4] / s, r[5] / s],
            [r[6] / s, r[7] / s, r[8] / s],
        ]


@dataclass(frozen=True, slots=True)
class Status:
    seq: int
    flags: int
    throttle_applied: int

    @property
    def armed(self) -> bool:
        return bool(self.flags & STATUS_ARMED)

    @property
    def watchdog(self) -> bool:
        return bool(self.flags & STATUS_WATCHDOG)

    @property
    def sensor_fault(self) -> bool:
        return bool(self.flags & STATUS_SENSOR_FAULT)

    @property
    def overrun(self) -> bool:
        return bool(self.flags & STATUS_OVERRUN)


@dataclass(frozen=True, slots=True)
class Command:
    seq: int
    throttle: int
    arm: bool


Frame = Orientation | Status | Command


def _pack(frame_type: int, seq: int, body: bytes) -> bytes:
    head = bytes((frame_type, seq & 0xFF)) + body
    return SYNC + head + struct.pack("<H", crc16(head))


def encode_command(seq: int, throttle: int, arm: bool) -> bytes:
    throttle = max(0, min(THROTTLE_FULL, int(throttle)))
    return _pack(FrameType.COMMAND, seq, _COMMAND.pack(throttle, COMMAND_ARM if arm else 0))


def encode_status(seq: int, flags: int, throttle_applied: int) -> bytes:
    return _pack(FrameType.STATUS, seq, _STATUS.pack(flags & 0xFF, throttle_applied))


def encode_orientation(
    seq: int,
    t_us: int,
    raw: Iterable[int],
    frame_type: FrameType,
    rate_raw: Iterable[int] | None = None,
) -> bytes:
    """An ORIENT8 or ORIENT16 frame; with ``rate_raw`` (RATE_SCALE counts, x y z)
    the same with the rate (0x11, 0x12)."""
    packer = _ORIENT8 if frame_type is FrameType.ORIENT8 else _ORIENT16
    body = packer.pack(t_us & 0xFFFFFFFF, *raw)
    if rate_raw is None:
        return _pack(frame_type, seq, body)
    return _pack(frame_type.with_rate, seq, body + _RATE.pack(*rate_raw))


def rate_counts(rate_rad_s: Iterable[float]) -> tuple[int, int, int]:
    """A rate (rad/s, x y z) as the wire carries it: rounded, clamped to int16."""
    x, y, z = (max(-32768, min(32767, round(w * RATE_SCALE))) for w in rate_rad_s)
    return x, y, z


def _parse(frame_type: int, seq: int, body: bytes) -> Frame:
    if frame_type in _ORIENT_PARSERS:
        base, packer = _ORIENT_PARSERS[frame_type]
        t_us, *raw = packer.unpack_from(body)
        rate = _RATE.unpack_from(body, packer.size) if frame_type & _RATE_BIT else None
        return Orientation(seq, t_us, tuple(raw), base, rate)
    if frame_type == FrameType.STATUS:
        flags, applied = _STATUS.unpack(body)
        return Status(seq, flags, applied)
    throttle, cflags = _COMMAND.unpack(body)
    return Command(seq, throttle, bool(cflags & COMMAND_ARM))


# wire type → (the matrix's resolution, its body's layout)
_ORIENT_PARSERS: Final[dict[int, tuple[FrameType, struct.Struct]]] = {
    FrameType.ORIENT8: (FrameType.ORIENT8, _ORIENT8),
    FrameType.ORIENT16: (FrameType.ORIENT16, _ORIENT16),
    FrameType.ORIENT8_RATE: (FrameType.ORIENT8, _ORIENT8),
    FrameType.ORIENT16_RATE: (FrameType.ORIENT16, _ORIENT16),
}


@dataclass(slots=True)
class DecoderStats:
    """Every byte the decoder saw ends up in exactly one of these buckets or the buffer."""

    bytes_in: int = 0
    frames: int = 0
    skipped_bytes: int = 0  # bytes thrown away while hunting for a sync
    crc_errors: int = 0
    unknown_type: int = 0
    seq_gaps: int = 0  # frames missing according to the per-type sequence counter
    by_type: dict[int, int] = field(default_factory=dict)


class Decoder:
    """Sans-I/O frame decoder: feed any chunk of bytes, get the complete frames.

    It never raises on bad input: garbage, truncation and bad CRCs make it skip
    one byte and scan for the next sync, and every drop is counted in ``stats``.
    """

    def __init__(self, accept: frozenset[FrameType] = MCU_TO_PC) -> None:
        self._accept = frozenset(int(t) for t in accept)
        self._buf = bytearray()
        self._last_seq: dict[int, int] = {}
        self.stats = DecoderStats()

    @property
    def pending(self) -> int:
        """Bytes held back because they may be the start of a frame."""
        return len(self._buf)

    def feed(self, data: bytes | bytearray | memoryview) -> list[Frame]:
        self.stats.bytes_in += len(data)
        buf = self._buf
        buf += data
        out: list[Frame] = []
        pos = 0
        n = len(buf)
        while True:
            start = buf.find(SYNC, pos)
            if start < 0:
                # Keep a trailing A5: it may be the first half of the next sync.
                keep = 1 if n and buf[n - 1] == SYNC[0] else 0
                self.stats.skipped_bytes += n - pos - keep
                pos = n - keep
                break
            self.stats.skipped_bytes += start - pos
            pos = start
            if n - pos < HEADER_LEN:
                break
            frame_type = buf[pos + 2]
            if frame_type not in self._accept:
                self.stats.unknown_type += 1
                self.stats.skipped_bytes += 1
                pos += 1
                continue
            size = HEADER_LEN + BODY_LEN[frame_type] + CRC_LEN
            if n - pos < size:
                break
            end = pos + size
            if not _intact(buf, pos, end):
                self.stats.crc_errors += 1
                self.stats.skipped_bytes += 1
                pos += 1
                continue
            seq = buf[pos + 3]
            out.append(_parse(frame_type, seq, bytes(buf[pos + HEADER_LEN : end - CRC_LEN])))
            self._count(frame_type, seq)
            pos = end
        del buf[:pos]
        return out

    def _count(self, frame_type: int, seq: int) -> None:
        stats = self.stats
        stats.frames += 1
        stats.by_type[frame_type] = stats.by_type.get(frame_type, 0) + 1
        last = self._last_seq.get(frame_type)
        if last is not None:
            stats.seq_gaps += (seq - last - 1) & 0xFF
        self._last_seq[frame_type] = seq


def _intact(buf: bytearray, start: int, end: int) -> bool:
    """The frame in ``buf[start:end]`` (from its sync) has the CRC it carries."""
    crc_rx: int = _CRC.unpack_from(buf, end - CRC_LEN)[0]
    return crc16(memoryview(buf)[start + 2 : end - CRC_LEN]) == crc_rx


_CRC: Final = struct.Struct("<H")
_ORIENTATION_SIZES: Final = {int(t): frame_size(t) for t in ORIENTATION_TYPES}


class FrameSpotter:
    """Counts the orientation frames (either type) that the bytes so far complete,
    for the loops that wake on one. It checks the sync, the type and the CRC, as the
    decoder does: a wake-up on a frame the decoder then drops would run a cycle
    with no new frame in it, early in its slot (with 1 % of the bytes corrupted, a
    quarter of the frames). What a good frame is worth is still the decoder's call.
    ``newest_seq`` is the sequence number of the newest frame counted: the locked
    loop runs a cycle on the frame its slot is for, not on an old one that came late."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.newest_seq: int | None = None

    def feed(self, data: bytes) -> int:
        buf = self._buf
        buf += data
        found, i = 0, buf.find(SYNC)
        while i >= 0 and i + HEADER_LEN <= len(buf):
            size = _ORIENTATION_SIZES.get(buf[i + 2])
            if size is None:  # another frame type, or noise: look further
                i = buf.find(SYNC, i + 1)
            elif i + size > len(buf):
                break  # a frame begun, not yet complete
            elif not _intact(buf, i, i + size):
                i = buf.find(SYNC, i + 1)  # corrupt: resynchronise, as the decoder does
            else:
                found += 1
                self.newest_seq = buf[i + 3]
                i = buf.find(SYNC, i + size)
        # Keep what may still become a frame: from its start, or a last byte that may
        # be the first half of a sync.
        del buf[: (len(buf) - 1 if i < 0 else i)]
        return found
