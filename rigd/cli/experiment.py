"""``rigd experiment free-swing|staircase|steps|step-from-rest``: identification runs.

Each is an ordinary daemon run (calibration, lift, every safety check) with a
setpoint plan, logged like any run; free-swing also releases the beam while
holding and records the damped swing. Their logs are what ``rigd identify``
reads; step-from-rest checks tuned gains against ``rigd tune``'s prediction.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
from collections.abc import Sequence
from typing import Any

from rigd.cli.run import _run, load_config
from rigd.cli.run import build_parser as run_parser
from rigd.core.experiments import Experiment, FreeSwing, StepFromRest
from rigd.core.runner import EXIT_USAGE
from rigd.errors import ConfigError
from rigd.runtime.diagnostics import configure


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="rigd experiment",
        description=__doc__,
        parents=[run_parser()],
        add_help=False,
        conflict_handler="resolve",
    )
    p.add_argument("kind", choices=("free-swing", "staircase", "steps", "step-from-rest"))
    p.add_argument("--target-deg", type=float, default=90.0, help="step-from-rest: the step")
    p.add_argument("--release-deg", type=float, default=40.0, help="free-swing: release angle")
    p.add_argument("--hold-s", type=float, default=2.0, help="free-swing: still this long first")
    p.add_argument("--max-swing-s", type=float, default=60.0, help="free-swing: record at most")
    p.add_argument(
        "--angles-deg",
        default="20,40,60,80,100,120,150",
        help="staircase/steps: the angles, comma-separated",
    )
    p.add_argument("--dwell-s", type=float, default=6.0, help="staircase/steps: time per angle")
    return p


def plan(args: argparse.Namespace) -> tuple[dict[str, Any], Experiment | None, float | None]:
    """(control overrides, experiment, duration) for the chosen kind."""
    if args.kind == "free-swing":
        exp = FreeSwing(args.release_deg, args.hold_s, max_swing_s=args.max_swing_s)
        return {"setpoint_deg": args.release_deg, "profile": []}, exp, None
    if args.kind == "step-from-rest":
        return {"profile": []}, StepFromRest(args.target_deg, args.dwell_s), None
    angles = [float(a) for a in args.angles_deg.split(",") if a.strip()]
    if args.kind == "steps" and len(angles) > 1:  # up and down: each angle, then back to the first
        angles = [angles[0], *(x for a in angles[1:] for x in (a, angles[0]))]
    profile = [{"t_s": k * args.dwell_s, "setpoint_deg": a} for k, a in enumerate(angles)]
    # Lift, calibrate and climb take a few seconds; then the plan; then the landing.
    return {"profile": profile}, None, len(angles) * args.dwell_s + 8.0


def main(argv: Sequence[str]) -> int:
    args = build_parser().parse_args(list(argv))
    stream = configure(args.log_format)
    control, experiment, duration = plan(args)
    if args.duration is None:
        args.duration = duration
    try:
        cfg = load_config(args)
        cfg = cfg.model_validate(
            {**cfg.model_dump(), "control": {**cfg.control.model_dump(), **control}}
        )
    except (ConfigError, ValueError) as exc:
        print(f"rigd experiment: {exc}".splitlines()[0], file=sys.stderr)
        return EXIT_USAGE
    try:
        return asyncio.run(_run(cfg, args, experiment))
    finally:
        stream.drain()  # the log lines out before the exit status
