"""The device check's side of the cable: a port, a COMMAND every 5 ms, and every
frame that comes back stamped with the host's time. The only I/O of the check."""

from __future__ import annotations

import os
import select
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from rigd.core.protocol import Decoder, Orientation, Status, encode_command

COMMAND_PERIOD_S = 0.005  # rigd's own pace at 200 Hz
MAX_THROTTLE = 500  # the check never asks for more than 5 %


@dataclass
class Recording:
    """What the device sent and what was sent to it, on the host's clock (s)."""

    frames: list[tuple[float, Orientation]] = field(default_factory=list)
    status: list[tuple[float, Status]] = field(default_factory=list)
    sent: list[tuple[float, int, bool]] = field(default_factory=list)  # (t, throttle, arm)
    marks: dict[str, float] = field(default_factory=dict)  # phase → its start
    # for each STATUS, how many frames came before it on the wire: frames[k:] are
    # the ones the device sent after it (frames read together share a stamp)
    status_frames_before: list[int] = field(default_factory=list)

    def status_since(self, t_s: float) -> list[tuple[float, Status]]:
        return [(t, s) for t, s in self.status if t >= t_s]


class Session:
    """A serial port opened raw (pyserial: a tty or a real USB-CDC device)."""

    def __init__(self, port: str, clock: Callable[[], float] = time.monotonic) -> None:
        import serial  # pyserial; here so that importing the check opens nothing

        self._serial = serial.Serial(port, 115200, timeout=0)
        # what the device sent before we listened is not ours to judge (a full
        # buffer of old frames, then a gap where it could not write)
        self._serial.reset_input_buffer()
        self._fd = self._serial.fileno()
        self.clock = clock
        self.decoder = Decoder()
        self.rec = Recording()
        self._seq = 0

    def close(self) -> None:
        self._serial.close()

    def mark(self, phase: str) -> float:
        t = self.clock()
        self.rec.marks[phase] = t
        return t

    def run(
        self,
        seconds: float,
        throttle: int = 0,
        arm: bool = False,
        send: bool = True,
        until: Callable[[Status], bool] | None = None,
    ) -> bool:
        """Send a COMMAND every 5 ms (unless ``send`` is false) for ``seconds``,
        reading all the while; stop early at the first STATUS that ``until``
        accepts. Whether it did."""
        if throttle > MAX_THROTTLE:
            raise ValueError(f"the device check never commands over {MAX_THROTTLE / 100:.0f} %")
        end = self.clock() + seconds
        next_cmd = self.clock()
        while (now := self.clock()) < end:
            if send and now >= next_cmd:
                self._serial.write(encode_command(self._seq & 0xFF, throttle, arm))
                self._seq += 1
                self.rec.sent.append((now, throttle, arm))
                next_cmd += COMMAND_PERIOD_S
            wait = max(0.0, min(end, next_cmd if send else end) - self.clock())
            ready, _, _ = select.select([self._fd], [], [], wait)
            if ready and self._read(until):
                return True
        return False

    def _read(self, until: Callable[[Status], bool] | None) -> bool:
        try:
            data = os.read(self._fd, 4096)
        except BlockingIOError:
            return False
        # Stamped after the read, never before: a stamp taken as select returned
        # could precede bytes that came in before the read, and the drift is read
        # off the earliest arrivals. Frames read together share this time (about 1
        # in 100 beside two busy processes): the earlier read late, which a floor
        # of the delay passes over.
        now, hit = self.clock(), False
        for frame in self.decoder.feed(data):
            if isinstance(frame, Orientation):
                self.rec.frames.append((now, frame))
            elif isinstance(frame, Status):
                self.rec.status.append((now, frame))
                self.rec.status_frames_before.append(len(self.rec.frames))
                hit = hit or (until is not None and until(frame))
        return hit
