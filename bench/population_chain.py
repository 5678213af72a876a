"""The whole chain on stands drawn from the population, on the simulated clock.

Plain command, not a test:

    python bench/population_chain.py --stands 20             # rigd tune's own budget (8 × 30)
    python bench/population_chain.py --stands 20 --restarts 4 --maxiter 20   # a quicker one

In two halves on two cores, joined afterwards (the committed run, with
--restarts 4 --maxiter 20 --modes pid trajectory on both, no stand tuned from
other seeds: bench/tune_seed_basins.py checks the seeds at rigd tune's budget):

    python bench/population_chain.py --first 0 --stands 10 --seeds-on --out a.json
    python bench/population_chain.py --first 10 --stands 10 --seeds-on --out b.json
    python bench/population_chain.py --merge a.json b.json

bench/results/population_chain_seeds.json is stands 0–4 at rigd tune's own budget,
each from three seeds (--first 0 --stands 3 --seeds-on 0 1 2, and 3, 4).
`--modes pid trajectory` tunes and flies the trajectory mode too (its results
under "trajectory", judged on the same criteria); `--imu radius_m=0` moves every
IMU onto the bearing, all else of each stand's IMU kept
(bench/results/population_chain_bearing.json: both modes, in the same halves).

For each stand (rigd.sim.population, docs/stands.md), what a builder does on a
new stand, as the daemon's runner flies it against the simulated rig:

1. [model] knows what a scale and a tape measure give (mass, l_m, l_T), a
   datasheet's F_max, 30 % off, and, for an IMU device, the datasheet's delay
   of its DLPF setting (sensor_lag_s);
2. `rigd experiment free-swing`, `identify` (J, k_v, k_a);
3. `rigd experiment staircase`, `identify` (F_max, the thrust curve);
4. `rigd experiment steps`, `identify` (the motor lag);
5. `rigd tune` (the pid mode) and its predicted 0→90° step with its range (and
   the range for the ideal-device twin: the same model without the sensor lag);
6. `rigd experiment step-from-rest` with the tuned gains, judged on the
   simulator's true angle, the way a scope on the beam would.

Every experiment's faults are counted; every identified parameter is compared
with the stand's truth and its reported standard error. Writes
bench/results/population_chain.json: per stand, its draw, what was found, what
was predicted and what flew; and the worst stand.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from rigd.cli.experiment import build_parser, flown  # noqa: E402
from rigd.cli.tune import loop_of, plant_of, scenario_of  # noqa: E402
from rigd.config import RigConfig, load  # noqa: E402
from rigd.config.write import update_config  # noqa: E402
from rigd.core.experiments import StepFromRest  # noqa: E402
from rigd.core.sink import MemorySink  # noqa: E402
from rigd.recording.mcapfile import McapSink, run_metadata  # noqa: E402
from rigd.recording.steps import StepTracker  # noqa: E402
from rigd.sim import population  # noqa: E402
from rigd.sim.virtual import VirtualRig  # noqa: E402

WALL0 = 1_765_500_000 * 10**9
DATASHEET_ERROR = 0.7  # the builder's F_max guess, of the truth
# The MPU6050's DLPF settings and their gyro delay (register map, DLPF_CFG 2, 3, 4:
# 98, 42/44 and 20 Hz): what a builder writes as [model] sensor_lag_s for the
# setting their firmware uses. The simulated sensor's filter is one first-order
# lag, 1/(2π·f): 1.6, 3.6 and 8.0 ms, so the model is off by what a datasheet's is.
DLPF_DELAY_S = {98.0: 0.0028, 44.0: 0.0048, 20.0: 0.0083}


def _faults(events: list[dict[str, Any]]) -> list[str]:
    return [e.get("code", "?") for e in events if e.get("kind") == "fault"]


def experiment(
    toml: Path,
    kind: str,
    log: Path,
    extra: list[str] | None = None,
    watch: Callable[[VirtualRig, MemorySink], None] | None = None,
) -> dict[str, Any]:
    """One `rigd experiment KIND` on the simulated clock, logged to ``log``, as the
    CLI makes it (its gentle gains too); ``watch(rig, memory)`` after every step of
    the rig (``memory``: what the runner has handed its log)."""
    args = build_parser().parse_args([kind, *(extra or [])])
    cfg, exp, duration = flown(args, load(toml))
    meta = run_metadata(cfg, "virtual", WALL0, duration, kind)
    sink = McapSink(log, meta, WALL0, block_when_full=True)
    memory = MemorySink()
    rig = VirtualRig(cfg, duration, sink=_Tee(sink, memory), experiment=exp)
    peak = 0.0
    while not rig.runner.finished:
        rig.step()
        peak = max(peak, math.degrees(rig.device.plant.s.theta))
        if watch is not None:
            watch(rig, memory)
    rig.runner.finish(rig.clock.t_ns - rig.runner.period_ns)
    rig.sink.close()
    return {"faults": _faults(memory.events), "true_peak_deg": round(peak, 2)}


class _Tee:
    """Two sinks as one (the log file, and memory for the faults)."""

    def __init__(self, *sinks: Any) -> None:
        self.sinks = sinks

    @property
    def error(self) -> str | None:
        return next((s.error for s in self.sinks if s.error), None)

    def _all(self, name: str, *args: Any) -> None:
        for s in self.sinks:
            getattr(s, name)(*args)

    def cycle(self, *a: Any) -> None:
        self._all("cycle", *a)

    def event(self, *a: Any) -> None:
        self._all("event", *a)

    def stats(self, *a: Any) -> None:
        self._all("stats", *a)

    def rx(self, *a: Any) -> None:
        self._all("rx", *a)

    def tx(self, *a: Any) -> None:
        self._all("tx", *a)

    def pump(self) -> None:
        self._all("pump")

    def close(self) -> None:
        self._all("close")


def identify_swing(toml: Path, log: Path, found: dict[str, Any]) -> None:
    """`rigd identify --write` of a free swing: J, k_v, k_a with their errors."""
    from rigd.identify.freeswing import identify as swing_identify
    from rigd.identify.fromlog import free_swing

    m = load(toml).model
    assert m is not None
    sw = swing_identify(free_swing(log), m.mass_kg, m.l_m_m, m.g_m_s2)
    best = sw["best"]
    found["j_kgm2"] = (sw["j_kgm2"], sw["j_sigma"])
    found["k_v"], found["k_a"] = (best.k_v, best.k_v_sigma), (best.k_a, best.k_a_sigma)
    update_config(
        toml, {"model": {"j_kgm2": sw["j_kgm2"], "k_v": best.k_v, "k_a": best.k_a}}, "bench"
    )


def identify_staircase(toml: Path, log: Path, found: dict[str, Any]) -> None:
    """`rigd identify --write` of a staircase: F_max and the thrust curve."""
    from rigd.identify import staircase

    m = load(toml).model
    assert m is not None
    st = staircase.identify(staircase.plateaus(log), staircase.angle_sigma_rad(log))
    f_max = m.mass_kg * m.g_m_s2 * m.l_m_m / (st["hover_share"] * m.l_t_m)
    found["f_max_n"] = (f_max, f_max * st["hover_share_sigma"] / st["hover_share"])
    found["thrust_k"] = (st["curve_k"], st["curve_k_sigma"])
    k_written = round(min(0.95, max(0.0, st["thrust_k"])), 3)
    update_config(toml, {"model": {"f_max_n": f_max, "thrust_k": k_written}}, "bench")


def identify_steps(toml: Path, log: Path, found: dict[str, Any]) -> None:
    """`rigd identify --write` of steps: the motor lag, and the steps it kept."""
    from rigd.identify import motorlag

    m = load(toml).model
    assert m is not None
    plant = motorlag.known_beam(m)
    windows, skipped = motorlag.step_windows(log)
    lag = motorlag.identify(plant, windows, m.sensor_lag_s)
    found["motor_tau_s"] = (lag["motor_tau_s"], lag["motor_tau_sigma"])
    found["steps_kept"], found["steps_left_out"] = lag["steps"], skipped
    parts = ("motor_tau_up_s", "motor_tau_down_s", "direction_spread_s", "link_s")
    found["motor_tau_parts"] = {k: lag[k] for k in parts if k in lag}
    update_config(toml, {"model": {"motor_tau_s": lag["motor_tau_s"]}}, "bench")


# each experiment, then its identify: the next one flies what the earlier found
EXPERIMENTS = (
    ("free-swing", [], identify_swing),
    ("staircase", [], identify_staircase),
    ("steps", ["--dwell-s", "2.5"], identify_steps),  # the gentle steps: 20↔35…90°
)


def tune_stand(
    toml: Path, restarts: int, maxiter: int, seed: int, write: bool = True
) -> dict[str, Any]:
    from rigd.cli.tune import _write
    from rigd.tune.search import tune
    from rigd.tune.tuner import models_range, step_metrics

    cfg = load(toml)
    plant, loop = plant_of(cfg, False, str(toml)), loop_of(cfg)
    sc = scenario_of(cfg, 2.0)
    t0 = time.perf_counter()
    result = tune(plant, loop, sc, seed=seed, restarts=restarts, maxiter=maxiter)
    wall = time.perf_counter() - t0
    trajectory = sc.trajectory.model_copy(update=result.gains) if sc.trajectory else None
    predicted = step_metrics(result.gains, plant, loop, trajectory=trajectory)
    expected = {k: predicted[k] for k in ("rise_time_s", "settling_time_s", "overshoot_pct")}
    if not write:  # another seed's search: only its prediction is compared
        return {"wall_s": round(wall, 1), "predicted": expected}
    _write(toml, result.gains, plant.hover_gain, sc)
    # the ideal-device twin has no sensor lag: its prediction is the same model's
    # and gains' without it
    twin_range = predicted["noise"]
    if loop.sensor_lag_s:
        twin = replace(loop, sensor_lag_s=0.0)
        twin_range = step_metrics(result.gains, plant, twin, trajectory=trajectory)["noise"]
    return {
        "wall_s": round(wall, 1),
        "gains": result.gains,
        "confirmed": result.confirmed,
        "predicted": expected,
        "predicted_range": predicted["noise"],
        "predicted_range_ideal": twin_range,
        "models_range": models_range(
            result.gains, plant, loop, trajectory=trajectory, variants=sc.robust_set
        ),
    }


def fly_step(toml: Path, device: str | None = None) -> dict[str, Any]:
    """`rigd experiment step-from-rest` (0→90°) with the config's gains, measured on
    the simulator's true angle; on the stand's own device, or on ``device``
    ("ideal": the same beam, its attitude the truth plus noise)."""
    cfg = load(toml)
    if device is not None:
        data = cfg.model_dump()
        data["sim"]["device"] = device
        cfg = RigConfig.model_validate(data)
    return fly_config(cfg)


def fly_config(cfg: RigConfig) -> dict[str, Any]:
    """:func:`fly_step` of a config already loaded."""
    exp = StepFromRest(90.0, hold_s=4.0, max_wait_s=60.0)
    sink = MemorySink()
    rig = VirtualRig(cfg, None, sink=sink, experiment=exp)
    truth: list[tuple[float, float]] = []
    while not rig.runner.finished:
        rig.step()
        if exp.stepped_at is not None and rig.runner.state.name == "RUN":
            truth.append((rig.clock.t_ns / 1e9, rig.device.plant.s.theta))
    if not truth:
        return {"faults": _faults(sink.events), "flown": None}
    tracker = StepTracker(truth[0][0], truth[0][1], math.pi / 2)
    for t, th in truth:
        tracker.add(t, th)
    m = tracker.metrics()
    return {
        "faults": _faults(sink.events),
        "flown": {k: m[k] for k in ("rise_time_s", "settling_time_s", "overshoot_pct")},
    }


def limit_of(cfg: RigConfig) -> dict[str, float]:
    """The stand's own limit: the time-optimal 0→90° on its true beam ([sim.plant])."""
    from rigd.cli.tune import plant_of
    from rigd.tune.limit import time_optimal

    lim = time_optimal(plant_of(cfg, True, "sim"))
    return {"settling_s": lim.settling_s, "burst_s": lim.full_s, "coast_s": lim.coast_s}


# What "found" means, per parameter: within this of the truth (relative; k absolute)
TOLERANCE = {"j_kgm2": 0.02, "f_max_n": 0.05, "thrust_k": 0.05, "motor_tau_s": 0.20}


def judge(r: dict[str, Any]) -> dict[str, Any]:
    """One stand against the issue's criteria: the experiments without FAULT, the
    parameters within TOLERANCE and within 2σ (the coverage of a reported 95 %
    interval), the flown step inside the predicted range, overshoot ≤ 2 %,
    settling ≤ 2× the stand's limit."""
    out: dict[str, Any] = {
        "experiments_safe": all(not e["faults"] for e in r["experiments"].values()),
    }
    found, truth = r.get("identified", {}), r["truth"]
    within, covered = {}, {}
    for key, tol in TOLERANCE.items():
        if key not in found:
            continue
        value, sigma, true = found[key]["value"], found[key]["sigma"], truth[key]
        err = value - true if key == "thrust_k" else (value - true) / true
        within[key] = abs(err) <= tol
        covered[key] = abs(value - true) <= 2.0 * sigma
    out["within_tolerance"], out["covered_2sigma"] = within, covered
    tuned = r.get("tune") or {}
    models = tuned.get("models_range") or {}
    for key, suffix in (("step", ""), ("step_ideal", "_ideal")):
        flown = (r.get(key) or {}).get("flown")
        pred = tuned.get("predicted_range" + suffix, tuned.get("predicted_range"))
        out.update({k + suffix: v for k, v in _judge_step(flown, pred, r["limit"]).items()})
        over = models.get("overshoot_pct")
        if flown and over:  # within what a model ±20 % flies
            out["overshoot_in_models" + suffix] = flown["overshoot_pct"] <= over[1] + 0.5
    mode = r.get("trajectory")  # the trajectory mode's tune and step, where flown
    if mode and mode.get("tune"):
        for key, ideal in (("step", ""), ("step_ideal", "_ideal")):
            flown = (mode.get(key) or {}).get("flown")
            judged_step = _judge_step(
                flown, mode["tune"].get("predicted_range" + ideal), r["limit"]
            )
            out.update({k + "_trajectory" + ideal: v for k, v in judged_step.items()})
    settled = [p["settling_time_s"] for p in r.get("tune_seeds", {}).values()]
    if len(settled) > 1 and None not in settled:
        out["seeds_spread"] = max(settled) / min(settled) - 1.0
        out["seeds_agree_5pct"] = out["seeds_spread"] <= 0.05
    return out


def _judge_step(
    flown: dict[str, Any] | None, pred: dict[str, Any] | None, limit: dict[str, float]
) -> dict[str, Any]:
    """A flown step against the predicted range, 2 % overshoot and 2× the limit."""
    if not flown or not pred or flown["settling_time_s"] is None:
        return {"step_flown": False}
    lo, hi = pred["overshoot_pct"]
    out = {"overshoot_in_range": lo - 0.5 <= flown["overshoot_pct"] <= hi + 0.5}
    settled = pred.get("settling_time_s")  # absent where a noise draw did not settle
    out["settling_in_range"] = settled is not None and (
        settled[0] - 0.05 <= flown["settling_time_s"] <= settled[1] + 0.05
    )
    out["overshoot_le_2pct"] = flown["overshoot_pct"] <= 2.0
    out["settling_ratio_to_limit"] = flown["settling_time_s"] / limit["settling_s"]
    out["settling_le_2x_limit"] = out["settling_ratio_to_limit"] <= 2.0
    return out


def truth_of(cfg: RigConfig) -> dict[str, float]:
    p = cfg.sim.plant
    return {
        "j_kgm2": p.j_kgm2,
        "k_v": p.k_v,
        "k_a": p.k_a,
        "f_max_n": p.f_max_n,
        "thrust_k": p.thrust_k,
        "motor_tau_s": p.motor_tau_s,
    }


def new_stand(toml: Path, stand_toml: str) -> RigConfig:
    """Write the stand's rig.toml at ``toml`` with the [model] a builder starts from
    (a scale's mass, a tape measure's lengths, a datasheet's F_max, 30 % low, an
    IMU's DLPF delay); the stand's config, read before that [model]."""
    toml.write_text(stand_toml)
    cfg = load(toml)
    p = cfg.sim.plant
    known = {
        "mass_kg": p.mass_kg,
        "l_m_m": p.l_m_m,
        "l_t_m": p.l_t_m,
        "f_max_n": round(p.f_max_n * DATASHEET_ERROR, 3),
    }
    if cfg.sim.device == "imu":
        known["sensor_lag_s"] = DLPF_DELAY_S[cfg.sim.imu.dlpf_hz]
    update_config(toml, {"model": known}, "a scale, a tape measure, a datasheet")
    return cfg


def identify_stand(toml: Path, out: dict[str, Any], fly_experiment: Any = experiment) -> bool:
    """The experiments, each followed by its identify, in ``toml``'s directory; their
    faults and what was found into ``out`` ("identified", or "identify_error").
    Whether every identify succeeded."""
    found: dict[str, Any] = {}
    out["experiments"] = {}
    for kind, extra, identify in EXPERIMENTS:
        log = toml.parent / f"{kind}.mcap"
        out["experiments"][kind] = fly_experiment(toml, kind, log, extra)
        try:
            identify(toml, log, found)
        except (ValueError, RuntimeError) as exc:
            out["identify_error"] = f"{kind}: {exc}"
            return False
    out["identified"] = {
        k: v if not isinstance(v, tuple) else {"value": v[0], "sigma": v[1]}
        for k, v in found.items()
    }
    return True


def chain(
    seed: int,
    restarts: int,
    maxiter: int,
    seeds: int = 1,
    imu: dict[str, float | bool] | None = None,
    modes: tuple[str, ...] = ("pid",),
) -> dict[str, Any]:
    """The chain on drawn stand ``seed`` in ``modes``; ``imu``: [sim.imu] keys
    changed from its draw (an IMU device's; a bench's "what if")."""
    stand = population.draw(seed)
    out: dict[str, Any] = {"seed": seed, "drawn": stand.drawn}
    return chain_on(stand.toml(), restarts, maxiter, seeds, out, modes, imu=imu)


def chain_on(
    stand_toml: str,
    restarts: int,
    maxiter: int,
    seeds: int = 1,
    out: dict[str, Any] | None = None,
    modes: tuple[str, ...] = ("pid",),
    flights: tuple[Any, Any] | None = None,
    twin: bool = True,
    imu: dict[str, float | bool] | None = None,
) -> dict[str, Any]:
    """The chain on the stand of ``stand_toml`` (its [serial] and [sim]): the
    experiments and identify once, then per mode of ``modes`` the tune (seed 1;
    ``seeds`` seeds in all, the pid mode) and its step, through the stand's device
    and (``twin``) on its ideal-device twin. The pid mode's results are at the top
    level, another mode's under its name. ``flights``: (experiment, fly_step), how
    the experiments and the step are flown (default: on the simulated clock)."""
    fly_experiment, fly = flights or (experiment, fly_step)
    with tempfile.TemporaryDirectory() as tmp:
        toml = Path(tmp) / "rig.toml"
        cfg = new_stand(toml, stand_toml)
        if imu and cfg.sim.device == "imu":  # these keys; the rest of its IMU stays
            update_config(toml, {"sim": {"imu": imu}}, "bench")
        out = {**(out or {}), "truth": truth_of(cfg), "limit": limit_of(cfg)}
        if not identify_stand(toml, out, fly_experiment):
            return out
        for mode in modes:
            update_config(toml, {"control": {"mode": mode}}, "bench")
            into = out if mode == "pid" else out.setdefault(mode, {})
            into["tune"] = tune_stand(toml, restarts, maxiter, seed=1)
            for other in range(2, 1 + (seeds if mode == "pid" else 1)):  # other seeds
                again = tune_stand(toml, restarts, maxiter, seed=other, write=False)
                into.setdefault("tune_seeds", {1: into["tune"]["predicted"]})[other] = again[
                    "predicted"
                ]
            into["step"] = fly(toml)
            if twin:
                into["step_ideal"] = fly(toml, "ideal")
    return out


def summary(results: list[dict[str, Any]]) -> dict[str, Any]:
    """How many stands meet each criterion, the coverage over every identified
    parameter, and the worst stand (the one failing most) with its draw."""
    judged = [r["judged"] for r in results]
    per_step = ("overshoot_le_2pct", "settling_le_2x_limit", "overshoot_in_range")
    per_step += ("settling_in_range",)  # what _judge_step says of a flown step
    flags: tuple[str, ...] = ("experiments_safe", *per_step, "overshoot_in_models")
    ideal = tuple(f + "_ideal" for f in flags[1:])  # the chain without the sensor path
    flown = flags + ideal
    if any("settling_le_2x_limit_trajectory" in j for j in judged):  # --modes … trajectory
        flown += tuple(f + m for m in ("_trajectory", "_trajectory_ideal") for f in per_step)
    counts: dict[str, Any] = {f: sum(bool(j.get(f)) for j in judged) for f in flown}
    seeded = [j["seeds_agree_5pct"] for j in judged if "seeds_agree_5pct" in j]
    counts["seeds_agree_5pct"] = f"{sum(seeded)}/{len(seeded)}"
    cover = [ok for j in judged for ok in j["covered_2sigma"].values()]
    within = [ok for j in judged for ok in j["within_tolerance"].values()]

    def failures(j: dict[str, Any]) -> int:
        bad = sum(not j.get(f, False) for f in flags)
        return bad + sum(not ok for ok in j["covered_2sigma"].values())

    worst = max(results, key=lambda r: failures(r["judged"]))
    return {
        "stands": len(results),
        "meeting": counts,
        "parameters_covered_2sigma": f"{sum(cover)}/{len(cover)}",
        "parameters_within_tolerance": f"{sum(within)}/{len(within)}",
        "worst": {"seed": worst["seed"], "judged": worst["judged"], "truth": worst["truth"]},
    }


def judged(run: Any, arg: Any, judge_of: Any = None) -> dict[str, Any]:
    """``run(arg)``'s chain, with its wall time and its judgement (``judge_of``,
    default :func:`judge`), and a line of it printed."""
    t0 = time.perf_counter()
    r: dict[str, Any] = run(arg)
    r["wall_s"] = round(time.perf_counter() - t0, 1)
    r["judged"] = (judge_of or judge)(r)
    brief = {k: r.get(k) for k in ("seed", "thrust_k", "experiments", "step", "wall_s")}
    print(json.dumps(brief, default=str), flush=True)
    return r


def write_doc(
    out: Path, args: argparse.Namespace, stands: list[dict[str, Any]], **more: Any
) -> None:
    """A bench's results: the machine, the tune's budget, ``more``, the stands."""
    budget = {"restarts": args.restarts, "maxiter": args.maxiter}
    doc = {"machine": platform.platform(), "budget": budget, **more, "stands": stands}
    out.write_text(json.dumps(doc, indent=1, default=str))
    print(f"wrote {out}")


def add_budget(ap: argparse.ArgumentParser) -> None:
    """--restarts and --maxiter, at rigd tune's own budget by default."""
    from rigd.tune.search import MAXITER, RESTARTS

    ap.add_argument("--restarts", type=int, default=RESTARTS)
    ap.add_argument("--maxiter", type=int, default=MAXITER)


def imu_value(text: str) -> float | bool:
    """A --imu value: true or false (lever_arm), else a number."""
    return text == "true" if text in ("true", "false") else float(text)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--first", type=int, default=0)
    ap.add_argument("--stands", type=int, default=20)
    add_budget(ap)
    ap.add_argument(
        "--seeds-on", type=int, nargs="*", default=[0, 1, 2, 3, 4],
        help="the stands also tuned from seeds 2 and 3",
    )  # fmt: skip
    ap.add_argument(
        "--imu", nargs="*", default=[], metavar="KEY=VALUE",
        help="change every IMU device's [sim.imu] KEY (radius_m=0: on the bearing; "
        "lever_arm=true: the device compensates its sensor's own motion)",
    )  # fmt: skip
    ap.add_argument(
        "--modes", nargs="+", default=["pid"], choices=["pid", "trajectory"],
        help="the control modes tuned and flown (the pid mode's results at the top level)",
    )  # fmt: skip
    ap.add_argument("--out", type=Path, default=HERE / "results" / "population_chain.json")
    ap.add_argument(
        "--merge", type=Path, nargs="+", help="only join these runs' results into --out"
    )
    args = ap.parse_args()
    if args.merge:
        parts = [json.loads(f.read_text()) for f in args.merge]
        results = sorted((r for d in parts for r in d["stands"]), key=lambda r: r["seed"])
        write(args.out, results, parts[0]["budget"], parts[0].get("imu_changed", {}))
        return

    imu = {k: imu_value(v) for k, v in (kv.split("=", 1) for kv in args.imu)}

    def one(seed: int) -> dict[str, Any]:
        seeds = 3 if seed in args.seeds_on else 1
        return chain(seed, args.restarts, args.maxiter, seeds, imu or None, tuple(args.modes))

    results = [judged(one, seed) for seed in range(args.first, args.first + args.stands)]
    write(args.out, results, {"restarts": args.restarts, "maxiter": args.maxiter}, imu)


def write(
    out: Path,
    results: list[dict[str, Any]],
    budget: dict[str, int],
    imu: dict[str, float | bool],
) -> None:
    doc = {
        "machine": platform.platform(),
        "budget": budget,
        "imu_changed": imu,
        "tolerance": TOLERANCE,
        "summary": summary(results),
        "stands": results,
    }
    out.write_text(json.dumps(doc, indent=1, default=str))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
