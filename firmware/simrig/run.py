# The reference firmware on the simulated board, in real time, its link on
# standard input and output (as USB-CDC is on the Pico):
#   RIGFW_BOARD='{"j_kgm2": …, "frame_type": "orient16"}' micropython -m simrig.run
# (the board's parameters in the environment: the unix port dies at start on an
# argument of 256 bytes or more; an argument is still read, for short ones)
# `rigd sim --firmware` starts this and relays its bytes to a pty. Starts and
# stops of the motor go to standard error, one line each:
#   MOTOR {"t_s": 1.705, "on": true, "quiet_ms": 2.1}
# (quiet_ms: how long no byte had come from the host by then).

import json
import os
import select
import sys

from rigfw.app import Firmware
from rigfw.proto import ORIENT8, ORIENT16
from simrig.beam import Beam
from simrig.hal import MICROPYTHON, BoardClock, SimHal, firmware_settings


class StdioLink:
    """Standard input and output as the link, never blocking on input: a read
    of n bytes waits for all n in MicroPython, so one byte per readiness."""

    def __init__(self):
        self._in = sys.stdin.buffer
        self._out = sys.stdout.buffer
        self._poll = select.poll()
        self._poll.register(sys.stdin, select.POLLIN)
        self.closed = False
        if not MICROPYTHON:
            self._fd = sys.stdin.fileno()
            os.set_blocking(self._fd, False)
            self._read = os.read

    def read(self):
        if MICROPYTHON:
            return self._read_micropython()
        try:
            data = self._read(self._fd, 4096)
        except BlockingIOError:
            return None
        if not data:
            self.closed = True  # the host end closed
        return data or None

    def _read_micropython(self):
        got = bytearray()
        while len(got) < 256:
            ready = self._poll.poll(0)
            if not ready:
                break
            if not ready[0][1] & select.POLLIN:  # a hang-up without data
                self.closed = True
                break
            b = self._in.read(1)
            if not b:
                self.closed = True
                break
            got.append(b[0])
        return bytes(got) if got else None

    def write(self, buf):
        self._out.write(buf)
        if not MICROPYTHON:
            self._out.flush()


def motor_event(t_s, on, quiet_s):
    line = {"t_s": round(t_s, 6), "on": on, "quiet_ms": round(quiet_s * 1e3, 3)}
    sys.stderr.write("MOTOR " + json.dumps(line) + "\n")


def main(argv):
    text = argv[1] if len(argv) > 1 else os.getenv("RIGFW_BOARD")
    params = json.loads(text) if text else {}
    frame_type = ORIENT8 if params.get("frame_type") == "orient8" else ORIENT16
    link = StdioLink()
    beam = Beam(params)
    hal = SimHal(beam, BoardClock(), link, motor_event)
    fw = Firmware(
        hal,
        frame_type=frame_type,
        rate_hz=params.get("rate_hz", 200),
        **firmware_settings(params, beam),
    )
    fw.run(lambda: link.closed)
    sys.stderr.write("FIRMWARE " + json.dumps(fw.stats()) + "\n")


main(sys.argv)
