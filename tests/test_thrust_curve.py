"""A real propeller: thrust = F_max·((1 − k)·u + k·u²) (PX4's THR_MDL_FAC). The
staircase identifies k and F_max, the cycle commands thrust through the curve's
inverse, and the tune's batch predicts what the daemon flies on such a stand."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rigd.cli import main
from rigd.config import ModelConfig, RigConfig, load
from rigd.core.beam import curve, throttle_for
from rigd.core.experiments import StepFromRest
from rigd.core.sink import MemorySink
from rigd.recording.mcapfile import McapSink, run_metadata
from rigd.recording.steps import StepTracker
from rigd.sim.virtual import run_virtual

WALL0 = 1_765_500_000 * 10**9
K_REAL = 0.65  # ArduPilot's MOT_THST_EXPO default


def test_the_throttle_for_a_thrust_inverts_the_curve() -> None:
    """f(f⁻¹(T)) = T to rounding over the whole range, for a linear propeller, a
    real one and a near-square one; without a curve the throttle is the thrust."""
    share = np.linspace(0.0, 1.0, 10_001)
    for k in (0.0, 0.3, K_REAL, 0.95):
        u = throttle_for(k, share, np.sqrt)
        assert np.max(np.abs(curve(k, u) - share)) < 1e-15
        assert np.all(np.diff(u) > 0) and u[0] == 0.0 and u[-1] == pytest.approx(1.0, abs=1e-15)
    assert np.array_equal(throttle_for(0.0, share, np.sqrt), share)
    assert throttle_for(None, 0.25, math.sqrt) == 0.25
    # the hover throttle of the seed's beam (0.097 of full thrust) on a real propeller
    assert throttle_for(K_REAL, 0.097, math.sqrt) == pytest.approx(0.2016, abs=1e-4)


def _stand(thrust_k: float, model_k: float | None, **control: Any) -> RigConfig:
    """The seed's beam with the curve ``thrust_k``, and its [model] as identified
    (with ``model_k`` as its curve; None: no [model])."""
    data: dict[str, Any] = {"sim": {"plant": {"thrust_k": thrust_k}}, "control": control}
    if model_k is not None:
        plant = RigConfig.model_validate(data).sim.plant
        data["model"] = {**ModelConfig.of_plant(plant).model_dump(), "thrust_k": model_k}
    return RigConfig.model_validate(data)


@pytest.mark.parametrize("thrust_k", [0.0, K_REAL])
def test_the_staircase_identifies_the_thrust_curve(
    tmp_path: Path, thrust_k: float, capsys: pytest.CaptureFixture[str]
) -> None:
    """`rigd experiment staircase --gains config` (the seed's gains, tuned on this
    beam: seven angles to 150°, 6 s each) on the seed's beam,
    the [model] of the scale and tape measure known, then `rigd identify --write`:
    F_max within 3 % and k within 0.05 of the simulator's, each within two of its
    reported standard errors; on a linear propeller the curve is not significant
    and k is written as 0."""
    from rigd.cli.experiment import build_parser, plan
    from rigd.identify import staircase

    control, _, duration = plan(build_parser().parse_args(["staircase", "--gains", "config"]))
    cfg = _stand(thrust_k, thrust_k, **control)
    path = tmp_path / "stairs.mcap"
    meta = run_metadata(cfg, "virtual", WALL0, duration, "staircase")
    run_virtual(cfg, duration, None, McapSink(path, meta, WALL0, block_when_full=True))
    res = staircase.identify(staircase.plateaus(path))
    p = cfg.sim.plant
    true_share = p.mass_kg * p.g_m_s2 * p.l_m_m / (p.f_max_n * p.l_t_m)
    assert res["plateaus"] == 7
    assert res["hover_share"] == pytest.approx(true_share, rel=0.03)
    assert abs(res["hover_share"] - true_share) <= 2 * res["hover_share_sigma"]
    assert abs(res["curve_k"] - thrust_k) <= min(0.05, 2 * res["curve_k_sigma"])
    assert res["curve_significant"] == (thrust_k > 0)
    toml = tmp_path / "rig.toml"
    model = {k: v for k, v in cfg.model.model_dump().items() if v is not None}  # type: ignore[union-attr]
    toml.write_text(
        "[model]\n" + "".join(f"{k} = {v}\n" for k, v in model.items() if k != "thrust_k")
    )
    assert main(["identify", str(path), "--write", str(toml)]) == 0, capsys.readouterr().err
    written = load(toml).model
    assert written is not None
    assert written.f_max_n == pytest.approx(p.f_max_n, rel=0.03)
    assert written.thrust_k == pytest.approx(thrust_k, abs=0.05)
    assert (written.thrust_k == 0.0) == (thrust_k == 0.0)


def _flown_and_predicted(cfg: RigConfig) -> tuple[dict[str, Any], dict[str, Any]]:
    """The 0→90° step from rest the daemon flies on the simulated rig (the
    simulated clock) and the tune's prediction of it on the config's [model]."""
    from rigd.cli.tune import loop_of, plant_of
    from rigd.tune.tuner import PARAMS, PARAMS_TRAJECTORY, step_metrics

    sink = MemorySink()
    exp = StepFromRest(90.0, hold_s=2.0, max_wait_s=40.0)
    run_virtual(cfg, None, None, sink, experiment=exp)
    assert exp.stepped_at is not None
    flown = [c for c in sink.cycles if c["t"] >= exp.stepped_at and c["state"] == "RUN"]
    daemon = StepTracker(flown[0]["t"], flown[0]["theta"], math.pi / 2)
    for c in flown:
        daemon.add(c["t"], c["theta"])
    plant, loop = plant_of(cfg, False, "model"), loop_of(cfg)
    c = cfg.control
    if c.mode == "trajectory":
        gains = {name: float(getattr(c.trajectory, name)) for name in PARAMS_TRAJECTORY}
        return daemon.metrics(), step_metrics(gains, plant, loop, trajectory=c.trajectory)
    return daemon.metrics(), step_metrics({p: float(getattr(c, p)) for p in PARAMS}, plant, loop)


def test_the_pid_modes_step_on_a_real_propeller_is_the_one_predicted() -> None:
    """The pid mode's default gains, 0→90° on the seed's beam with k = 0.65: the
    cycle commands thrust through the curve's inverse, so the daemon flies the
    tune's prediction (rise within a period, peak within 1°), and the same step as
    on a linear propeller (peak within 1°). With the curve left out of [model]
    (k = 0, the thrust a linear staircase fit would give) the same flight misses
    the prediction by degrees."""
    flown, predicted = _flown_and_predicted(_stand(K_REAL, K_REAL))
    assert flown["rise_time_s"] == pytest.approx(predicted["rise_time_s"], abs=0.006)
    assert flown["peak_deg"] == pytest.approx(predicted["peak_deg"], abs=1.0)
    linear, _ = _flown_and_predicted(_stand(0.0, 0.0))
    assert flown["peak_deg"] == pytest.approx(linear["peak_deg"], abs=1.0)
    unaware, believed = _flown_and_predicted(_stand(K_REAL, 0.0))
    assert abs(unaware["peak_deg"] - believed["peak_deg"]) > 5.0


def test_the_trajectory_modes_step_on_a_real_propeller_is_the_one_predicted() -> None:
    """The trajectory mode's default gains, 0→90° on the seed's beam with k = 0.65
    and its [model], ORIENT16 (ORIENT8's 0.45° steps are 0.7 points of overshoot
    here): the pilot flies the curve, so the tune's prediction of rise, settling and
    peak is within 10 % of what the daemon flew, overshoot within 0.5 points.

    The pilot's floor is 0.07: low down a throttle gives less thrust on the curve,
    f(0.07) = 0.027 of full, about what the default floor gives a linear propeller
    (0.035). At the default the PID has a third of that room to brake in, and the
    step depends on the frame's phase: 7.5 % predicted a frame late, 1.0 % flown."""
    cfg = _stand(K_REAL, K_REAL, mode="trajectory", trajectory={"floor": 0.07})
    cfg = cfg.model_copy(
        update={"serial": cfg.serial.model_copy(update={"frame_type": "orient16"})}
    )
    flown, predicted = _flown_and_predicted(cfg)
    for key in ("rise_time_s", "settling_time_s", "peak_deg"):
        assert predicted[key] == pytest.approx(flown[key], rel=0.10), (key, predicted, flown)
    assert predicted["overshoot_pct"] == pytest.approx(flown["overshoot_pct"], abs=0.5)
