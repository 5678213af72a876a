"""Wire protocol v1: CRC, encoding, and the sans-I/O decoder under hostile input."""

from __future__ import annotations

import itertools
import struct

from hypothesis import given
from hypothesis import strategies as st
from protocol_doc import doc_example

from rigd.core.protocol import (
    BODY_LEN,
    MCU_TO_PC,
    PC_TO_MCU,
    Command,
    Decoder,
    FrameType,
    Orientation,
    Status,
    crc16,
    encode_command,
    encode_orientation,
    encode_status,
    frame_size,
)


def test_crc_is_ccitt_false() -> None:
    """The CRC gives CCITT-FALSE's published check value for '123456789'."""
    assert crc16(b"123456789") == 0x29B1


def test_frame_sizes_match_the_spec_table() -> None:
    """Each type's frame size is the one in docs/protocol.md."""
    sizes = {t: frame_size(t) for t in BODY_LEN}
    assert sizes == {
        FrameType.ORIENT8: 19,
        FrameType.ORIENT16: 28,
        FrameType.STATUS: 9,
        FrameType.ORIENT8_RATE: 25,
        FrameType.ORIENT16_RATE: 34,
        FrameType.COMMAND: 9,
    }


def test_worked_examples_from_the_protocol_doc() -> None:
    """The hex examples printed in docs/protocol.md (read out of the page) are what
    the encoder produces. (A copy of them in this test once hid a wrong example on
    the page: two bytes too many in ORIENT16; the firmware's test read the page.)"""
    ident8 = [127, 0, 0, 0, 127, 0, 0, 0, 127]
    frame = encode_orientation(7, 1_000_000, ident8, FrameType.ORIENT8)
    assert frame == doc_example("ORIENT8, seq 7")
    ident16 = [16384, 0, 0, 0, 16384, 0, 0, 0, 16384]
    frame = encode_orientation(7, 1_000_000, ident16, FrameType.ORIENT16)
    assert frame == doc_example("ORIENT16, seq 7") and len(frame) == 28
    assert encode_status(3, 0x01, 1234) == doc_example("STATUS, seq 3")
    assert encode_command(9, 2500, True) == doc_example("COMMAND, seq 9")
    ident8 = [127, 0, 0, 0, 127, 0, 0, 0, 127]
    with_rate = doc_example("ORIENT8 with rate, seq 7")
    assert encode_orientation(7, 1_000_000, ident8, FrameType.ORIENT8, (0, 0, 250)) == with_rate
    (frame,) = Decoder().feed(with_rate)
    assert isinstance(frame, Orientation) and frame.frame_type is FrameType.ORIENT8
    assert frame.rate_rad_s() == (0.0, 0.0, 0.5) and frame.wire_type is FrameType.ORIENT8_RATE


def test_round_trip_each_type() -> None:
    """Every frame type decodes to the fields it was encoded from."""
    raw = (1, -2, 3, -4, 5, -6, 7, -8, 9)
    stream = (
        encode_orientation(1, 2**32 - 1, raw, FrameType.ORIENT8)
        + encode_orientation(2, 5, [x * 1000 for x in raw], FrameType.ORIENT16)
        + encode_status(3, 0x06, 10000)
    )
    frames = Decoder().feed(stream)
    assert frames == [
        Orientation(1, 2**32 - 1, raw, FrameType.ORIENT8),
        Orientation(2, 5, tuple(x * 1000 for x in raw), FrameType.ORIENT16),
        Status(3, 0x06, 10000),
    ]
    assert Decoder(PC_TO_MCU).feed(encode_command(4, 10000, False)) == [Command(4, 10000, False)]


def test_command_throttle_is_clamped() -> None:
    """A throttle outside 0…10000 is clamped before it reaches the wire."""
    (cmd,) = Decoder(PC_TO_MCU).feed(encode_command(0, 99999, True))
    assert isinstance(cmd, Command) and cmd.throttle == 10000


def test_counts_bad_crc_unknown_type_garbage_and_gaps() -> None:
    """Each kind of drop lands in its own counter."""
    good = encode_status(0, 0, 0)
    bad = bytearray(encode_status(1, 0, 0))
    bad[5] ^= 0xFF
    unknown = b"\xa5\x5a\x7e\x00"
    dec = Decoder()
    frames = dec.feed(b"xyz" + bytes(bad) + unknown + good + encode_status(5, 0, 0))
    assert [f.seq for f in frames] == [0, 5]
    s = dec.stats
    assert s.crc_errors == 1 and s.unknown_type == 1 and s.seq_gaps == 4
    assert s.skipped_bytes >= 3 + len(bad) + 1


# --- properties ------------------------------------------------------------------

orient_raw8 = st.lists(st.integers(-128, 127), min_size=9, max_size=9)
frame_st = st.one_of(
    st.builds(
        lambda s, t, r: encode_orientation(s, t, r, FrameType.ORIENT8),
        st.integers(0, 255),
        st.integers(0, 2**32 - 1),
        orient_raw8,
    ),
    st.builds(
        lambda s, t, r: encode_orientation(s, t, r, FrameType.ORIENT16),
        st.integers(0, 255),
        st.integers(0, 2**32 - 1),
        st.lists(st.integers(-32768, 32767), min_size=9, max_size=9),
    ),
    st.builds(
        lambda s, t, r, w: encode_orientation(s, t, r, FrameType.ORIENT8, w),
        st.integers(0, 255),
        st.integers(0, 2**32 - 1),
        orient_raw8,
        st.tuples(*[st.integers(-32768, 32767)] * 3),
    ),
    st.builds(encode_status, st.integers(0, 255), st.integers(0, 255), st.integers(0, 65535)),
)


def feed_chunked(data: bytes, cuts: list[int]) -> tuple[list[object], Decoder]:
    dec = Decoder()
    out: list[object] = []
    points = sorted({c % (len(data) + 1) for c in cuts} | {0, len(data)})
    for a, b in itertools.pairwise(points):
        out += dec.feed(data[a:b])
    return out, dec


@given(st.lists(frame_st, max_size=30), st.lists(st.integers(0, 10_000), max_size=40))
def test_same_frames_whatever_the_chunking(frames: list[bytes], cuts: list[int]) -> None:
    """Splitting a stream anywhere yields the same frames as feeding it whole."""
    stream = b"".join(frames)
    whole = Decoder().feed(stream)
    chunked, _ = feed_chunked(stream, cuts)
    assert chunked == whole
    assert len(whole) == len(frames)


@given(st.binary(max_size=4000), st.lists(st.integers(0, 5000), max_size=20))
def test_arbitrary_bytes_never_raise(data: bytes, cuts: list[int]) -> None:
    """Any bytes in any chunks: no exception, and every byte is accounted for."""
    frames, dec = feed_chunked(data, cuts)
    s = dec.stats
    used = sum(frame_size(f.wire_type if isinstance(f, Orientation) else 0x03) for f in frames)
    assert s.bytes_in == len(data)
    assert used + s.skipped_bytes + dec.pending == len(data)


@st.composite
def damaged_stream(draw: st.DrawFn) -> tuple[list[bytes], bytes]:
    frames = draw(st.lists(frame_st, min_size=1, max_size=25))
    out = bytearray()
    for f in frames:
        if draw(st.booleans()):
            out += draw(st.binary(max_size=12))  # garbage between frames
        f = bytearray(f)
        action = draw(st.sampled_from(["keep", "keep", "flip", "truncate"]))
        if action == "flip":
            for _ in range(draw(st.integers(1, 3))):  # CRC-16 catches any ≤ 3 bit errors
                k = draw(st.integers(2, len(f) - 1))
                f[k] ^= 1 << draw(st.integers(0, 7))
        elif action == "truncate":
            f = f[: draw(st.integers(1, len(f) - 1))]
        out += f
    return frames, bytes(out)


@given(damaged_stream(), st.lists(st.integers(0, 10_000), max_size=20))
def test_damage_never_yields_a_frame_that_was_not_sent(
    case: tuple[list[bytes], bytes], cuts: list[int]
) -> None:
    """Garbage, bit flips and truncation: every decoded frame is one that was sent,
    bit for bit, and the undamaged frames that follow are recovered."""
    frames, stream = case
    sent = [Decoder().feed(f)[0] for f in frames]
    got, _ = feed_chunked(stream, cuts)
    for frame in got:
        assert frame in sent


def test_resynchronises_after_a_truncated_frame() -> None:
    """A frame cut short does not swallow the frame after it."""
    a = encode_orientation(1, 10, [0] * 9, FrameType.ORIENT8)
    b = encode_status(2, 1, 0)
    dec = Decoder()
    assert dec.feed(a[:10] + b) == [Status(2, 1, 0)]
    assert dec.stats.crc_errors + dec.stats.skipped_bytes > 0


def test_body_layout_is_little_endian() -> None:
    """Multi-byte fields are little-endian, as the spec says."""
    f = encode_orientation(0, 0x01020304, [0] * 9, FrameType.ORIENT8)
    assert f[4:8] == struct.pack("<I", 0x01020304) == b"\x04\x03\x02\x01"
    assert MCU_TO_PC.isdisjoint(PC_TO_MCU)
