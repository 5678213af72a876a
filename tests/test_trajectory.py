"""The trajectory mode: the reference on its own model, the mode in the daemon's
cycle on the simulated rig (noise, ORIENT8, the locked loop), and replay."""

from __future__ import annotations

import math
import statistics
from pathlib import Path

import orjson
import pytest

from rigd.config import ModelConfig, PlantConfig, RigConfig, TrajectoryConfig, validate
from rigd.core.experiments import StepFromRest
from rigd.errors import ConfigError
from rigd.recording.mcapfile import McapSink, run_metadata
from rigd.replay.mcapscan import McapScan
from rigd.replay.report import to_dict
from rigd.replay.summary import Summarizer
from rigd.replay.verify import verify
from rigd.sim.faults import FaultPlan
from rigd.sim.plant import BeamPlant, PlantState
from rigd.sim.virtual import run_virtual

WALL0 = 1_765_500_000 * 10**9
SEED_BEAM = PlantConfig()
MODEL = ModelConfig.of_plant(SEED_BEAM).model_dump()
DT_S = 1.0 / 200.0


# The pilot at its fastest: the floor and capture of the docs' table (the defaults,
# rigd tune's, trade some of it for robustness to a wrong model)
FAST = {"floor": 0.02, "capture_hz": 6.0}


def _reference(start_deg: float, target_deg: float, **cfg: float) -> list[tuple[float, float]]:
    from rigd.core.trajectory import Dynamics, Reference

    dyn = Dynamics.of(ModelConfig.of_plant(SEED_BEAM))
    ref = Reference(dyn, TrajectoryConfig(**(FAST | cfg)))  # type: ignore[arg-type]
    start = math.radians(start_deg)
    ref.start(start, 0.0, dyn.hover(start))
    ref.aim(math.radians(target_deg))
    return [(p.theta, p.u_ff) for p in (ref.step(DT_S) for _ in range(300))]


def _settle_s(thetas: list[float], start_deg: float, target_deg: float) -> float:
    band = 0.02 * abs(target_deg - start_deg)
    out = [k for k, th in enumerate(thetas) if abs(math.degrees(th) - target_deg) > band]
    return (out[-1] + 1) * DT_S if out else 0.0


@pytest.mark.parametrize(
    ("start_deg", "target_deg", "max_settle_s", "max_overshoot_pct"),
    [
        (0.0, 90.0, 0.40, 0.5),
        (60.0, 120.0, 0.35, 0.5),
        (90.0, 30.0, 0.40, 1.0),
        (90.0, 60.0, 0.3, 2.0),
    ],
)
def test_the_reference_reaches_its_target_fast_within_its_limits(
    start_deg: float, target_deg: float, max_settle_s: float, max_overshoot_pct: float
) -> None:
    """On its own model the reference settles inside the 2 % band near the found
    limit (0.35 s for 0→90°), with its throttle inside [floor, 1 − margin] every
    cycle, and ends at rest on the target."""
    points = _reference(start_deg, target_deg)
    thetas = [th for th, _ in points]
    assert _settle_s(thetas, start_deg, target_deg) <= max_settle_s
    step = target_deg - start_deg
    beyond = max((math.degrees(th) - target_deg) * math.copysign(1.0, step) for th in thetas)
    assert beyond / abs(step) * 100.0 <= max_overshoot_pct
    cfg = TrajectoryConfig(**FAST)  # type: ignore[arg-type]
    assert all(cfg.floor - 1e-12 <= u <= 1.0 - cfg.margin + 1e-12 for _, u in points)
    assert math.degrees(thetas[-1]) == pytest.approx(target_deg, abs=0.05)


def test_the_feed_forward_flies_the_true_beam_along_the_reference() -> None:
    """The reference's throttle, sent open loop to the simulated beam (its own
    integrator, at 1 kHz), keeps that beam within 1° of the reference through
    the whole 0→90° climb: the feed-forward is what the beam needs, lag and all."""
    points = _reference(0.0, 90.0)
    plant = BeamPlant(SEED_BEAM, PlantState())
    worst = 0.0
    for theta_ref, u in points[:80]:  # 0.4 s: past the arrival; open loop drifts after
        for _ in range(5):
            plant.step(u, DT_S / 5)
        worst = max(worst, abs(math.degrees(plant.s.theta - theta_ref)))
    assert worst < 1.0


def test_the_reference_is_deterministic() -> None:
    assert _reference(90.0, 30.0) == _reference(90.0, 30.0)


def test_the_mode_without_the_identified_dynamics_is_one_line_naming_the_key() -> None:
    partial = {k: MODEL[k] for k in ("mass_kg", "l_m_m", "l_t_m", "f_max_n")}
    with pytest.raises(ConfigError) as err:
        validate({"control": {"mode": "trajectory"}, "model": partial}, "rig.toml")
    assert str(err.value).startswith("rig.toml: control.mode: ")
    assert "j_kgm2" in str(err.value) and "\n" not in str(err.value)


def _step_from_rest(tmp_path: Path, mode: str, seed: int) -> tuple[Path, dict[str, object]]:
    cfg = RigConfig.model_validate(
        {
            "control": {"mode": mode},
            "model": MODEL,
            "sim": {"seed": seed},
            "log": {"raw": True},
        }
    )
    path = tmp_path / f"{mode}-{seed}.mcap"
    sink = McapSink(path, run_metadata(cfg, "virtual", WALL0, None), WALL0, block_when_full=True)
    exp = StepFromRest(90.0, hold_s=2.0, max_wait_s=40.0)
    runner, _ = run_virtual(cfg, None, None, sink, experiment=exp)
    assert exp.stepped_at is not None and runner.cycle.snapshot.fault is None
    scan = McapScan(path, ["/rigd/cycle", "/rigd/event", "/rigd/stats"])
    summary = to_dict(Summarizer(scan.report).feed(scan))
    (step,) = [s for s in summary["control"]["steps"] if s["target_deg"] == 90.0]  # type: ignore[index]
    return path, step


@pytest.mark.parametrize("seed", [1, 2])
def test_a_step_from_rest_in_the_trajectory_mode_meets_the_goal_and_replays_exactly(
    tmp_path: Path, seed: int
) -> None:
    """0→90° from rest on the simulated rig (noise on, ORIENT8, the seed's beam as
    [model]), measured by replay: 2 % settling ≤ 0.45 s, overshoot ≤ 1 % (issue
    18's goals; the PID's tuned step is 0.54 s); the record carries the reference
    (setpoint, omega_ref) and its feed-forward; `--verify` reproduces it."""
    path, step = _step_from_rest(tmp_path, "trajectory", seed)
    assert step["settling_time_s"] is not None and step["settling_time_s"] <= 0.45, step
    assert step["overshoot_pct"] <= 1.0, step
    result = verify(path)
    assert result.exact, result.first_divergence
    records = [orjson.loads(data) for topic, _, data in McapScan(path, ["/rigd/cycle"])]
    flying = [m for m in records if "omega_ref" in m]
    assert flying and all(m["state"] == "RUN" and m["ff"] is not None for m in flying)


# The pid mode's default feedback gains, given to the trajectory mode too
SAME_GAINS = {"kp": 0.3, "ki": 0.5, "kd": 0.05, "d_filter_hz": 20.0, "i_band_deg": 180.0}


def _push_hold(tmp_path: Path, mode: str, seed: int) -> dict[str, float]:
    control = {"mode": mode, "trajectory": SAME_GAINS}
    cfg = RigConfig.model_validate({"control": control, "model": MODEL, "sim": {"seed": seed}})
    assert all(getattr(cfg.control, k) == v for k, v in SAME_GAINS.items())
    path = tmp_path / f"push-{mode}-{seed}.mcap"
    sink = McapSink(path, run_metadata(cfg, "virtual", WALL0, 14.0), WALL0, block_when_full=True)
    run_virtual(cfg, 14.0, FaultPlan(push_at_s=8.0, push_for_s=0.1), sink)
    scan = McapScan(path, ["/rigd/cycle", "/rigd/event", "/rigd/stats"])
    (push,) = to_dict(Summarizer(scan.report).feed(scan))["control"]["disturbances"]  # type: ignore[index]
    return push  # type: ignore[no-any-return]


def test_a_push_while_holding_is_no_worse_in_the_trajectory_mode(tmp_path: Path) -> None:
    """The same push (90°/s for 0.1 s, holding 90°) in both modes with the same
    feedback gains, over five noise seeds: holding, the reference is at rest on
    the target and its feed-forward is the hover throttle, so the PID meets the
    push as in the pid mode. One run's recovery time is a threshold crossing
    through ORIENT8's steps, chaotic in the last bits (seed 4: 1.020 s in the pid
    mode, 0.890 s in this one, from states equal to 1e-5); their medians over the
    seeds may differ by the noise (10 %), the peaks by 1 %."""
    seeds = range(1, 6)
    pid = [_push_hold(tmp_path, "pid", s) for s in seeds]
    trajectory = [_push_hold(tmp_path, "trajectory", s) for s in seeds]

    def median(runs: list[dict[str, float]], key: str) -> float:
        return statistics.median(abs(r[key]) for r in runs)

    assert all(r["recovery_s"] is not None for r in pid + trajectory)
    assert median(trajectory, "peak_deviation_deg") <= median(pid, "peak_deviation_deg") * 1.01
    assert median(trajectory, "recovery_s") <= median(pid, "recovery_s") * 1.10
