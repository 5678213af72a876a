"""``rigd experiment free-swing|staircase|steps|step-from-rest``: identification runs.

Each is an ordinary daemon run (calibration, lift, every safety check) with a
setpoint plan, logged like any run; free-swing also releases the beam while
holding and records the damped swing. Their logs are what ``rigd identify``
reads; step-from-rest checks tuned gains against ``rigd tune``'s prediction.

A staircase or steps on a stand whose [model] has its inertia (a free swing
identified) flies gentle gains made from the model (``--gains gentle``, the
default there): a loop as fast as the beam's own pendulum frequency (at least
4 rad/s), critically damped, on the model's thrust per inertia; the staircase
climbs on a slow ramp and only to 90°. The config's gains were tuned on some
other beam, or on none: on a new stand the seed's gains flew the staircase
into the end stop (FAULT over_angle). Past 90° the beam hangs over its pivot and
is open-loop unstable (its pole at ω0·√|cos θ|), and a gentle loop with a
datasheet's F_max (often 30 % off) cannot be trusted to hold it there; the
plateaus up to 90° already span the thrust from a third of the hover thrust to
all of it, which is what the thrust curve's fit needs.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import sys
from collections.abc import Sequence
from typing import Any

from rigd.cli.run import _run, load_config
from rigd.cli.run import build_parser as run_parser
from rigd.config import ModelConfig, RigConfig
from rigd.core.experiments import Experiment, FreeSwing, StepFromRest
from rigd.core.runner import EXIT_USAGE
from rigd.errors import ConfigError
from rigd.runtime.diagnostics import configure

GENTLE_ANGLES_DEG = "20,35,50,65,80,90"
CONFIG_ANGLES_DEG = "20,40,60,80,100,120,150"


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
        default=None,
        help="staircase/steps: the angles, comma-separated (default "
        f"{GENTLE_ANGLES_DEG} on gentle gains, else {CONFIG_ANGLES_DEG})",
    )
    p.add_argument("--dwell-s", type=float, default=6.0, help="staircase/steps: time per angle")
    p.add_argument(
        "--gains",
        choices=("gentle", "config"),
        default="gentle",
        help="staircase/steps: gentle gains from [model] once its inertia is known "
        "(the default), or the config's",
    )
    return p


GENTLE_MIN_RAD_S = 4.0  # the gentle loop's slowest natural frequency
GENTLE_ZETA = 1.0
GENTLE_RAMP_DEG_S = 20.0  # the staircase's ramp: small tracking errors, whatever the gains


def gentle(kind: str, model: ModelConfig | None) -> dict[str, Any]:
    """The control overrides of a gentle ``kind`` on ``model``: {} where there is no
    inertia to scale by, or for an experiment that flies the config's gains.

    The PID's torque per unit is F_max·l_T, so kp = J/(F_max·l_T)·ω² and
    kd = 2ζ·J/(F_max·l_T)·ω give the loop the same ω and ζ on every beam (the
    tune's own coordinates, rigd.tune.tuner); the integrator at 1/s. ω is the
    beam's pendulum frequency ω0 = √(m·g·l_m/J): a fixed ω that is gentle on a
    light beam is weaker than gravity's own stiffness on a heavy one, and
    swings it past its setpoint (20 drawn stands: ω = 6 rad/s faulted above 90°)."""
    if kind not in ("staircase", "steps") or model is None or model.j_kgm2 is None:
        return {}
    per_torque = model.j_kgm2 / (model.f_max_n * model.l_t_m)
    omega = gentle_rad_s(model)
    kp = per_torque * omega**2
    out: dict[str, Any] = {
        "kp": round(kp, 5),
        "ki": round(kp, 5),  # the integrator's zero at 1 rad/s
        "kd": round(2.0 * GENTLE_ZETA * per_torque * omega, 5),
        "i_band_deg": 180.0,
        "mode": "pid",
    }
    if kind == "staircase":
        out["setpoint_rate_deg_s"] = GENTLE_RAMP_DEG_S
    return out


def gentle_rad_s(model: ModelConfig) -> float:
    """The gentle loop's natural frequency on ``model`` (which has its inertia)."""
    assert model.j_kgm2 is not None
    omega0 = math.sqrt(model.mass_kg * model.g_m_s2 * model.l_m_m / model.j_kgm2)
    return max(GENTLE_MIN_RAD_S, omega0)


def plan(args: argparse.Namespace) -> tuple[dict[str, Any], Experiment | None, float | None]:
    """(control overrides, experiment, duration) for the chosen kind."""
    if args.kind == "free-swing":
        exp = FreeSwing(args.release_deg, args.hold_s, max_swing_s=args.max_swing_s)
        return {"setpoint_deg": args.release_deg, "profile": []}, exp, None
    if args.kind == "step-from-rest":
        return {"profile": []}, StepFromRest(args.target_deg, args.dwell_s), None
    given = args.angles_deg or (GENTLE_ANGLES_DEG if args.gains == "gentle" else CONFIG_ANGLES_DEG)
    angles = [float(a) for a in given.split(",") if a.strip()]
    if args.kind == "steps" and len(angles) > 1:  # up and down: each angle, then back to the first
        angles = [angles[0], *(x for a in angles[1:] for x in (a, angles[0]))]
    profile = [{"t_s": k * args.dwell_s, "setpoint_deg": a} for k, a in enumerate(angles)]
    # Lift, calibrate and climb take a few seconds; then the plan; then the landing.
    return {"profile": profile}, None, len(angles) * args.dwell_s + 8.0


def flown(
    args: argparse.Namespace, cfg: RigConfig
) -> tuple[RigConfig, Experiment | None, float | None]:
    """``cfg`` as the experiment of ``args`` flies it (its plan's control, and the
    gentle gains where they apply), its experiment and its duration."""
    control, experiment, duration = plan(args)
    if args.gains == "gentle":
        control = {**gentle(args.kind, cfg.model), **control}
    cfg = cfg.model_validate(
        {**cfg.model_dump(), "control": {**cfg.control.model_dump(), **control}}
    )
    return cfg, experiment, duration


def main(argv: Sequence[str]) -> int:
    args = build_parser().parse_args(list(argv))
    stream = configure(args.log_format)
    try:
        cfg, experiment, duration = flown(args, load_config(args))
    except (ConfigError, ValueError) as exc:
        print(f"rigd experiment: {exc}".splitlines()[0], file=sys.stderr)
        return EXIT_USAGE
    if args.duration is None:
        args.duration = duration
    try:
        return asyncio.run(_run(cfg, args, experiment))
    finally:
        stream.drain()  # the log lines out before the exit status
