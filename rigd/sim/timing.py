"""When a simulated device samples, and when its bytes arrive: the timing a real
stand has and a perfect clock does not ([sim.timing]). Pure: times in, times out,
the draws from the caller's generator.

- :class:`SoftLoop`: an MCU loop timed in software samples late by a few hundred
  µs, by |N(0, σ)|, and now and then stops for a pause the way MicroPython's
  garbage collector stops it (exponential intervals); the frames due in a pause
  are sampled when it ends, one loop's work apart. The timestamp is the sample's.
- :class:`UsbDelivery`: USB-CDC at full speed. Bytes cross the cable in the 1 ms
  frames the host controller schedules (its start-of-frame phase is the run's
  own), then wait for the host's driver and scheduler (log-normal around its
  median). Bytes stay in order.
"""

from __future__ import annotations

import math

import numpy as np

from rigd.config import SimConfig, TimingConfig

USB_FRAME_NS = 1_000_000  # full speed: a start of frame every 1 ms
LOOP_WORK_NS = 150_000  # one iteration's work (read, fuse, send) after a pause
NEVER_NS = 1 << 62


class SoftLoop:
    def __init__(self, cfg: TimingConfig, rng: np.random.Generator) -> None:
        self.cfg, self.rng = cfg, rng
        self._sigma_ns = cfg.sample_jitter_us * 1e3
        self._pause_ns = round(cfg.pause_ms * 1e6)
        self.pause_start_ns = self._draw_pause(0)
        self._last_ns = -1
        self.pauses = 0

    @property
    def ideal(self) -> bool:
        return self._sigma_ns == 0.0 and self._pause_ns == 0

    def _draw_pause(self, after_ns: int) -> int:
        if self._pause_ns == 0 or self.cfg.pause_every_s <= 0.0:
            return NEVER_NS
        return after_ns + round(self.rng.exponential(self.cfg.pause_every_s) * 1e9)

    def sample_ns(self, due_ns: int) -> int:
        """When (device time) the frame due at ``due_ns`` is sampled."""
        if self.ideal:
            return due_ns
        t = due_ns + round(
            abs(float(self.rng.normal(scale=self._sigma_ns))) if self._sigma_ns else 0
        )
        while t >= self.pause_start_ns:
            end = self.pause_start_ns + self._pause_ns
            if t < end:  # inside the pause: sampled when it ends
                t = end
                self.pauses += 1
            self.pause_start_ns = self._draw_pause(end)
        t = max(t, self._last_ns + LOOP_WORK_NS) if self._last_ns >= 0 else t
        self._last_ns = t
        return t


class UsbDelivery:
    """One direction of a USB-CDC link: when bytes written at a time arrive."""

    def __init__(self, cfg: TimingConfig, rng: np.random.Generator) -> None:
        self.rng = rng
        self.usb = cfg.transport == "usb"
        self.phase_ns = int(rng.integers(USB_FRAME_NS)) if self.usb else 0
        self._median_ns = cfg.host_latency_us * 1e3
        self._spread = cfg.host_latency_spread
        self._last_ns = 0

    def arrival_ns(self, sent_ns: int) -> int:
        """The arrival of bytes sent at ``sent_ns`` (the same time without USB)."""
        if not self.usb:
            return sent_ns
        frames = -((self.phase_ns - sent_ns) // USB_FRAME_NS)  # ceil: the next start of frame
        crossed = self.phase_ns + frames * USB_FRAME_NS
        latency = self._median_ns * math.exp(self._spread * float(self.rng.standard_normal()))
        t = max(self._last_ns, crossed + round(latency))
        self._last_ns = t
        return t


def usb_pair(cfg: SimConfig) -> tuple[UsbDelivery, UsbDelivery] | None:
    """(device → host, host → device) for a ``transport = "usb"`` device, else None;
    their draws are their own (the device's stay as they were)."""
    if cfg.timing.transport != "usb":
        return None
    up, down = (np.random.default_rng(cfg.seed + k) for k in (0x05B1, 0x05B2))
    return UsbDelivery(cfg.timing, up), UsbDelivery(cfg.timing, down)
