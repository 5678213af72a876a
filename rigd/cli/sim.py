"""``rigd sim``: the simulated rig on a pseudo-terminal; prints ``PORT <path>``."""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from types import FrameType as PyFrame
from typing import Any

from rigd.config import RigConfig, SimConfig, load
from rigd.core.protocol import FrameType
from rigd.core.runner import EXIT_USAGE
from rigd.errors import ConfigError
from rigd.sim import population
from rigd.sim.device import SimDevice
from rigd.sim.faults import FaultPlan
from rigd.sim.pty import PtyRig

_FAULT_FLAGS: dict[str, tuple[str, type, str]] = {
    "--tip-at": ("tip_at_s", float, "start tipping the stand over at SECONDS"),
    "--tip-rate": ("tip_rate_deg_s", float, "tip rate, deg/s (5 = slow lean)"),
    "--mount-tilt": ("mount_tilt_deg", float, "bearing axis tilted by DEG from the start"),
    "--freeze-at": ("freeze_at_s", float, "freeze the sensor at SECONDS"),
    "--stick-at": ("stick_at_s", float, "the sensor's readings stick at SECONDS (clock runs)"),
    "--stop-at": ("stop_at_s", float, "stop sending orientation frames at SECONDS"),
    "--close-at": ("close_at_s", float, "unplug the device (close the pty) at SECONDS"),
    "--sensor-fault-at": ("sensor_fault_at_s", float, "report a sensor fault from SECONDS"),
    "--invalid-at": ("invalid_at_s", float, "send non-rotation frames from SECONDS"),
    "--invalid-frames": ("invalid_frames", int, "how many non-rotation frames"),
    "--corrupt-rate": ("corrupt_rate", float, "probability that a byte is corrupted"),
    "--drop-rate": ("drop_rate", float, "probability that a frame is dropped"),
    "--push-at": ("push_at_s", float, "a hand pushes the beam up from SECONDS"),
    "--start-deg": ("start_deg", float, "the beam is let go from DEG at boot (a swinging start)"),
    "--shake-at": ("shake_at_s", float, "a hand shakes the stand about two axes from SECONDS"),
    "--shake-deg": ("shake_deg", float, "how far it shakes, deg"),
    "--push-rate": ("push_deg_s", float, "how fast the hand pushes, deg/s"),
    "--push-for": ("push_for_s", float, "the hand lets go after SECONDS (default: to the stop)"),
    "--rate-scale": ("rate_scale", float, "broken firmware: the rate sent times K (−1: sign)"),
}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rigd sim", description=__doc__)
    p.add_argument("--config", help="rig.toml whose [sim] and serial.frame_type to use")
    p.add_argument("--frame-type", choices=("orient8", "orient16"))
    p.add_argument("--lifeline", action="store_true", help="exit when stdin closes")
    p.add_argument(
        "--stand",
        metavar="random:SEED",
        help="a stand drawn from the population (docs/stands.md): its beam, propeller, "
        "motor, sensor and device timing replace [sim], its frame type serial.frame_type",
    )
    p.add_argument(
        "--print-stand",
        action="store_true",
        help="print the stand's [serial] and [sim] as rig.toml sections, and exit",
    )
    p.add_argument(
        "--clock-ppm",
        type=float,
        metavar="PPM",
        help="the MCU's clock runs PPM fast (negative: slow) against the host's (sim.clock_ppm)",
    )
    p.add_argument(
        "--send-rate",
        action="store_true",
        help="each orientation frame carries the gyro's rate (sim.send_rate)",
    )
    p.add_argument(
        "--firmware",
        nargs="?",
        const="micropython",
        choices=("micropython", "python"),
        help="run the reference firmware (firmware/) on a simulated board instead, in the "
        "MicroPython unix port (the default; extra 'firmware') or in this Python",
    )
    for flag, (_, typ, text) in _FAULT_FLAGS.items():
        p.add_argument(flag, type=typ, help=text)
    p.add_argument("--blocked", action="store_true", help="the beam cannot move")
    p.add_argument(
        "--no-watchdog",
        action="store_true",
        help="broken firmware: the device never cuts the motor by itself",
    )
    p.add_argument(
        "--arm-any-throttle",
        action="store_true",
        help="broken firmware: ARM is honoured at any throttle (no re-arm handshake)",
    )
    p.add_argument(
        "--sent-log",
        metavar="PATH",
        help="at exit, write every frame sent (before corruption) to PATH, one hex line each",
    )
    p.add_argument(
        "--trace",
        metavar="PATH",
        help="at exit, write the true beam angle at each orientation frame: t_us deg",
    )
    return p


def _stop_on_signals() -> Callable[[], bool]:
    stop = False

    def on_signal(signum: int, frame: PyFrame | None) -> None:
        nonlocal stop
        stop = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    return lambda: stop


def _serve_firmware(cfg: RigConfig, frame_type: FrameType, interp: str, lifeline: bool) -> int:
    """The reference firmware on its simulated board, relayed to a pty; its motor
    lines as they come (``MOTOR {…}``), its counters at exit (``DEVICE {…}``)."""
    from rigd.sim.firmware import FirmwareMissing, FirmwareRig, beam_params, interpreter

    try:
        rig = FirmwareRig(beam_params(cfg.sim, frame_type), interpreter(interp))
    except FirmwareMissing as exc:
        print(f"rigd sim: {exc}", file=sys.stderr)
        return EXIT_USAGE
    should_stop = _stop_on_signals()
    print(f"PORT {rig.path}", flush=True)

    def on_line(line: str) -> None:
        word, _, rest = line.partition(" ")
        with contextlib.suppress(OSError):
            if word == "MOTOR":
                print(line, flush=True)
            elif word == "FIRMWARE":
                print("DEVICE " + rest, flush=True)
            else:  # the firmware's own complaint (a traceback): for whoever started us
                print(f"rigd sim: firmware: {line}", file=sys.stderr, flush=True)

    code = rig.serve(should_stop, sys.stdin.fileno() if lifeline else None, on_line)
    return 0 if code == 0 else 1


def main(argv: Sequence[str]) -> int:
    args = build_parser().parse_args(list(argv))
    try:
        cfg = load(args.config) if args.config else RigConfig()
        if args.stand:
            try:
                stand = population.draw(population.parse(args.stand))
            except ValueError as exc:
                print(f"rigd sim: {exc}", file=sys.stderr)
                return EXIT_USAGE
            cfg = stand.apply(cfg)
            if args.print_stand:
                print(stand.toml(), end="")
                return 0
        updates: dict[str, Any] = {}
        if args.clock_ppm is not None:
            updates["clock_ppm"] = args.clock_ppm
        if args.send_rate:
            updates["send_rate"] = True
        if updates:
            sim_cfg = cfg.sim.model_copy(update=updates)
            cfg = cfg.model_copy(update={"sim": SimConfig.model_validate(sim_cfg.model_dump())})
        plan = _fault_plan(args)
        faults = FaultPlan.model_validate(plan)
    except ConfigError as exc:
        print(f"rigd sim: config error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except ValueError as exc:
        print(f"rigd sim: bad fault flag: {exc}".splitlines()[0], file=sys.stderr)
        return EXIT_USAGE
    frame_type = FrameType.orientation(args.frame_type or cfg.serial.frame_type)
    if args.firmware:
        if len(plan) > 3 or any(plan.values()) or args.sent_log or args.trace:
            print("rigd sim: --firmware takes no fault or trace flags", file=sys.stderr)
            return EXIT_USAGE
        return _serve_firmware(cfg, frame_type, args.firmware, args.lifeline)
    device = SimDevice(cfg.sim, frame_type, faults)
    if args.sent_log:
        device.sent_clean = []
    if args.trace:
        device.trace = []
    _serve_device(device, args.lifeline)
    if args.sent_log and device.sent_clean is not None:
        Path(args.sent_log).write_text("".join(f.hex() + "\n" for f in device.sent_clean))
    if args.trace and device.trace is not None:
        Path(args.trace).write_text("".join(f"{t} {deg:.5f}\n" for t, deg in device.trace))
    # What the device did, for whoever started it (nobody reads it under the daemon).
    with contextlib.suppress(OSError):
        print("DEVICE " + json.dumps(device.summary()), flush=True)
    return 0


def _fault_plan(args: argparse.Namespace) -> dict[str, Any]:
    """The fault flags given, as FaultPlan's fields."""
    plan: dict[str, Any] = {
        "blocked": args.blocked,
        "no_watchdog": args.no_watchdog,
        "arm_any_throttle": args.arm_any_throttle,
    }
    for flag, (field, _, _) in _FAULT_FLAGS.items():
        value = getattr(args, flag.lstrip("-").replace("-", "_"))
        if value is not None:
            plan[field] = value
    return plan


def _serve_device(device: SimDevice, lifeline: bool) -> None:
    """The simulated device on a pty until told to stop; its port on stdout."""
    rig = PtyRig(device)
    should_stop = _stop_on_signals()
    print(f"PORT {rig.path}", flush=True)
    if sys.stderr.isatty():  # a person started it; under the daemon stderr is its log
        print(
            f"rigd sim: simulated rig on {rig.path}; fly it with: rigd --port {rig.path}",
            file=sys.stderr,
            flush=True,
        )
    cut_reported = -1

    def report_motor_cut() -> None:
        # The moment the watchdog cuts a running motor, for whoever waits for it.
        nonlocal cut_reported
        cut = device.counters.motor_cut_ns
        if cut != cut_reported:
            cut_reported = cut
            with contextlib.suppress(OSError):
                print("MOTOR_CUT " + json.dumps({"t_s": cut / 1e9}), flush=True)

    rig.serve(should_stop, sys.stdin.fileno() if lifeline else None, report_motor_cut)
