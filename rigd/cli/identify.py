"""``rigd identify LOG.mcap``: the beam's physics from an experiment's log.

A free swing gives J, k_v and k_a; a staircase the thrust curve and the hover
gain (hence f_max_n and thrust_k);
steps the motor lag. The result is a TOML block to paste, or ``--write`` puts
it into a rig.toml (validated first, comments kept).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from rigd.config import ModelConfig, load
from rigd.config.write import update_config
from rigd.core.runner import EXIT_USAGE
from rigd.errors import ConfigError
from rigd.replay.logfile import Source, as_run, open_run

KINDS = ("free-swing", "staircase", "steps")


@dataclass
class Found:
    """What one log identified: report lines and the TOML values, by section."""

    lines: list[str]
    section: str
    values: dict[str, float]
    notes: dict[str, str] = field(default_factory=dict)  # key → comment in the block


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rigd identify", description=__doc__)
    p.add_argument("log", type=Path, help="a `rigd experiment free-swing|staircase|steps` log")
    p.add_argument("--kind", choices=("auto", *KINDS), default="auto", help="default: from the log")
    p.add_argument("--config", type=Path, help="rig.toml whose [model] gives what is known")
    p.add_argument("--mass-kg", type=float, help="beam + motor + sensor mass (scale)")
    p.add_argument("--l-m-m", type=float, help="axis to centre of mass (balance point)")
    p.add_argument(
        "--angle-sigma-deg",
        type=float,
        default=None,
        help="staircase: the attitude's error at rest, before the frame's resolution (default 0.1)",
    )
    p.add_argument("--plot", type=Path, metavar="PNG", help="the data against the model")
    p.add_argument("--write", type=Path, metavar="TOML", help="put the result into this rig.toml")
    return p


def log_kind(path: Source) -> str:
    """The experiment that wrote the log (its metadata), else guessed from its events."""
    import orjson

    from rigd.replay.mcapscan import McapScan

    scan = McapScan(as_run(path).parts, ["/rigd/event"])
    released = False
    for _, _, data in scan:
        ev = orjson.loads(data)
        released = released or (ev.get("kind") == "state" and ev.get("event") == "release")
    recorded = scan.report.metadata.get("rigd", {}).get("experiment", "")
    if recorded == "step-from-rest":
        return "steps"
    if recorded in KINDS:
        return recorded
    return "free-swing" if released else "staircase"


def _free_swing(args: argparse.Namespace, model: ModelConfig | None) -> Found:
    from rigd.identify.freeswing import identify, plot
    from rigd.identify.fromlog import free_swing

    mass = args.mass_kg or (model.mass_kg if model else None)
    l_m = args.l_m_m or (model.l_m_m if model else None)
    if mass is None or l_m is None:
        where = str(args.config or args.write or "command line")
        raise ConfigError(where, "model", "need mass_kg and l_m_m (--mass-kg, --l-m-m or [model])")
    res = identify(free_swing(args.run), mass, l_m)
    best = res["best"]
    lines = [
        f"free swing: {res['peaks']} peaks, period {res['period_s']:.4f} s "
        f"(small-amplitude), ω0 = {res['w0_rad_s']:.4f} rad/s"
    ]
    for f in res["fits"]:
        lines.append(
            f"  {f.method:<22} k_v = {f.k_v:.4e} ± {f.k_v_sigma:.1e}, k_a = {f.k_a:.4e} ± "
            f"{f.k_a_sigma:.1e}; RMS {math.degrees(f.rms_rad):.3f}°, R² {f.r2:.5f}"
        )
    lines.append(f"  better fit: {best.method}")
    if args.plot is not None:
        plot(res, args.plot)
    values = {
        "mass_kg": mass,
        "l_m_m": l_m,
        "j_kgm2": float(f"{res['j_kgm2']:.6e}"),
        "k_v": float(f"{best.k_v:.4e}"),
        "k_a": float(f"{best.k_a:.4e}"),
    }
    notes = {
        "j_kgm2": f"± {res['j_sigma']:.1e}",
        "k_v": f"± {best.k_v_sigma:.1e}, {best.method}",
        "k_a": f"± {best.k_a_sigma:.1e}",
    }
    return Found(lines, "model", values, notes)


def _staircase(args: argparse.Namespace, model: ModelConfig | None) -> Found:
    from rigd.identify import staircase

    points = staircase.plateaus(args.run)
    given = args.angle_sigma_deg
    attitude_deg = staircase.ATTITUDE_SIGMA_DEG if given is None else abs(given)
    angle_sigma = staircase.angle_sigma_rad(args.run, attitude_deg)
    res = staircase.identify(points, angle_sigma)
    k = res["hover_gain"]
    share, curve_k = res["hover_share"], res["thrust_k"]
    lines = [
        f"staircase: {res['plateaus']} plateaus, u = u0 + K·sin θ: K = {k:.5f}"
        f" ± {res['hover_gain_sigma']:.1e}, u0 = {res['u0']:.5f} ± {res['u0_sigma']:.1e}, "
        f"R² {res['r2']:.5f}, RMS {res['rms']:.5f}",
        f"  thrust curve f(u) = (1 − k)·u + k·u²: k = {res['curve_k']:.3f}"
        f" ± {res['curve_k_sigma']:.3f}"
        + ("" if res["curve_significant"] else " (within 2σ of 0: taken as linear)")
        + f"; u = f⁻¹(K·sin θ): K = {share:.5f} ± {res['hover_share_sigma']:.1e},"
        f" RMS {res['curve_rms']:.5f}",
        f"  the ± include each plateau's angle off by {math.degrees(angle_sigma):.2f}°"
        " (the device's attitude at rest and its frame's resolution: --angle-sigma-deg)",
    ]
    if args.plot is not None:
        staircase.plot(points, res, args.plot)
    if model is None:  # without a model the feed-forward gain is all there is to set
        return Found(lines, "control", {"ks": round(k, 5)}, {"ks": "m·g·l_m / (F_max·l_T)"})
    # F_max is thrust at full throttle: the curve's K, which the linear fit's K is
    # only on a linear propeller
    f_max = model.mass_kg * model.g_m_s2 * model.l_m_m / (share * model.l_t_m)
    sigma = f_max * res["hover_share_sigma"] / share
    values = {"f_max_n": round(f_max, 4), "thrust_k": round(min(0.95, max(0.0, curve_k)), 3)}
    k_note = f"± {res['curve_k_sigma']:.3f}" + ("" if res["curve_significant"] else ", linear")
    notes = {"f_max_n": f"± {sigma:.1e}", "thrust_k": k_note}
    return Found(lines, "model", values, notes)


def _steps(args: argparse.Namespace, model: ModelConfig | None) -> Found:
    from rigd.identify import motorlag

    if model is None or model.j_kgm2 is None or model.k_v is None or model.k_a is None:
        where = str(args.config or args.write or "command line")
        raise ConfigError(where, "model", "steps need j_kgm2, k_v, k_a (a free swing first)")
    plant = motorlag.known_beam(model)
    windows, skipped = motorlag.step_windows(args.run)
    res = motorlag.identify(plant, windows, model.sensor_lag_s)
    left_out = ", ".join(f"{n} {why}" for why, n in skipped.items())
    lines = [
        f"steps: {res['steps']} steps, {res['samples']} frames, motor lag "
        f"τ = {res['motor_tau_s'] * 1e3:.1f} ± {res['motor_tau_sigma'] * 1e3:.1f} ms; "
        f"RMS {math.degrees(res['rms_rad']):.3f}°, R² {res['r2']:.5f}"
        + (f" (left out: {left_out})" if left_out else "")
        + (f"; sensor lag {model.sensor_lag_s * 1e3:.1f} ms" if model.sensor_lag_s else "")
    ]
    if res["direction_spread_s"] > 0.0:
        lines.append(
            f"  steps up alone: {res['motor_tau_up_s'] * 1e3:.1f} ms, down alone: "
            f"{res['motor_tau_down_s'] * 1e3:.1f} ms. They disagree beyond their errors, so "
            "the angle has something the model leaves out (an IMU far from the bearing "
            "reads the beam's own acceleration); the ± includes it"
        )
    if args.plot is not None:
        motorlag.plot(plant, windows, res, args.plot)
    tau = round(res["motor_tau_s"], 4)
    return Found(lines, "model", {"motor_tau_s": tau}, {"motor_tau_s": "first-order lag"})


def _known_model(args: argparse.Namespace) -> ModelConfig | None:
    source = args.config or (args.write if args.write and args.write.exists() else None)
    return None if source is None else load(source).model


def main(argv: Sequence[str]) -> int:
    args = build_parser().parse_args(list(argv))
    try:
        args.run = open_run(args.log)  # once: every reader below is handed the run
        kind = log_kind(args.run) if args.kind == "auto" else args.kind
        identify = {"free-swing": _free_swing, "staircase": _staircase, "steps": _steps}[kind]
        found = identify(args, _known_model(args))
        if args.write is not None:
            update_config(args.write, {found.section: found.values}, f"rigd identify {kind}")
    except (ConfigError, ValueError, OSError) as exc:
        print(f"rigd identify: {exc}".splitlines()[0], file=sys.stderr)
        return EXIT_USAGE
    print("\n".join(found.lines))
    print()
    print(f"[{found.section}]  # from rigd identify {args.log.name}")
    for key, value in found.values.items():
        note = found.notes.get(key)
        print(f"{key} = {value}" + (f"  # {note}" if note else ""))
    if found.section == "model" and kind == "free-swing":
        print("# l_t_m, f_max_n: tape measure and a staircase; motor_tau_s: from steps")
    if args.plot is not None:
        print(f"plot: {args.plot}")
    if args.write is not None:
        print(f"wrote [{found.section}] in {args.write}")
    return 0
