"""The reference firmware (firmware/, the packages ``rigfw`` and ``simrig``) on
its simulated board, in a MicroPython unix-port process, its USB-CDC bytes
relayed to a pty: ``rigd sim --firmware``.

rigd never imports the firmware: it runs it, as a board would, in another
interpreter, and only moves bytes. The firmware prints the starts and stops of
its modelled motor on standard error (``MOTOR {"t_s": …, "on": …}``) and its
counters at exit (``FIRMWARE {…}``); the relay passes both on.
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import shutil
import subprocess
import sys
import tty
from collections.abc import Callable
from importlib.util import find_spec
from pathlib import Path
from typing import Any

from rigd.config import SimConfig
from rigd.core.protocol import FrameType

EXTRA = "pip install 'rigd[firmware]'"
BOARD_ENV = "RIGFW_BOARD"  # the simulated board's parameters, JSON (firmware/simrig/run.py)


class FirmwareMissing(RuntimeError):
    """The interpreter or the firmware's files are not installed."""


def firmware_dir() -> Path:
    """Where ``rigfw`` and ``simrig`` are: firmware/ in a checkout, site-packages
    in an installed wheel."""
    spec = find_spec("rigfw")
    if spec is None or spec.origin is None:
        raise FirmwareMissing("the firmware's files (package rigfw) are not installed")
    return Path(spec.origin).parent.parent


def interpreter(name: str) -> str:
    """``micropython`` (the unix port, from the firmware extra), or ``python`` for
    this very interpreter (the firmware runs under CPython too); any other console
    script of the extra (``mpy-cross``) the same way: beside this interpreter,
    else on PATH."""
    if name == "python":
        return sys.executable
    here = Path(sys.executable).with_name(name)
    found = str(here) if here.exists() else shutil.which(name)
    if found is None:
        raise FirmwareMissing(f"no {name} interpreter: {EXTRA}")
    return found


def beam_params(cfg: SimConfig, frame_type: FrameType) -> dict[str, Any]:
    """[sim] as the firmware's simulated board takes it (plain numbers)."""
    p, imu = cfg.plant, cfg.imu
    return {
        "j_kgm2": p.j_kgm2,
        "mgl_nm": p.mass_kg * p.g_m_s2 * p.l_m_m,
        "thrust_nm": p.f_max_n * p.l_t_m,
        "k_v": p.k_v,
        "k_a": p.k_a,
        "motor_tau_s": p.motor_tau_s,
        "stop_deg": p.stop_deg,
        "heading_deg": cfg.heading_deg,
        # the sensor where [sim.imu] puts it, and the propeller's shaking; the
        # firmware's own ranges, filter and fusion are the firmware's
        "sensor_radius_m": imu.radius_m,
        "sensor_offset_deg": imu.offset_deg,
        "vibration_g": imu.vibration_g,
        "vibration_dps": imu.vibration_dps,
        "prop_hz": imu.prop_hz,
        "seed": cfg.mounting_seed if cfg.mounting_seed is not None else cfg.seed,
        "rate_hz": round(cfg.frame_rate_hz),
        "send_rate": cfg.send_rate,
        "frame_type": frame_type.config_name,
    }


class FirmwareRig:
    """The firmware process and a pty; :meth:`serve` relays until told to stop."""

    def __init__(self, params: dict[str, Any], interpreter_path: str) -> None:
        fw = str(firmware_dir())
        # the board's parameters in the environment, not in argv: the unix port
        # dies at start ("FATAL: uncaught NLR") on an argument of 256 bytes or more
        env = {**os.environ, "MICROPYPATH": fw, "PYTHONPATH": fw, BOARD_ENV: json.dumps(params)}
        self.proc = subprocess.Popen(
            [interpreter_path, "-m", "simrig.run"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            env=env,
            bufsize=0,
        )
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self._slave)
        self.write_drops = 0
        self._err = b""  # a line of the firmware's standard error, in part

    def serve(
        self,
        should_stop: Callable[[], bool],
        lifeline_fd: int | None,
        on_line: Callable[[str], None],
    ) -> int:
        """Move bytes pty → firmware and firmware → pty, hand each line of its
        standard error to ``on_line``; return its exit status."""
        assert self.proc.stdin and self.proc.stdout and self.proc.stderr
        fw_in, fw_out, fw_err = (
            self.proc.stdin,
            self.proc.stdout.fileno(),
            self.proc.stderr.fileno(),
        )
        watch = [self.master, fw_out, fw_err] + ([lifeline_fd] if lifeline_fd is not None else [])
        while not should_stop():
            ready, _, _ = select.select(watch, [], [], 0.05)
            if self.master in ready:
                # nothing to read yet, or no reader on the pty's other side yet
                with contextlib.suppress(BlockingIOError, OSError):
                    fw_in.write(os.read(self.master, 4096))
            if fw_out in ready:
                data = os.read(fw_out, 65536)
                if not data:
                    break  # the firmware ended
                try:
                    os.write(self.master, data)
                except BlockingIOError:
                    self.write_drops += 1  # nobody is reading: lost, as on USB
            if fw_err in ready:
                chunk = os.read(fw_err, 65536)
                self._lines(chunk, on_line)
                if not chunk:
                    watch.remove(fw_err)
            if lifeline_fd is not None and lifeline_fd in ready and not os.read(lifeline_fd, 64):
                break
        return self.close(on_line)

    def close(self, on_line: Callable[[str], None]) -> int:
        """End the firmware (its input closes, as a host unplugging) and pass on
        what it printed last."""
        assert self.proc.stdin and self.proc.stderr
        self.proc.stdin.close()
        self.proc.stdin = None  # communicate() must not flush what is closed
        try:
            _, err = self.proc.communicate(timeout=5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            _, err = self.proc.communicate()
        self._lines(err + b"\n", on_line)
        os.close(self.master)
        os.close(self._slave)
        return self.proc.returncode

    def _lines(self, chunk: bytes, on_line: Callable[[str], None]) -> None:
        *lines, self._err = (self._err + chunk).split(b"\n")
        for line in lines:
            if line:
                on_line(line.decode(errors="replace"))
