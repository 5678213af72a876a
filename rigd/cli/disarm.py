"""``rigd disarm``: send disarm commands to the port, then exit (systemd's ExecStopPost).

Belt and braces after the daemon has stopped, however it stopped: a few command
frames with throttle 0 and ARM clear. The MCU's own watchdog remains the real
guarantee: this cannot help when the port is gone, and then it says so.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import serial

from rigd.config import SIM_PORT, load
from rigd.core.protocol import encode_command
from rigd.core.runner import EXIT_USAGE
from rigd.errors import ConfigError


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rigd disarm", description=__doc__)
    p.add_argument("--config", help="rig.toml, for serial.port")
    p.add_argument("--port", help="overrides serial.port")
    p.add_argument("--count", type=int, default=5, help="frames to send (default 5)")
    return p


def main(argv: Sequence[str]) -> int:
    args = build_parser().parse_args(list(argv))
    port = args.port
    if port is None:
        if not args.config:
            print("rigd disarm: pass --config or --port", file=sys.stderr)
            return EXIT_USAGE
        try:
            cfg = load(args.config)
        except ConfigError as exc:
            print(f"rigd disarm: config error: {exc}", file=sys.stderr)
            return EXIT_USAGE
        port = cfg.serial.port
    if port == SIM_PORT:
        print("rigd disarm: the built-in simulated rig ends with the daemon: nothing to do")
        return 0
    count = max(1, min(100, args.count))
    try:
        with serial.Serial(port, 115200, timeout=0, write_timeout=1.0) as ser:
            for seq in range(count):
                ser.write(encode_command(seq, 0, False))
            ser.flush()
    except (serial.SerialException, OSError, ValueError) as exc:
        print(f"rigd disarm: {port}: {exc}", file=sys.stderr)
        return 1
    print(f"rigd disarm: sent {count} disarm frames to {port}")
    return 0
