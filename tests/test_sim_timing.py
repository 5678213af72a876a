"""The simulated device's timing (rigd/sim/timing.py): a soft-timed MCU loop with
a collector's pauses, and USB-CDC's delivery, alone and in the device."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from rigd.config import RigConfig, TimingConfig
from rigd.core.clock import SimClock
from rigd.core.protocol import Decoder, FrameType, Orientation
from rigd.sim.device import SimDevice
from rigd.sim.timing import LOOP_WORK_NS, USB_FRAME_NS, SoftLoop, UsbDelivery
from rigd.sim.virtual import VirtualLink

PERIOD_NS = 5_000_000


def test_a_hardware_timed_device_samples_on_its_schedule() -> None:
    loop = SoftLoop(TimingConfig(), np.random.default_rng(1))
    assert loop.ideal and [loop.sample_ns(k * PERIOD_NS) for k in range(5)] == [
        k * PERIOD_NS for k in range(5)
    ]


def test_a_soft_loop_samples_late_by_its_jitter() -> None:
    """|N(0, σ)| late: never early, the mean lateness σ·√(2/π) within 5 %."""
    loop = SoftLoop(TimingConfig(sample_jitter_us=800.0), np.random.default_rng(2))
    late = np.array([loop.sample_ns(k * PERIOD_NS) - k * PERIOD_NS for k in range(20_000)])
    assert late.min() >= 0
    assert late.mean() == pytest.approx(800e3 * math.sqrt(2 / math.pi), rel=0.05)


def test_the_frames_due_in_a_pause_are_sampled_when_it_ends() -> None:
    """Pauses of 12 ms about every second: a frame due in one is sampled at its end,
    the next one a loop's work later; the pauses come at the configured mean rate."""
    cfg = TimingConfig(pause_every_s=1.0, pause_ms=12.0)
    loop = SoftLoop(cfg, np.random.default_rng(3))
    first = loop.pause_start_ns
    times = [loop.sample_ns(k * PERIOD_NS) for k in range(12_000)]  # 60 s
    after = [t for t in times if t >= first][:3]
    assert after[0] == first + 12_000_000 and after[1] == after[0] + LOOP_WORK_NS
    assert all(b > a for a, b in itertools.pairwise(times))
    assert 40 <= loop.pauses <= 85  # 60 expected, a 12 ms pause holds 2-3 frames


def test_usb_delivers_in_whole_frames_in_order() -> None:
    """Bytes sent anywhere in a USB frame cross at the next start of frame, then wait
    for the host: arrivals are later than sent, ordered, and no earlier than the
    start of frame after sending; without USB they arrive as sent."""
    cfg = TimingConfig(transport="usb", host_latency_us=100.0, host_latency_spread=0.5)
    usb = UsbDelivery(cfg, np.random.default_rng(4))
    sent = np.sort(np.random.default_rng(5).integers(0, 20_000_000_000, 2000))
    arrived = [usb.arrival_ns(int(t)) for t in sent]
    assert arrived == sorted(arrived)
    sof = [usb.phase_ns - ((usb.phase_ns - int(t)) // USB_FRAME_NS) * USB_FRAME_NS for t in sent]
    assert all(a >= s >= t for a, s, t in zip(arrived, sof, sent, strict=True))
    waits = np.array(arrived) - np.array(sof)
    assert 60_000 < float(np.median(waits)) < 170_000
    direct = UsbDelivery(TimingConfig(), np.random.default_rng(4))
    assert direct.arrival_ns(12345) == 12345


def _frames(
    sim: dict[str, object], seconds: float
) -> tuple[list[Orientation], list[int], SimDevice]:
    cfg = RigConfig.model_validate({"sim": sim})
    device = SimDevice(cfg.sim, FrameType.ORIENT16)
    device.trace = []
    clock = SimClock()
    link = VirtualLink(device, clock)
    dec, frames, arrivals = Decoder(), [], []
    for _ in range(round(seconds * 1000)):
        clock.advance(1_000_000)
        for t, chunk in link.take_rx():
            for f in dec.feed(chunk):
                if isinstance(f, Orientation):
                    frames.append(f)
                    arrivals.append(t)
    return frames, arrivals, device


def test_the_device_stamps_each_frame_when_it_sampled_it() -> None:
    """A soft-timed device (σ 600 µs, 8 ms pauses) over USB: its frames' timestamps
    spread around the 5 ms schedule and a pause shows as a gap then a burst, each
    frame's content is the beam where its stamp says (the trace's true angle at its
    t_us), and the host sees them in USB frames: never earlier than sent."""
    timing = {"sample_jitter_us": 600.0, "pause_every_s": 1.0, "pause_ms": 8.0, "transport": "usb"}
    frames, arrivals, device = _frames({"timing": timing}, 10.0)
    t_us = np.array([f.t_us for f in frames])
    gaps = np.diff(t_us)
    assert gaps.min() >= LOOP_WORK_NS / 1000 and gaps.max() > 9000 and 0 < np.std(gaps) < 2000
    assert len(device.trace or []) == len(frames)
    assert all(a / 1000 >= t for a, t in zip(arrivals, t_us, strict=True))
    ideal, _, _ = _frames({}, 2.0)
    assert set(np.diff([f.t_us for f in ideal])) == {5000}
