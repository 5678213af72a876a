"""``rigd tune``: choose the PID gains on the model by batched closed-loop simulation,
for the mode in the config (``control.mode``: the pid mode's [control] gains, or
the trajectory mode's [control.trajectory] feedback gains on its reference)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from rigd.cli import tunefly
from rigd.config import RigConfig, load
from rigd.config.write import update_config
from rigd.core.runner import EXIT_USAGE
from rigd.errors import ConfigError
from rigd.tune.batch import LoopSpec
from rigd.tune.search import MAXITER, RESTARTS, TuneResult, tune
from rigd.tune.tuner import (
    MAX_OVERSHOOT_PCT,
    PARAMS,
    ROBUST_OVERSHOOT_PCT_PID,
    ROBUST_OVERSHOOT_PCT_TRAJECTORY,
    Plant,
    Scenario,
    Variants,
    models_range,
    step_metrics,
)

# The trajectory mode's scenario: the goals' steps, 0→90° and a large step down
TRAJECTORY_TARGETS_DEG = (90.0, 30.0, 120.0)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rigd tune", description=__doc__)
    p.add_argument("--config", required=True, type=Path, help="rig.toml with a complete [model]")
    p.add_argument(
        "--model-from-sim",
        action="store_true",
        help="tune on the simulated rig's [sim.plant] instead of [model]",
    )
    p.add_argument("--target-deg", type=float, default=90.0)
    p.add_argument(
        "--max-overshoot-pct",
        type=float,
        default=MAX_OVERSHOOT_PCT,
        help="overshoot bound on the nominal model (lower it for margin against model error)",
    )
    p.add_argument(
        "--robust-overshoot-pct",
        type=float,
        help="overshoot bound on every model of the robust set "
        f"(default {ROBUST_OVERSHOOT_PCT_PID:g} in the pid mode, "
        f"{ROBUST_OVERSHOOT_PCT_TRAJECTORY:g} "
        "in the trajectory mode)",
    )
    p.add_argument("--plot", type=Path, metavar="PNG", help="predicted steps, current vs tuned")
    p.add_argument("--write", action="store_true", help="write the gains into --config")
    p.add_argument("--seed", type=int, default=1, help="the restarts' seeds derive from it")
    p.add_argument(
        "--restarts",
        type=int,
        default=RESTARTS,
        help="independent searches (at least 2; up to four share a batch)",
    )
    p.add_argument("--maxiter", type=int, default=MAXITER, help="generations per restart")
    p.add_argument("--jobs", type=int, help="restarts at once (default: one per core)")
    tunefly.add_arguments(p)
    return p


def plant_of(cfg: RigConfig, from_sim: bool, where: str) -> Plant:
    if from_sim:
        return Plant(*cfg.sim.plant.torques(), cfg.sim.plant.thrust_k)
    m = cfg.model
    if m is None or None in (m.j_kgm2, m.k_v, m.k_a, m.motor_tau_s):
        raise ConfigError(
            where,
            "model",
            "rigd tune needs j_kgm2, k_v, k_a and motor_tau_s "
            "(from rigd identify), or --model-from-sim",
        )
    assert m.j_kgm2 is not None and m.k_v is not None and m.k_a is not None
    assert m.motor_tau_s is not None
    mgl_nm, thrust_nm = m.mass_kg * m.g_m_s2 * m.l_m_m, m.f_max_n * m.l_t_m
    return Plant(m.j_kgm2, mgl_nm, thrust_nm, m.k_v, m.k_a, m.motor_tau_s, m.thrust_k)


def loop_of(cfg: RigConfig) -> LoopSpec:
    quant = 1 / 127 if cfg.serial.frame_type == "orient8" else 1 / 16384
    return LoopSpec(
        rate_hz=cfg.loop.rate_hz,
        frame_rate_hz=cfg.sim.frame_rate_hz,
        quant_rad=quant,
        noise_rad=cfg.sim.noise,
        rate_window=cfg.control.rate_window_frames,
        # the device the sim describes sends its rate (or the config insists on it)
        gyro=cfg.control.rate_source == "gyro"
        or (cfg.control.rate_source == "auto" and cfg.sim.send_rate),
        fusion_tau_s=cfg.control.fusion_tau_s,
        # the frame-synchronised loop answers each frame at once (frame → command
        # about 0.13 ms); a fixed-rate one up to a period late. The locked loop
        # answers at once too, but runs as a fixed one until it has locked (and
        # after a loss of lock): the tune takes that worse end.
        delay_frames=0 if cfg.loop.mode == "frame" else 1,
        sensor_lag_s=0.0 if cfg.model is None else cfg.model.sensor_lag_s,
    )


def main(argv: Sequence[str]) -> int:
    args = build_parser().parse_args(list(argv))
    try:
        if args.restarts < 2:
            raise ConfigError("--restarts", "restarts", "needs at least 2 to check each other")
        cfg = load(args.config)
        plant = plant_of(cfg, args.model_from_sim, str(args.config))
    except ConfigError as exc:
        print(f"rigd tune: {exc}", file=sys.stderr)
        return EXIT_USAGE
    loop = loop_of(cfg)
    sc = scenario_of(cfg, args.max_overshoot_pct, args.robust_overshoot_pct)
    section = cfg.control if sc.trajectory is None else cfg.control.trajectory
    current = {p: float(getattr(section, p)) for p in sc.params}
    result: TuneResult | None = None
    if args.candidate:
        try:
            chosen = tunefly.parse_candidate(args.candidate, current)
        except ValueError as exc:
            print(f"rigd tune: {exc}", file=sys.stderr)
            return EXIT_USAGE
    else:
        result = _search(args, plant, loop, sc)
        chosen = result.gains
    before = step_metrics(current, plant, loop, args.target_deg, trajectory=sc.trajectory)
    after = step_metrics(chosen, plant, loop, args.target_deg, trajectory=sc.trajectory)
    _print_table(plant, loop, sc, current, chosen, before, after, args.target_deg)
    for line in ([] if result is None else result.report()) + missed_goals(after, sc):
        print(line)
    print(_limit_line(plant, args.target_deg, after["settling_time_s"]))
    if args.plot:
        curves = [(before, "current"), (after, "tuned")]
        if sc.trajectory is not None:  # and what the pid mode's gains fly, to compare
            pid = {p: float(getattr(cfg.control, p)) for p in PARAMS}
            curves.insert(0, (step_metrics(pid, plant, loop, args.target_deg), "pid mode"))
        _plot(curves, args.plot, args.target_deg)
    if args.fly:
        return _fly(args, cfg, plant, loop, sc, chosen)
    if args.write:
        try:
            where = _write(args.config, chosen, plant.hover_gain, sc)
        except ConfigError as exc:
            print(f"rigd tune: --write: {exc}", file=sys.stderr)
            return EXIT_USAGE
        print(f"wrote [{where}] in {args.config}")
    return 0


def _fly(
    args: argparse.Namespace,
    cfg: RigConfig,
    plant: Plant,
    loop: LoopSpec,
    sc: Scenario,
    chosen: dict[str, float],
) -> int:
    # The cycle falls back to the config's gains on ones that do not validate (it
    # must not raise mid-flight): so they are checked here, before anything flies.
    section = cfg.control if sc.trajectory is None else cfg.control.trajectory
    try:
        type(section).model_validate({**section.model_dump(), **chosen})
    except ValidationError as exc:
        err = exc.errors()[0]
        key = ".".join(str(p) for p in err["loc"])
        print(f"rigd tune: --candidate: {key}: {err['msg']}", file=sys.stderr)
        return EXIT_USAGE
    plan, predicted = tunefly.plan_flight(args, chosen, plant, loop, sc)
    flight, code = tunefly.fly(cfg, args, plan)
    verdict = tunefly.judge(flight, code, plan, predicted)
    written = None
    if verdict.ok:
        try:
            _write(args.config, chosen, plant.hover_gain, sc)
        except ConfigError as exc:
            print(f"rigd tune: --write: {exc}", file=sys.stderr)
            return EXIT_USAGE
        written = args.config
    return tunefly.report(verdict, written)


def missed_goals(after: dict[str, Any], sc: Scenario) -> list[str]:
    """A warning line when the chosen gains' predicted step misses the nominal goals:
    then no gains the search found meet its bounds on this model, and its costs
    were penalties (a model the robust set cannot all settle, or too small a budget)."""
    missed = []
    if after["settling_time_s"] is None:
        missed.append("does not settle within 2 %")
    over, bound = after["overshoot_pct"], sc.max_overshoot_pct
    if over is not None and over > bound:
        missed.append(f"overshoots {over:.1f} % (bound {bound:g} %)")
    if not missed:
        return []
    return [
        "rigd tune: warning: the tuned step " + " and ".join(missed) + " on the nominal model: "
        "check [model], raise --restarts or --maxiter, or loosen --robust-overshoot-pct"
    ]


def _limit_line(plant: Plant, target_deg: float, settling_s: float | None) -> str:
    """The stand's own limit, the time-optimal step under the same model, beside
    the tuned step: how far the gains are from what the motor allows."""
    from rigd.tune.limit import time_optimal

    lim = time_optimal(plant, target_deg)
    ratio = (
        "" if settling_s is None else f"; the tuned step takes {settling_s / lim.settling_s:.2f}×"
    )
    return (
        f"the stand's limit (0→{target_deg:g}°, the same model): full thrust "
        f"{lim.full_s * 1e3:.0f} ms, none {lim.coast_s * 1e3:.0f} ms, then hold: "
        f"settles in {lim.settling_s:.3f} s{ratio}"
    )


def scenario_of(
    cfg: RigConfig, max_overshoot_pct: float, robust_overshoot_pct: float | None = None
) -> Scenario:
    if cfg.control.mode == "trajectory":
        return Scenario(
            targets_deg=TRAJECTORY_TARGETS_DEG,
            max_overshoot_pct=max_overshoot_pct,
            trajectory=cfg.control.trajectory,
            robust_overshoot_pct=ROBUST_OVERSHOOT_PCT_TRAJECTORY
            if robust_overshoot_pct is None
            else robust_overshoot_pct,
        )
    return Scenario(
        max_overshoot_pct=max_overshoot_pct,
        robust_overshoot_pct=ROBUST_OVERSHOOT_PCT_PID
        if robust_overshoot_pct is None
        else robust_overshoot_pct,
    )


def _search(args: argparse.Namespace, plant: Plant, loop: LoopSpec, sc: Scenario) -> TuneResult:
    from tqdm import tqdm

    with tqdm(
        total=args.restarts,
        unit="restart",
        leave=False,
        file=sys.stderr,
        disable=not sys.stderr.isatty(),
    ) as bar:
        return tune(
            plant,
            loop,
            sc,
            seed=args.seed,
            restarts=args.restarts,
            maxiter=args.maxiter,
            jobs=args.jobs,
            on_restart=lambda _: bar.update(1),
        )


def _print_table(
    plant: Plant,
    loop: LoopSpec,
    sc: Scenario,
    current: dict[str, float],
    chosen: dict[str, float],
    before: dict[str, Any],
    after: dict[str, Any],
    target_deg: float,
) -> None:
    print(
        f"model: hover gain {plant.hover_gain:.4f}, motor lag {plant.motor_tau_s * 1e3:.0f} ms,"
        + (f" sensor lag {loop.sensor_lag_s * 1e3:.1f} ms," if loop.sensor_lag_s else "")
        + f" {loop.rate_hz:.0f} Hz loop, {loop.frame_rate_hz:.0f} Hz frames"
    )
    mode = "pid" if sc.trajectory is None else "trajectory"
    print(f"{mode + ' mode':>22}{'current':>12}{'tuned':>12}   tuned, over noise draws")
    for p in sc.params:
        print(f"{p:>22}{current[p]:12.4f}{chosen[p]:12.4f}")
    for key, label in (
        ("rise_time_s", "rise time (s)"),
        ("settling_time_s", "settling 2 % (s)"),
        ("overshoot_pct", "overshoot (%)"),
    ):
        lo_hi = after["noise"].get(key)
        spread = "" if lo_hi is None else f"   {lo_hi[0]:.3f}–{lo_hi[1]:.3f}"
        print(f"{label:>22}{_fmt(before[key]):>12}{_fmt(after[key]):>12}{spread}")
    print(
        f"(predicted 0→{target_deg:.0f}° step from rest on the nominal model: the expected "
        "step, then its range over 16 runs through the sensor's noise)"
    )
    models = models_range(chosen, plant, loop, target_deg, sc.trajectory, sc.robust_set)
    over, settle = models["overshoot_pct"], models["settling_time_s"]
    over_s = "—" if over is None else f"{over[0]:.2f}–{over[1]:.2f} %"
    settle_s = "some never settle" if settle is None else f"{settle[0]:.3f}–{settle[1]:.3f} s"
    print(f"on each model of {_described(sc.robust_set)}: overshoot {over_s}, settling {settle_s}")


def _described(spec: Variants) -> str:
    """The robust set as a user reads it: 'j_kgm2, k_v ×0.8 or ×1.2; mgl_nm ×0.95 or …'."""
    groups: dict[tuple[float, float], list[str]] = {}
    for name, down, up in spec:
        groups.setdefault((down, up), []).append(name)
    return "; ".join(f"{', '.join(n)} ×{d:g} or ×{u:g}" for (d, u), n in groups.items())


def _fmt(x: Any) -> str:
    return "—" if x is None else f"{x:.3f}"


def _write(path: Path, gains: dict[str, float], hover_gain: float, sc: Scenario) -> str:
    values = {key: round(value, 5) for key, value in gains.items()}
    if sc.trajectory is not None:
        update_config(path, {"control.trajectory": values}, "rigd tune")
        return "control.trajectory"
    values["ks"] = round(hover_gain, 5)
    update_config(path, {"control": values}, "rigd tune")
    return "control"


def _plot(curves: list[tuple[dict[str, Any], str]], out: Path, target_deg: float) -> None:
    import math

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, ax_u) = plt.subplots(2, 1, figsize=(10, 6), sharex=True, layout="constrained")
    for m, label in curves:
        t, th, u = m["trace"]
        ax.plot(
            t,
            [math.degrees(x) for x in th],
            label=f"{label}: OS {m['overshoot_pct']:.1f} %, settle {_fmt(m['settling_time_s'])} s",
        )
        ax_u.plot(t, u, label=label)
    ax.axhspan(target_deg * 0.98, target_deg * 1.02, color="#e3f5dd")
    ax.set_ylabel("angle (°)")
    ax.legend()
    ax.grid(alpha=0.3)
    ax_u.set_ylabel("throttle")
    ax_u.set_xlabel("time (s)")
    ax_u.grid(alpha=0.3)
    ax.set_title("predicted step from rest (simulation on the model)", loc="left", fontsize=10)
    fig.savefig(out, dpi=110)
    plt.close(fig)
