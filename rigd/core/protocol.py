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


BODY_LEN: Final[dict[int, int]] = {
    FrameType.ORIENT8: 4 + 9,
    FrameType.ORIENT16: 4 + 18,
    FrameType.STATUS: 1 + 2,
    FrameType.COMMAND: 2 + 1,
}
MCU_TO_PC: Final = frozenset({FrameType.ORIENT8, FrameType.ORIENT16, FrameType.STATUS})
PC_TO_MCU: Final = frozenset({FrameType.COMMAND})

ORIENT8_SCALE: Final = 127.0
ORIENT16_SCALE: Final = 16384.0
THROTTLE_FULL: Final = 10000

STATUS_ARMED: Final = 0x01
STATUS_WATCHDOG: Final = 0x02
STATUS_SENSOR_FAULT: Final = 0x04
STATUS_OVERRUN: Final = 0x08  # optional: the device's loop missed a deadline
COMMAND_ARM: Final = 0x01

_ORIENT8 = struct.Struct("<I9b")
_ORIENT16 = struct.Struct("<I9h")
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
    """An orientation frame: MCU time and the raw matrix elements, row-major."""

    seq: int
    t_us: int
    raw: tuple[int, ...]
    frame_type: FrameType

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


def encode_orientation(seq: int, t_us: int, raw: Iterable[int], frame_type: FrameType) -> bytes:
    packer = _ORIENT8 if frame_type is FrameType.ORIENT8 else _ORIENT16
    return _pack(frame_type, seq, packer.pack(t_us & 0xFFFFFFFF, *raw))


def _parse(frame_type: int, seq: int, body: bytes) -> Frame:
    if frame_type == FrameType.ORIENT8:
        t_us, *raw8 = _ORIENT8.unpack(body)
        return Orientation(seq, t_us, tuple(raw8), FrameType.ORIENT8)
    if frame_type == FrameType.ORIENT16:
        t_us, *raw16 = _ORIENT16.unpack(body)
        return Orientation(seq, t_us, tuple(raw16), FrameType.ORIENT16)
    if frame_type == FrameType.STATUS:
        flags, applied = _STATUS.unpack(body)
        return Status(seq, flags, applied)
    throttle, cflags = _COMMAND.unpack(body)
    return Command(seq, throttle, bool(cflags & COMMAND_ARM))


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
_ORIENTATION_SIZES: Final = {int(t): frame_size(t) for t in (FrameType.ORIENT8, FrameType.ORIENT16)}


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
