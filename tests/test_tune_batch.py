"""The batched closed-loop simulator predicts what the daemon does."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import stepcheck
from conftest import ROOT
from rigd.config import ModelConfig, RigConfig, load
from rigd.core.experiments import StepFromRest
from rigd.core.pid import Pid, PidGains
from rigd.recording.mcapfile import McapSink, run_metadata
from rigd.recording.steps import StepTracker
from rigd.replay.report import to_dict
from rigd.replay.summary import summarize_run
from rigd.sim.virtual import run_virtual
from rigd.tune.batch import BeamModel, Gains, LoopSpec
from rigd.tune.batchrun import simulate

WALL0 = 1_766_000_000_000_000_000


def one(x: float) -> np.ndarray:
    return np.array([x])


def _daemon_and_batch_step(frame_rate_hz: float) -> tuple[dict, dict]:  # type: ignore[type-arg]
    """Seed gains, a 0→90° step from rest, frames at ``frame_rate_hz``: the metrics
    of the daemon's own run on the simulated rig, and of the batch simulation's
    (same plant, loop rate, frame type and rate, noise)."""
    profile = [{"t_s": 0.0, "setpoint_deg": 0.0}, {"t_s": 3.0, "setpoint_deg": 90.0}]
    cfg = RigConfig.model_validate(
        {"control": {"profile": profile}, "sim": {"frame_rate_hz": frame_rate_hz}}
    )
    runner, _ = run_virtual(cfg, 10.0)
    cycles = runner.sink.cycles  # type: ignore[attr-defined]
    ev = next(
        e
        for e in runner.sink.events  # type: ignore[attr-defined]
        if e["kind"] == "setpoint" and e["target"] > 1
    )
    daemon = StepTracker(cycles[ev["cycle"]]["t"], cycles[ev["cycle"]]["theta"], ev["target"])
    for c in cycles[ev["cycle"] :]:
        if c["state"] != "RUN":
            break
        daemon.add(c["t"], c["theta"])
    p, c = cfg.sim.plant, cfg.control
    model = BeamModel(
        one(p.j_kgm2),
        one(p.mass_kg * p.g_m_s2 * p.l_m_m),
        one(p.f_max_n * p.l_t_m),
        one(p.k_v),
        one(p.k_a),
        one(p.motor_tau_s),
    )
    gains = Gains(one(c.kp), one(c.ki), one(c.kd), one(c.ks), one(c.d_filter_hz), one(c.i_limit))
    loop = LoopSpec(
        frame_rate_hz=frame_rate_hz, setpoint_rate_rad_s=math.radians(c.setpoint_rate_deg_s)
    )
    trace = simulate(model, gains, loop, np.array([math.pi / 2]), np.array([0.0]), 7.0)
    batch = StepTracker(0.0, 0.0, math.pi / 2)
    for t, th in zip(trace.t, trace.theta[:, 0], strict=True):
        batch.add(float(t), float(th))
    return daemon.metrics(), batch.metrics()


def test_batch_predicts_the_daemons_step() -> None:
    """Seed gains, a 0→90° step from rest: the batch simulation's rise time,
    settling time and overshoot are within 10 % of the daemon's own run on the
    simulated rig (same plant, loop rate, frame type, noise)."""
    d, b = _daemon_and_batch_step(200.0)
    for key in ("rise_time_s", "settling_time_s", "overshoot_pct"):
        assert b[key] == pytest.approx(d[key], rel=0.10), key


@pytest.mark.parametrize("frame_rate_hz", [100.0, 500.0])
def test_batch_predicts_the_daemons_step_at_any_frame_rate(frame_rate_hz: float) -> None:
    """Frames slower or faster than the 200 Hz loop: the daemon fits its rate to the
    angle as each cycle saw it, a period apart, and so does the batch. (It fitted
    over frames: at 500 Hz a rate through 6 ms instead of the daemon's 15 ms, its
    D term 2.5× noisier, and it predicted 27.9 % overshoot where the daemon flew
    11.7 %; at 100 Hz, 16.3 % for 11.8 %. Gains tuned on it went unstable on a
    drawn stand with 500 Hz frames.) Rise and overshoot within 10 %; at 100 Hz
    the ORIENT8 hold wanders past 2 %, so settling is not compared."""
    d, b = _daemon_and_batch_step(frame_rate_hz)
    for key in ("rise_time_s", "overshoot_pct"):
        assert b[key] == pytest.approx(d[key], rel=0.10), key


def test_batch_pid_matches_the_daemons_pid_term_by_term() -> None:
    """Fed the same measurements, the vectorised PID and rigd.core.pid.Pid agree, the
    integrator's bleed outside the band included (it starts with a trim to bleed)."""
    gains = PidGains(0.4, 0.6, 0.05, 30.0, 0.5, i_band=math.radians(5))
    pid = Pid(gains)
    pid.i_term = 0.02
    model = BeamModel(one(5.5e-3), one(0.2465), one(2.54), one(1.85e-4), one(1.06e-4), one(0.03))
    g = Gains(one(0.4), one(0.6), one(0.05), one(0.0), one(30.0), one(0.5), math.radians(5))
    loop = LoopSpec(
        noise_rad=0.0, quant_rad=0.0, rate_window=2, delay_frames=0, setpoint_rate_rad_s=1e9
    )
    trace = simulate(model, g, loop, np.array([0.6]), np.array([0.0]), 1.0, i_term0=0.02)
    # Re-run rigd.core.pid on the angles the batch controller saw and compare throttles.
    th = trace.theta[:, 0]
    for k in range(150):
        rate = (th[k] - th[k - 1]) * 200.0 if k > 0 else 0.0
        u = pid.update(0.6, float(th[k]), float(rate), 0.0, 0.005).u
        assert u == pytest.approx(float(trace.u[k, 0]), abs=1e-9), k


@pytest.mark.long(14)
def test_tune_cli_prints_and_writes(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    """`rigd tune --model-from-sim --write` (two generations, to keep it short) prints
    current against tuned gains and predicted metrics, and rewrites [control]
    keeping the file's comments."""
    import shutil

    from conftest import ROOT
    from rigd.cli import main
    from rigd.config import load

    cfg = tmp_path / "rig.toml"
    shutil.copy(ROOT / "config" / "sim.toml", cfg)
    png = tmp_path / "tune.png"
    code = main(
        [
            "tune",
            "--config",
            str(cfg),
            "--model-from-sim",
            "--maxiter",
            "2",
            "--restarts",
            "2",
            "--write",
            "--plot",
            str(png),
        ]
    )
    assert code == 0
    out = capsys.readouterr().out
    assert "current" in out and "tuned" in out and "overshoot (%)" in out
    assert "# rigd on the built-in simulated rig" in cfg.read_text()
    tuned = load(cfg).control
    assert tuned.ks == pytest.approx(0.097, abs=0.001) and tuned.i_band_deg <= 30
    assert png.stat().st_size > 10_000


def test_tune_needs_a_complete_model(tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    """Without identified dynamics in [model], tune says what is missing: exit 2."""
    from rigd.cli import main

    cfg = tmp_path / "rig.toml"
    cfg.write_text("[model]\nmass_kg = 0.2\nl_m_m = 0.1\nl_t_m = 0.25\nf_max_n = 10.0\n")
    assert main(["tune", "--config", str(cfg)]) == 2
    assert "j_kgm2" in capsys.readouterr().err


@pytest.mark.long(73)
def test_full_tune_meets_the_seed_targets() -> None:
    """`rigd tune`'s whole search (default settings, about 100 s on 2 cores) on the
    seed's beam with a 30 ms motor lag, 200 Hz ORIENT8: the chosen gains' predicted
    0→90° step overshoots ≤ 2 % and settles within 2 % in ≤ 0.65 s, with every model
    of the pid mode's robust set (VARIANTS_PID) within its bound (6 %), and a second
    restart confirms the best; the seed's own gains do not come close (≈ 12 %,
    ≈ 2 s). (0.65 s, not 0.6: bounding the ±20 % models cost the seed's beam
    0.545 → 0.60 s.)"""
    from rigd.cli.tune import loop_of, plant_of
    from rigd.tune.search import tune
    from rigd.tune.tuner import PARAMS, ROBUST_OVERSHOOT_PCT_PID, models_range, step_metrics

    cfg = RigConfig()
    plant, loop = plant_of(cfg, True, "defaults"), loop_of(cfg)
    result = tune(plant, loop, jobs=1)  # xdist uses the cores; see test_tune_search
    after = step_metrics(result.gains, plant, loop)
    before = step_metrics({p: float(getattr(cfg.control, p)) for p in PARAMS}, plant, loop)
    assert after["overshoot_pct"] <= 2.0 and after["settling_time_s"] <= 0.65, after
    models = models_range(result.gains, plant, loop)
    worst = models["overshoot_pct"]
    assert worst is not None and worst[1] <= ROBUST_OVERSHOOT_PCT_PID, models
    assert result.confirmed, result.report()
    assert before["overshoot_pct"] > 10.0 and before["settling_time_s"] > 1.5


def test_the_models_range_flies_the_nominal_models_reference_on_each_model() -> None:
    """`rigd tune`'s range "with each model parameter ×0.8 or ×1.2", the trajectory
    mode (config/sim-trajectory.toml's gains): each model flies the reference the
    daemon plans on [model], not one planned on the model itself, over the whole
    step (4 s). Planned on each model, the worst overshoot read 0.49 %; it is
    1.57 %: the range understated what a wrong [model] costs the trajectory mode."""
    from rigd.cli.tune import loop_of, plant_of
    from rigd.tune.tuner import PARAMS_TRAJECTORY, models_range, step_metrics

    cfg = load(ROOT / "config" / "sim-trajectory.toml")
    plant, loop, traj = plant_of(cfg, False, "model"), loop_of(cfg), cfg.control.trajectory
    gains = {name: float(getattr(traj, name)) for name in PARAMS_TRAJECTORY}
    models = models_range(gains, plant, loop, 90.0, traj)

    def worst(nominal: bool) -> float:
        believed = plant if nominal else None  # None: the reference planned on each model
        runs = [
            step_metrics(gains, v, loop, 90.0, draws=1, trajectory=traj, believed=believed)
            for v in plant.variants()
        ]
        return max(r["overshoot_pct"] for r in runs)

    assert models["overshoot_pct"] is not None
    assert models["overshoot_pct"][1] == pytest.approx(worst(nominal=True), abs=1e-9)
    assert models["overshoot_pct"][1] > worst(nominal=False) + 0.5


def test_batch_predicts_the_daemons_trajectory_step() -> None:
    """The trajectory mode, its default pilot and gains, 0→90° from rest
    (`rigd experiment step-from-rest` on the simulated rig, the seed's beam as
    [model]): the tune's prediction of rise time, settling time and peak is within
    10 % of what the daemon flew (its overshoot, a fraction of a degree through
    ORIENT8's 0.45° steps, within 0.5 points)."""
    from rigd.cli.tune import loop_of, plant_of
    from rigd.core.experiments import StepFromRest
    from rigd.core.sink import MemorySink
    from rigd.tune.tuner import PARAMS_TRAJECTORY, step_metrics

    model = ModelConfig.of_plant(RigConfig().sim.plant).model_dump()
    cfg = RigConfig.model_validate({"control": {"mode": "trajectory"}, "model": model})
    sink = MemorySink()
    exp = StepFromRest(90.0, hold_s=2.0, max_wait_s=40.0)
    run_virtual(cfg, None, None, sink, experiment=exp)
    assert exp.stepped_at is not None
    flown = [c for c in sink.cycles if c["t"] >= exp.stepped_at and c["state"] == "RUN"]
    daemon = StepTracker(flown[0]["t"], flown[0]["theta"], math.pi / 2)
    for c in flown:
        daemon.add(c["t"], c["theta"])
    plant, loop = plant_of(cfg, False, "model"), loop_of(cfg)
    tr = cfg.control.trajectory
    gains = {name: float(getattr(tr, name)) for name in PARAMS_TRAJECTORY}
    d, b = daemon.metrics(), step_metrics(gains, plant, loop, 90.0, trajectory=tr)
    for key in ("rise_time_s", "settling_time_s", "peak_deg"):
        assert b[key] == pytest.approx(d[key], rel=0.10), (key, b[key], d[key])
    assert b["overshoot_pct"] == pytest.approx(d["overshoot_pct"], abs=0.5)


@pytest.mark.parametrize("mode", ["pid", "trajectory"])
def test_batch_predicts_the_daemons_step_on_the_gyro(mode: str) -> None:
    """A device that sends its rate (`[sim] send_rate`, the cycle flying on the
    gyro and the fused angle): the tune's batch simulates that estimator, and
    predicts the daemon's 0→90° from rest within 10 % (rise, settling, peak), its
    overshoot within 0.5 points. (With the fit's estimator it predicted the
    trajectory mode's settling 4 % long and its peak 0.6° high.)"""
    from rigd.cli.tune import loop_of, plant_of
    from rigd.core.experiments import StepFromRest
    from rigd.core.sink import MemorySink
    from rigd.tune.tuner import PARAMS, PARAMS_TRAJECTORY, step_metrics

    model = ModelConfig.of_plant(RigConfig().sim.plant).model_dump()
    cfg = RigConfig.model_validate(
        {"control": {"mode": mode}, "model": model, "sim": {"send_rate": True}}
    )
    sink = MemorySink()
    exp = StepFromRest(90.0, hold_s=2.0, max_wait_s=40.0)
    run_virtual(cfg, None, None, sink, experiment=exp)
    assert exp.stepped_at is not None
    flown = [c for c in sink.cycles if c["t"] >= exp.stepped_at and c["state"] == "RUN"]
    assert all("omega_fit" in c for c in flown)  # the gyro flew
    daemon = StepTracker(flown[0]["t"], flown[0]["theta"], math.pi / 2)
    for c in flown:
        daemon.add(c["t"], c["theta"])
    plant, loop = plant_of(cfg, False, "model"), loop_of(cfg)
    assert loop.gyro
    trajectory = cfg.control.trajectory if mode == "trajectory" else None
    section = trajectory or cfg.control
    names = PARAMS_TRAJECTORY if trajectory else PARAMS
    gains = {name: float(getattr(section, name)) for name in names}
    d, b = daemon.metrics(), step_metrics(gains, plant, loop, 90.0, trajectory=trajectory)
    for key in ("rise_time_s", "settling_time_s", "peak_deg"):
        assert b[key] == pytest.approx(d[key], rel=0.10), (key, b[key], d[key])
    assert b["overshoot_pct"] == pytest.approx(d["overshoot_pct"], abs=0.5)


@pytest.mark.long(57)
def test_the_trajectory_modes_tune_meets_its_goals_and_is_no_lottery() -> None:
    """`rigd tune` in the trajectory mode (4 restarts, about 90 s on 2 cores) on the
    seed's beam: a second restart confirms the best (within 5 %), and the chosen
    gains' predicted 0→90° step settles in ≤ 0.45 s with ≤ 1 % overshoot."""
    from rigd.cli.tune import loop_of, plant_of, scenario_of
    from rigd.tune.search import tune
    from rigd.tune.tuner import step_metrics

    model = ModelConfig.of_plant(RigConfig().sim.plant).model_dump()
    cfg = RigConfig.model_validate({"control": {"mode": "trajectory"}, "model": model})
    plant, loop = plant_of(cfg, False, "model"), loop_of(cfg)
    result = tune(plant, loop, scenario_of(cfg, 2.0), restarts=4, jobs=1)
    assert result.confirmed, result.report()
    after = step_metrics(result.gains, plant, loop, trajectory=cfg.control.trajectory)
    assert after["settling_time_s"] <= 0.45 and after["overshoot_pct"] <= 1.0, after


@pytest.mark.parametrize("frame_type", ["orient8", "orient16"])
def test_the_tuned_step_on_the_simulated_clock_meets_the_tunes_prediction(
    tmp_path: Path, frame_type: str
) -> None:
    """The gains `rigd tune` chose (config/sim-tuned.toml), flown as `rigd experiment
    step-from-rest` by the daemon's runner against the simulated rig on the simulated
    clock, measured by `rigd replay`'s step metrics: inside the tune's predicted range
    for a frame 0 to 1 period old (the fixed-rate loop's phase to the frames), with
    its runs through the sensor's noise. Rise within three periods of it, settling no
    later than three periods after it, overshoot within one ORIENT8 step. Here the
    host cannot move the result: the same every run (the pty run is judged on the
    delay it measured, tests/test_e2e_pty.py)."""
    path = ROOT / "config" / "sim-tuned.toml"
    text = path.read_text().replace('frame_type = "orient8"', f'frame_type = "{frame_type}"')
    toml = tmp_path / "tuned.toml"
    toml.write_text(text)
    cfg = load(toml)
    assert cfg.serial.frame_type == frame_type
    run = tmp_path / "step.mcap"
    sink = McapSink(run, run_metadata(cfg, "virtual", WALL0, None), WALL0, block_when_full=True)
    exp = StepFromRest(90.0, hold_s=3.0)
    runner, _ = run_virtual(cfg.model_copy(update={"control": cfg.control.model_copy(
        update={"profile": []})}), None, None, sink, experiment=exp)  # fmt: skip
    assert runner.state.value == "DONE" and runner.cycle.snapshot.fault is None
    steps = to_dict(summarize_run(run))["control"]["steps"]
    (step,) = [s for s in steps if not s["landing"] and s["target_deg"] == 90.0]
    lo, hi, first_entry = stepcheck.predicted_range(cfg, str(toml), (0, 1))
    assert not stepcheck.misses(step, lo, hi, first_entry), (step, lo, hi)


def test_the_scenarios_variants_are_the_models_the_tune_judges() -> None:
    """`Scenario.variants` is the robust set both the objective and `models_range`
    fly: a set of one model (the motor lag ×1.4) gives that model's step as the
    range, and the objective's cost moves with the set."""
    from dataclasses import replace

    from rigd.cli.tune import loop_of, plant_of
    from rigd.tune.objective import cost
    from rigd.tune.tuner import PARAMS, Scenario, models_range, step_metrics

    cfg = RigConfig()
    plant, loop = plant_of(cfg, True, "defaults"), loop_of(cfg)
    gains = {p: float(getattr(cfg.control, p)) for p in PARAMS}
    slow = (("motor_tau_s", 1.4, 1.4),)
    lagged = replace(plant, motor_tau_s=1.4 * plant.motor_tau_s)
    one = step_metrics(gains, lagged, loop, draws=1)["overshoot_pct"]
    assert models_range(gains, plant, loop, variants=slow)["overshoot_pct"] == (one, one)
    x = np.array([[gains[p] for p in PARAMS]])
    default, harsh = Scenario(), Scenario(variants=slow)
    assert cost(x, plant, loop, default)[0] != cost(x, plant, loop, harsh)[0]


def test_each_mode_tunes_on_its_own_robust_set() -> None:
    """The pid mode's robust set is the measured one (the hover ratio's parts ±5 %,
    the motor lag up to ×1.4), the trajectory mode's every parameter ±20 %; a
    scenario's own set wins, and `models_range` without one flies the mode's."""
    from rigd.cli.tune import loop_of, plant_of
    from rigd.config import TrajectoryConfig
    from rigd.tune.tuner import PARAMS, VARIANTS, VARIANTS_PID, Scenario, models_range

    pid, trajectory = Scenario(), Scenario(trajectory=TrajectoryConfig())
    assert pid.robust_set == VARIANTS_PID and trajectory.robust_set == VARIANTS
    assert Scenario(variants=VARIANTS).robust_set == VARIANTS
    hover = {name: (down, up) for name, down, up in VARIANTS_PID}
    assert hover["mgl_nm"] == hover["thrust_nm"] == (0.95, 1.05)
    cfg = RigConfig()
    plant, loop = plant_of(cfg, True, "defaults"), loop_of(cfg)
    gains = {p: float(getattr(cfg.control, p)) for p in PARAMS}
    default = models_range(gains, plant, loop)
    assert default == models_range(gains, plant, loop, variants=VARIANTS_PID)
    assert default != models_range(gains, plant, loop, variants=VARIANTS)


def test_tune_warns_when_its_gains_miss_the_goals() -> None:
    """`rigd tune` says so when the gains it prints are predicted to miss the nominal
    bound (the seed's own gains: ≈ 12 %), and says nothing when they meet it."""
    from rigd.cli.tune import loop_of, missed_goals, plant_of
    from rigd.tune.tuner import PARAMS, Scenario, step_metrics

    cfg = RigConfig()
    plant, loop = plant_of(cfg, True, "defaults"), loop_of(cfg)
    seed = step_metrics({p: float(getattr(cfg.control, p)) for p in PARAMS}, plant, loop)
    (line,) = missed_goals(seed, Scenario())
    assert line.startswith("rigd tune: warning:") and "bound 2 %" in line, line
    tuned = load(ROOT / "config" / "sim-tuned.toml").control
    good = step_metrics({p: float(getattr(tuned, p)) for p in PARAMS}, plant, loop)
    assert good["overshoot_pct"] <= 2.0 and missed_goals(good, Scenario()) == []
    assert missed_goals({"settling_time_s": None, "overshoot_pct": 0.5}, Scenario())
