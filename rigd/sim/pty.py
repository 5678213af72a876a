"""The simulated rig on a real pseudo-terminal, in real time.

The device speaks the exact wire bytes on the pty's master side; the daemon
opens the slave side like any USB-CDC port. The simulator detects its own
pauses (the whole virtual machine stalling) and takes them out of the device's
time, so its watchdog does not trip and its beam does not jump; a stall of the
host alone still trips the watchdog. With the device's ``[sim.timing]
transport = "usb"`` its bytes cross as USB-CDC carries them (rigd.sim.timing):
held back to their arrival, both ways.
"""

from __future__ import annotations

import os
import select
import tty
from collections import deque
from collections.abc import Callable

from rigd.core.clock import Clock
from rigd.runtime.hostclock import MonotonicClock
from rigd.sim.device import SimDevice
from rigd.sim.timing import usb_pair

PAUSE_NS = 20_000_000  # a wake-up this much later than asked is our own stall
MAX_WAIT_NS = 5_000_000


class PtyRig:
    def __init__(self, device: SimDevice, clock: Clock | None = None) -> None:
        self.device = device
        self.clock = clock or MonotonicClock()
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no line discipline: bytes are bytes
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self._slave)
        self.write_drops = 0
        self.paused_ns = 0  # the simulator's own stalls, taken out of the device's time
        self.closed = False
        self._usb = usb_pair(device.cfg)
        self._to_host: deque[tuple[int, bytes]] = deque()  # (arrival, bytes) on the way
        self._to_device: deque[tuple[int, bytes]] = deque()

    def _write(self, frames: list[tuple[int, bytes]], now_ns: int) -> None:
        if self._usb is not None:
            up = self._usb[0]
            self._to_host.extend((up.arrival_ns(t), frame) for t, frame in frames)
            frames = []
            while self._to_host and self._to_host[0][0] <= now_ns:
                frames.append(self._to_host.popleft())
        for _, frame in frames:
            try:
                os.write(self.master, frame)
            except BlockingIOError:
                self.write_drops += 1  # nobody is reading: the frame is lost, as on USB

    def _deliver(self, now_ns: int) -> None:
        """The host's bytes whose USB transfer has reached the device by now."""
        while self._to_device and self._to_device[0][0] <= now_ns:
            t, data = self._to_device.popleft()
            self.device.receive(data, t)

    def _next_arrival_ns(self) -> int | None:
        heads = [q[0][0] for q in (self._to_host, self._to_device) if q]
        return min(heads) if heads else None

    def _read(self, now_ns: int) -> None:
        while True:
            try:
                data = os.read(self.master, 4096)
            except (BlockingIOError, OSError):
                return
            if not data:
                return
            if self._usb is None:
                self.device.receive(data, now_ns)
            else:
                self._to_device.append((self._usb[1].arrival_ns(now_ns), data))

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            os.close(self.master)
            os.close(self._slave)

    def serve(
        self,
        should_stop: Callable[[], bool],
        lifeline_fd: int | None = None,
        after_advance: Callable[[], None] | None = None,
    ) -> None:
        """Play the device until ``should_stop()``, the lifeline closes or the device unplugs.

        The device runs on its own time: host time less the simulator's own pauses.
        A pause of the simulator is the virtual machine stopping, not an event of the
        simulated world, so neither the beam nor the MCU's watchdog lives through it.
        """
        dev, clock = self.device, self.clock
        last, asked = clock.now_ns(), 0
        watch = [self.master] + ([lifeline_fd] if lifeline_fd is not None else [])
        while not should_stop():
            now = clock.now_ns()
            overslept = now - last - asked
            if overslept > PAUSE_NS:
                self.paused_ns += overslept
            t_dev = now - self.paused_ns
            self._deliver(t_dev)
            self._write(dev.advance(t_dev), t_dev)
            if after_advance is not None:
                after_advance()
            if dev.closed:
                break
            self._read(t_dev)
            last = now
            # Wake for every tick of the MCU's 1 kHz loop, not only when it next
            # sends, so that a frame leaves right after its own tick. Asleep until
            # the next frame, it left 0.1-0.5 ms after its t_us beside busy
            # processes, the later the longer it had slept (cold caches): a delay
            # set by where the host's last COMMAND fell, not by the device.
            wake = dev.next_tick_ns() + 1
            arrival = self._next_arrival_ns()
            if arrival is not None:
                wake = min(wake, arrival)
            asked = max(0, min(MAX_WAIT_NS, wake - t_dev))
            ready, _, _ = select.select(watch, [], [], asked / 1e9)
            if lifeline_fd is not None and lifeline_fd in ready and not os.read(lifeline_fd, 64):
                self._drain(t_dev)
                break
        self.close()

    def _drain(self, now_ns: int) -> None:
        """The host's bytes already written, and those still in the USB transfer,
        reach the device before it reports: whoever closed the lifeline did so after
        writing them, and one select can see both ready at once."""
        self._read(now_ns)
        while self._to_device:
            t, data = self._to_device.popleft()
            self.device.receive(data, max(t, now_ns))
