"""The reference firmware's protocol (firmware/rigfw/proto.py), under CPython,
against docs/protocol.md itself: its worked examples are read out of the
document, so the firmware and the document cannot drift apart silently."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st
from protocol_doc import doc_example

from rigfw import proto

IDENTITY = [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0]


def encoder_at_seq(seq: int):  # type: ignore[no-untyped-def]
    enc = proto.Encoder()
    for t in (proto.ORIENT8, proto.ORIENT16, proto.STATUS, proto.ORIENT8_RATE, proto.ORIENT16_RATE):
        enc._seq[t] = seq
    return enc


def test_crc_check_value() -> None:
    assert proto.crc16(b"123456789") == 0x29B1


@pytest.mark.parametrize(
    ("caption", "frame"),
    [
        ("ORIENT8, seq 7", lambda: encoder_at_seq(7).orientation(proto.ORIENT8, 10**6, IDENTITY)),
        ("ORIENT16, seq 7", lambda: encoder_at_seq(7).orientation(proto.ORIENT16, 10**6, IDENTITY)),
        ("STATUS, seq 3", lambda: encoder_at_seq(3).status(proto.FLAG_ARMED, 1234)),
        (
            "ORIENT8 with rate, seq 7",
            lambda: encoder_at_seq(7).orientation(proto.ORIENT8, 10**6, IDENTITY, (0.0, 0.0, 0.5)),
        ),
    ],
)
def test_the_documents_worked_examples_are_what_the_firmware_sends(caption, frame) -> None:  # type: ignore[no-untyped-def]
    assert bytes(frame()) == doc_example(caption)


def test_the_documents_command_example_parses() -> None:
    parser = proto.CommandParser()
    assert parser.feed(doc_example("COMMAND, seq 9")) == [(2500, proto.CMD_ARM)]
    assert parser.frames == 1 and parser.crc_errors == 0


def test_sequence_counters_wrap_per_type() -> None:
    enc = proto.Encoder()
    seqs = [enc.status(0, 0)[3] for _ in range(258)]
    assert seqs[:3] == [0, 1, 2] and seqs[255:] == [255, 0, 1]
    assert enc.orientation(proto.ORIENT8, 0, IDENTITY)[3] == 0  # its own counter


def test_matrix_elements_are_rounded_and_clamped() -> None:
    frame = proto.Encoder().orientation(proto.ORIENT8, 2**32 + 5, [1.2, -1.2, 0.5] + [0.0] * 6)
    assert frame[4:8] == (5).to_bytes(4, "little")  # t_us wraps at 2³²
    assert list(frame[8:11]) == [127, 256 - 127, 64]


def command(throttle: int, flags: int, seq: int = 0) -> bytes:
    body = bytes([0x81, seq]) + throttle.to_bytes(2, "little") + bytes([flags])
    return b"\xa5\x5a" + body + proto.crc16(body).to_bytes(2, "little")


def test_bad_bytes_are_counted_and_skipped() -> None:
    parser = proto.CommandParser()
    good = command(100, 1, seq=0)
    bad_crc = bytearray(command(200, 1, seq=1))
    bad_crc[5] ^= 0x10
    status = b"\xa5\x5a\x03\x03\x01\xd2\x04\xf3\x60"  # a valid frame, but not for the device
    stream = b"\x00\x11" + good + bytes(bad_crc) + status + command(300, 0, seq=3)
    assert parser.feed(stream) == [(100, 1), (300, 0)]
    assert parser.crc_errors == 1 and parser.unknown_type == 1
    assert parser.skipped_bytes > 0 and parser.seq_gaps == 2


@given(st.lists(st.integers(1, 12), min_size=1, max_size=40), st.binary(max_size=30))
def test_any_chunking_gives_the_same_commands(cuts: list[int], noise: bytes) -> None:
    stream = noise + b"".join(command(k * 7, k & 1, seq=k) for k in range(10))
    whole = proto.CommandParser().feed(stream)
    parser, got, at = proto.CommandParser(), [], 0
    for n in cuts * 20:
        got += parser.feed(stream[at : at + n])
        at += n
    got += parser.feed(stream[at:])
    assert got == whole
    assert whole[-9:] == [(k * 7, k & 1) for k in range(1, 10)]
