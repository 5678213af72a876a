"""The delay-locked loop on the frames (rigd/core/framelock.py) and the frame
spotter the frame-waking loops use: pure, so driven here frame by frame."""

from __future__ import annotations

import numpy as np
import pytest

from rigd.core.framelock import LOCK_AFTER, FrameLock
from rigd.core.protocol import FrameSpotter, FrameType, encode_orientation, encode_status

PERIOD_NS = 5_000_000


def device_frames(
    n: int, ppm: float, jitter_ns: float, seed: int = 1, drop_every: int = 0
) -> list[tuple[int, int]]:
    """(arrival on the host, MCU µs) of a device whose clock runs ``ppm`` fast, the
    arrivals jittered (late only, as a transfer is), every ``drop_every``-th lost."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(1, n + 1):
        if drop_every and k % drop_every == 0:
            continue
        host = k * PERIOD_NS / (1 + ppm * 1e-6) + abs(rng.normal(0, jitter_ns)) + 1e9
        out.append((round(host), k * PERIOD_NS // 1000))
    return out


@pytest.mark.parametrize("ppm", [-200.0, 0.0, 200.0, 1000.0])
def test_the_lock_finds_the_device_s_clock_and_predicts_its_frames(ppm: float) -> None:
    """A device 200 ppm fast (or slow, or 1000 ppm fast), arrivals jittered by
    100 µs: after 10 s the period is the device's within 5 ppm, and the next
    frame's expected arrival is within the jitter of where it comes."""
    lock = FrameLock(PERIOD_NS)
    frames = device_frames(2001, ppm, 100_000)
    for arrival, t_us in frames[:-1]:
        lock.feed(arrival, t_us)
    view = lock.view()
    assert view.locked
    assert view.ppm == pytest.approx(ppm, abs=5.0)
    true_next = 2001 * PERIOD_NS / (1 + ppm * 1e-6) + 1e9
    assert abs(view.next_ns - true_next) < 200_000, view.next_ns - true_next
    # the margin covers the late side of the arrivals (their 99th percentile)
    assert 200_000 <= view.margin_ns <= 400_000, view.margin_ns


def test_lost_frames_are_coasted_not_taken_for_late_ones() -> None:
    """One frame in ten lost: the MCU's time says how many periods passed, the lock
    holds and counts them."""
    lock = FrameLock(PERIOD_NS)
    for arrival, t_us in device_frames(2000, 200.0, 50_000, drop_every=10):
        lock.feed(arrival, t_us)
    view = lock.view()
    assert view.locked and view.coasted == 199
    assert view.ppm == pytest.approx(200.0, abs=5.0)


def soft_device_frames(n: int, seed: int = 1) -> list[tuple[int, int, int]]:
    """(arrival, MCU µs, seq) of a soft-timed 200 Hz device (rigd.sim.timing): sampled
    late by |N(0, 0.8 ms)|, a collector's 5 ms pause every 2 s (the frames due in it
    sampled when it ends), over USB-CDC, its clock +200 ppm. Its timestamps are the
    samples', so a late frame then an on-time one are under a period apart."""
    from rigd.config import TimingConfig
    from rigd.sim.timing import SoftLoop, UsbDelivery

    cfg = TimingConfig(sample_jitter_us=800.0, pause_every_s=2.0, pause_ms=5.0, transport="usb")
    soft = SoftLoop(cfg, np.random.default_rng(seed))
    usb = UsbDelivery(cfg, np.random.default_rng(seed + 1))
    out = []
    for k in range(n):
        sampled_ns = soft.sample_ns(k * PERIOD_NS)
        arrival = usb.arrival_ns(round(sampled_ns / (1 + 200e-6)))
        out.append((arrival, sampled_ns // 1000 % (1 << 32), k % 256))
    return out


def test_a_soft_timed_device_stays_locked_through_its_pauses() -> None:
    """Five minutes of the soft-timed device: counted by the frames' sequence numbers
    and a schedule that its late timestamps do not drag, the lock never restarts
    once locked, coasts over nothing, and reads the clock's +200 ppm. (Counted from
    each frame's timestamp, a late frame and the on-time one after it looked like a
    repeat: 213 restarts in 10 minutes, locked 90 % of the time.)"""
    lock = FrameLock(PERIOD_NS)
    frames = soft_device_frames(60_000)
    unlocked_after_lock = 0
    for k, (arrival, t_us, seq) in enumerate(frames):
        lock.feed(arrival, t_us, seq)
        unlocked_after_lock += k > 2 * LOCK_AFTER and not lock.locked
    view = lock.view()
    assert unlocked_after_lock == 0 and view.locked and view.coasted == 0
    assert view.ppm == pytest.approx(200.0, abs=20.0)


def test_a_repeated_or_foreign_sequence_restarts_the_lock() -> None:
    """A frame with the last one's sequence number (a repeat), or one whose MCU time
    is far from the schedule its sequence says (a rebooted device), is no frame of
    the locked run: the lock starts again."""
    frames = device_frames(200, 0.0, 50_000)
    for bad in ("repeat", "reboot"):
        lock = FrameLock(PERIOD_NS)
        for k, (arrival, t_us) in enumerate(frames[:-1]):
            lock.feed(arrival, t_us, k % 256)
        assert lock.locked
        arrival, t_us = frames[-1]
        seq = (len(frames) - 2) % 256 if bad == "repeat" else (len(frames) - 1) % 256
        lock.feed(arrival, t_us + (0 if bad == "repeat" else 7_000_000), seq)
        assert not lock.locked, bad


def test_a_stall_does_not_move_the_lock_and_a_long_one_unlocks_it() -> None:
    """Five frames 30 ms late (the host stalled, then read them in a burst) leave the
    prediction where it was; frames that stop for ten periods unlock it; it locks
    again on their return, after LOCK_AFTER frames."""
    lock = FrameLock(PERIOD_NS)
    frames = device_frames(1500, 200.0, 20_000)
    for arrival, t_us in frames[:1000]:
        lock.feed(arrival, t_us)
    before = lock.view()
    for arrival, t_us in frames[1000:1005]:
        lock.feed(arrival + 30_000_000 - (arrival - frames[1000][0]), t_us)
    after = lock.view()
    assert after.locked and after.period_ns == before.period_ns
    lock.expire(frames[1005][0] + 20 * PERIOD_NS)
    assert not lock.view().locked
    for arrival, t_us in frames[1010 : 1010 + LOCK_AFTER + 1]:
        lock.feed(arrival, t_us)
    assert lock.view().locked


def test_the_spotter_counts_complete_orientation_frames_of_either_type() -> None:
    """Frames split anywhere across chunks, either type, a STATUS frame and noise
    between them: each orientation frame is counted once, when its last byte is in."""
    o8 = encode_orientation(1, 5000, [127, 0, 0, 0, 127, 0, 0, 0, 127], FrameType.ORIENT8)
    o16 = encode_orientation(2, 10000, [16384, 0, 0, 0, 16384, 0, 0, 0, 16384], FrameType.ORIENT16)
    stream = b"\x00\xa5" + o8 + encode_status(3, 1, 0) + b"\xa5\x5a\x7f" + o16 + o8
    for cut in range(1, len(stream)):
        spotter = FrameSpotter()
        first, second = spotter.feed(stream[:cut]), spotter.feed(stream[cut:])
        assert first + second == 3, cut
    spotter = FrameSpotter()
    assert spotter.feed(o16[:-1]) == 0 and spotter.feed(o16[-1:]) == 1


def test_the_spotter_does_not_count_a_corrupted_frame() -> None:
    """A frame with one byte flipped is not counted (the decoder drops it, and a
    wake-up on it would run a cycle with nothing new), the good frame after it is,
    and so is a good frame that begins inside the corrupted one's bytes."""
    o8 = encode_orientation(1, 5000, [127, 0, 0, 0, 127, 0, 0, 0, 127], FrameType.ORIENT8)
    bad = bytearray(o8)
    bad[7] ^= 0x10
    assert FrameSpotter().feed(bytes(bad) + o8) == 1
    truncated = o8[:-4]  # a frame cut short: the next one's bytes complete "its" length
    assert FrameSpotter().feed(truncated + o8) == 1
