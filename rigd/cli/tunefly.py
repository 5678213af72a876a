"""``rigd tune --fly``: fly the candidate on the stand (or the simulated rig)
inside an envelope around its prediction, and write it only if the stand flew
it as predicted (:mod:`rigd.core.tuneflight`, docs/trajectory.md)."""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rigd.cli.run import _run
from rigd.cli.run import build_parser as run_parser
from rigd.config import RigConfig
from rigd.core.tuneflight import Envelope, FlightPlan, TuneFlight
from rigd.recording.steps import StepTracker
from rigd.runtime.diagnostics import configure
from rigd.tune.batch import Arr, LoopSpec
from rigd.tune.tuner import Plant, Scenario, flight_prediction

EXIT_NOT_WRITTEN = 1
SLACK_S = 0.06  # the envelope's reach in time: a frame or two of phase, and the lag's spread
BAND_SHARE = 0.05  # ...and in angle: 5 % of the step, at least BAND_MIN_DEG
BAND_MIN_DEG = 2.0
SETTLE_SLACK = (0.10, 0.25)  # measured settling ≤ predicted + max(0.1 s, 25 %)
OVERSHOOT_SLACK_PCT = 2.0  # measured overshoot ≤ predicted + 2 points


@dataclass(frozen=True)
class Verdict:
    ok: bool
    lines: list[str]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--fly",
        action="store_true",
        help="fly the candidate on the config's port inside an envelope; write it only "
        "if the stand flies it as predicted",
    )
    p.add_argument(
        "--candidate",
        metavar="KEY=VALUE,...",
        help="the gains to fly instead of searching (the mode's keys; the rest: the config's)",
    )
    p.add_argument("--fly-up-deg", type=float, default=90.0, help="--fly: the step from rest")
    p.add_argument("--fly-down-deg", type=float, default=30.0, help="--fly: then the step down")
    p.add_argument(
        "--hold-bound-deg",
        type=float,
        default=5.0,
        help="--fly: refuse unless the config's gains hold the setpoint within this",
    )


def parse_candidate(text: str, current: dict[str, float]) -> dict[str, float]:
    """``kp=0.4,ki=1.1`` over the current gains; a key not among them is an error."""
    out = dict(current)
    for part in filter(None, (p.strip() for p in text.split(","))):
        key, sep, value = part.partition("=")
        if not sep or key not in current:
            keys = ", ".join(current)
            raise ValueError(f"--candidate: {part!r}: expected KEY=VALUE, KEY one of {keys}")
        out[key] = float(value)
    return out


def _envelope(t: Arr, theta: Arr, step_rad: float) -> Envelope:
    band = max(math.radians(BAND_MIN_DEG), BAND_SHARE * abs(step_rad))
    return Envelope(tuple(float(x) for x in t), tuple(float(x) for x in theta), SLACK_S, band)


def plan_flight(
    args: argparse.Namespace,
    gains: dict[str, float],
    plant: Plant,
    loop: LoopSpec,
    sc: Scenario,
    hold_s: float = 2.0,
) -> tuple[FlightPlan, dict[str, dict[str, Any]]]:
    """The flight, its envelopes, and the predicted metrics of its two steps."""
    t, theta, _ = flight_prediction(
        gains, plant, loop, args.fly_up_deg, args.fly_down_deg, hold_s, sc.trajectory
    )
    half = t < hold_s
    up_rad, down_rad = math.radians(args.fly_up_deg), math.radians(args.fly_down_deg)
    plan = FlightPlan(
        candidate=json.dumps(gains, sort_keys=True),
        up_deg=args.fly_up_deg,
        down_deg=args.fly_down_deg,
        up=_envelope(t[half], theta[half], up_rad),
        down=_envelope(t[~half] - hold_s, theta[~half], up_rad - down_rad),
        hold_s=hold_s,
        hold_bound_deg=args.hold_bound_deg,
    )
    predicted = {
        "step up": _metrics(list(zip(t[half], theta[half], strict=True)), 0.0, up_rad),
        "step down": _metrics(
            list(zip(t[~half] - hold_s, theta[~half], strict=True)), up_rad, down_rad
        ),
    }
    return plan, predicted


def _metrics(samples: list[tuple[float, float]], start: float, target: float) -> dict[str, Any]:
    st = StepTracker(0.0, start, target)
    for t, th in samples:
        st.add(float(t), float(th))
    return st.metrics()


def fly(cfg: RigConfig, args: argparse.Namespace, plan: FlightPlan) -> tuple[TuneFlight, int]:
    """The flight as a daemon run on the config's port (its log like any run's)."""
    flight = TuneFlight(plan)
    run_args = run_parser().parse_args(["--config", str(args.config)])
    stream = configure("auto")
    try:
        code = asyncio.run(_run(cfg, run_args, flight))
    finally:
        stream.drain()
    return flight, code


def judge(
    flight: TuneFlight, code: int, plan: FlightPlan, predicted: dict[str, dict[str, Any]]
) -> Verdict:
    """Whether the stand flew the candidate as predicted, and the lines that say so."""
    lines = [f"hold check: {flight.hold_check_deg:.2f}° off the setpoint at most"]
    if flight.refused:
        return Verdict(False, [*lines, f"refused: {flight.refused}"])
    if flight.breach is not None:
        return Verdict(
            False,
            [*lines, f"aborted: {flight.breach.line()}; back on the config's gains, landed"],
        )
    if code != 0 or flight.phase != "step down":
        return Verdict(False, [*lines, f"the flight did not finish (exit status {code})"])
    up, down = math.radians(plan.up_deg), math.radians(plan.down_deg)
    first = flight.steps["step up"][0][1] if flight.steps["step up"] else 0.0
    measured = {
        "step up": _metrics(flight.steps["step up"], first, up),
        "step down": _metrics(flight.steps["step down"], up, down),
    }
    ok = True
    for phase in ("step up", "step down"):
        line, fine = _compare(phase, predicted[phase], measured[phase])
        lines.append(line)
        ok = ok and fine
    return Verdict(ok, lines)


def _compare(phase: str, pred: dict[str, Any], meas: dict[str, Any]) -> tuple[str, bool]:
    settle_p, settle_m = pred["settling_time_s"], meas["settling_time_s"]
    settle_bound = None
    if settle_p is not None:
        settle_bound = settle_p + max(SETTLE_SLACK[0], SETTLE_SLACK[1] * settle_p)
    over_bound = pred["overshoot_pct"] + OVERSHOOT_SLACK_PCT
    fine = (
        settle_m is not None
        and settle_bound is not None
        and settle_m <= settle_bound
        and meas["overshoot_pct"] <= over_bound
    )

    def f(x: Any) -> str:
        return "—" if x is None else f"{x:.3f}"

    line = (
        f"{phase}: measured (predicted) rise {f(meas['rise_time_s'])} ({f(pred['rise_time_s'])}) s,"
        f" settling {f(settle_m)} ({f(settle_p)}) s, bound {f(settle_bound)};"
        f" overshoot {meas['overshoot_pct']:.2f} ({pred['overshoot_pct']:.2f}) %, bound"
        f" {over_bound:.2f}; peak {meas['peak_deg']:.2f}° ({pred['peak_deg']:.2f}°)"
        f" {'ok' if fine else 'NOT MET'}"
    )
    return line, fine


def report(verdict: Verdict, written: Path | None) -> int:
    for line in verdict.lines:
        print(line)
    if written is not None:
        print(f"the stand flew it as predicted: wrote the gains in {written}")
        return 0
    print("rigd tune --fly: the config is untouched", file=sys.stderr)
    return EXIT_NOT_WRITTEN
