"""Free-swing identification recovers the simulated beam."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from rigd.cli import main
from rigd.config import ModelConfig, RigConfig
from rigd.core.experiments import FreeSwing
from rigd.identify.freeswing import identify
from rigd.identify.fromlog import free_swing
from rigd.recording.mcapfile import McapSink, run_metadata
from rigd.sim.virtual import run_virtual

WALL0 = 1_765_500_000 * 10**9


@pytest.fixture(scope="module")
def swing_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`rigd experiment free-swing` on the simulated seed rig (ORIENT8, noise on),
    on the simulated clock: lift to 40°, hold, release, 40 s of swing."""
    cfg = RigConfig.model_validate({"control": {"setpoint_deg": 40.0}})
    path = tmp_path_factory.mktemp("swing") / "swing.mcap"
    sink = McapSink(path, run_metadata(cfg, "virtual", WALL0, None), WALL0, block_when_full=True)
    run_virtual(cfg, None, None, sink, experiment=FreeSwing(40.0, 2.0, max_swing_s=40.0))
    return path


def test_free_swing_of_a_heavy_beam(tmp_path: Path) -> None:
    """A drawn stand with a 0.41 kg beam (J = 0.033 kg·m², six times the seed's):
    its damping is outside the range the seed's beam suggested (the fit's bound
    held k ≤ 5e-3 N·m·s, and the fit raised "initial guess outside bounds"); it
    is fitted: J within 1 %, k_v within 10 %."""
    from rigd.sim import population

    stand = population.draw(3).apply(RigConfig())
    cfg = stand.model_validate(
        {**stand.model_dump(), "control": {**stand.control.model_dump(), "setpoint_deg": 40.0}}
    )
    path = tmp_path / "swing.mcap"
    sink = McapSink(path, run_metadata(cfg, "virtual", WALL0, None), WALL0, block_when_full=True)
    run_virtual(cfg, None, None, sink, experiment=FreeSwing(40.0, 2.0, max_swing_s=40.0))
    true = cfg.sim.plant
    res = identify(free_swing(path), true.mass_kg, true.l_m_m, true.g_m_s2)
    assert true.k_v > 4e-3  # near the old bound: its envelope fit's start was past it
    assert res["j_kgm2"] == pytest.approx(true.j_kgm2, rel=0.01)
    assert res["best"].k_v == pytest.approx(true.k_v, rel=0.10)


def test_free_swing_identifies_j_kv_ka(swing_log: Path) -> None:
    """J within 2 %, k_v and k_a within 10 % of the simulator's true values (the
    better of the two fits)."""
    true = RigConfig().sim.plant
    res = identify(free_swing(swing_log), true.mass_kg, true.l_m_m, true.g_m_s2)
    assert res["j_kgm2"] == pytest.approx(true.j_kgm2, rel=0.02)
    best = res["best"]
    assert best.k_v == pytest.approx(true.k_v, rel=0.10)
    assert best.k_a == pytest.approx(true.k_a, rel=0.10)
    assert best.r2 > 0.99 and math.degrees(best.rms_rad) < 1.0
    assert {f.method for f in res["fits"]} == {"envelope (seed)", "direct trajectory fit"}


def test_cli_prints_a_model_block(
    swing_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`rigd identify` prints both fits and a [model] block ready to paste, and
    plots the swing against the models."""
    png = tmp_path / "swing.png"
    args = ["identify", str(swing_log), "--mass-kg", "0.181", "--l-m-m", "0.13882"]
    assert main([*args, "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    assert "[model]" in out and "j_kgm2 =" in out and "better fit:" in out
    assert png.stat().st_size > 20_000


def test_cli_refuses_a_log_without_a_swing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A log with neither a swing nor a staircase in it: one line, exit 2."""
    cfg = RigConfig()
    path = tmp_path / "run.mcap"
    run_virtual(cfg, 3.0, None, McapSink(path, run_metadata(cfg, "v", WALL0, 3.0), WALL0))
    assert main(["identify", str(path), "--mass-kg", "0.2", "--l-m-m", "0.1"]) == 2
    assert "plateaus" in capsys.readouterr().err


def test_staircase_identifies_the_hover_gain(tmp_path: Path) -> None:
    """`rigd experiment staircase` on the simulated rig: the fitted K of
    u = u0 + K·sin θ is m·g·l_m/(F_max·l_T) within 3 %, u0 ≈ 0."""
    from rigd.identify import staircase

    angles = [30.0, 60.0, 90.0, 120.0, 150.0]
    profile = [{"t_s": 4.0 * k, "setpoint_deg": a} for k, a in enumerate(angles)]
    cfg = RigConfig.model_validate({"control": {"profile": profile}})
    path = tmp_path / "stairs.mcap"
    sink = McapSink(path, run_metadata(cfg, "virtual", WALL0, 26.0), WALL0, block_when_full=True)
    run_virtual(cfg, 4.0 * len(angles) + 6.0, None, sink)
    res = staircase.identify(staircase.plateaus(path))
    p = cfg.sim.plant
    true_k = p.mass_kg * p.g_m_s2 * p.l_m_m / (p.f_max_n * p.l_t_m)
    assert res["plateaus"] == len(angles)
    assert res["hover_gain"] == pytest.approx(true_k, rel=0.03)
    assert abs(res["u0"]) < 0.005 and res["r2"] > 0.99
    assert main(["identify", str(path)]) == 0


def steps_log(path: Path, tau_s: float) -> Path:
    """`rigd experiment steps` (30° to 60°, 90°, 120° and back, 2.5 s each) on the
    simulated rig with a motor lag of ``tau_s``, on the simulated clock."""
    from rigd.cli.experiment import build_parser, plan

    args = build_parser().parse_args(["steps", "--angles-deg", "30,60,90,120", "--dwell-s", "2.5"])
    control, _, duration = plan(args)
    cfg = RigConfig.model_validate({"control": control, "sim": {"plant": {"motor_tau_s": tau_s}}})
    meta = run_metadata(cfg, "virtual", WALL0, duration, "steps")
    run_virtual(cfg, duration, None, McapSink(path, meta, WALL0, block_when_full=True))
    return path


@pytest.mark.parametrize("tau_s", [0.015, 0.05])
def test_steps_identify_the_motor_lag(tmp_path: Path, tau_s: float) -> None:
    """With the beam known, the first-order motor lag fitted to the steps is
    within 10 % of the simulator's, and the model follows the frames to ~noise."""
    from rigd.identify import motorlag

    plant = motorlag.known_beam(ModelConfig.of_plant(RigConfig().sim.plant))
    windows, skipped = motorlag.step_windows(steps_log(tmp_path / "steps.mcap", tau_s))
    res = motorlag.identify(plant, windows)
    assert res["steps"] >= 6 and skipped == {"not in RUN": 1}  # the landing
    assert res["motor_tau_s"] == pytest.approx(tau_s, rel=0.10)
    assert math.degrees(res["rms_rad"]) < 0.5 and res["r2"] > 0.999


def _steps_on(
    tmp_path: Path, sim: dict[str, object], stand: int | None = None
) -> tuple[dict[str, object], float]:
    """`rigd identify`'s motor lag from steps on the seed's beam (or drawn ``stand``),
    the beam known exactly, with ``sim`` over its [sim]; and the true lag."""
    from rigd.cli.experiment import build_parser, plan
    from rigd.identify import motorlag
    from rigd.sim import population

    args = build_parser().parse_args(["steps", "--angles-deg", "30,60,90,120", "--dwell-s", "2.5"])
    control, _, duration = plan(args)
    cfg = RigConfig.model_validate({"control": control})
    if stand is not None:
        cfg = population.draw(stand).apply(cfg)
    data = cfg.model_dump()
    data["sim"] = {**data["sim"], **sim}
    cfg = RigConfig.model_validate(data)
    path = tmp_path / "steps.mcap"
    meta = run_metadata(cfg, "virtual", WALL0, duration, "steps")
    run_virtual(cfg, duration, None, McapSink(path, meta, WALL0, block_when_full=True))
    plant = motorlag.known_beam(ModelConfig.of_plant(cfg.sim.plant))
    return motorlag.identify(plant, motorlag.step_windows(path)[0]), cfg.sim.plant.motor_tau_s


@pytest.mark.long(20)
def test_the_motor_lag_over_usb_is_timed_by_the_mcu_and_owns_up_to_the_link(
    tmp_path: Path,
) -> None:
    """Drawn stand 14 (USB-CDC, the host's latency 0.23 ms ± 50 %) on its ideal
    device: the frames are timed by the MCU's clock, not by their arrival, and the
    commands' unseen way to the device is in the error. The truth is within 2σ
    (timed by arrival, with the fit's error alone: 21.5 ± 0.18 ms for 20.5, 5σ
    off); the link's spread is measured."""
    res, true_tau = _steps_on(tmp_path, {"device": "ideal"}, stand=14)
    assert 0.1e-3 < res["link_s"] < 3e-3, res["link_s"]
    assert abs(res["motor_tau_s"] - true_tau) <= 2.0 * res["motor_tau_sigma"], res
    assert res["direction_spread_s"] < 0.05 * true_tau, res  # up and down agree


@pytest.mark.long(18)
def test_steps_up_and_down_through_an_imu_beside_the_motor_disagree_and_the_error_says_so(
    tmp_path: Path,
) -> None:
    """The seed's IMU beside the motor reads the beam's own acceleration: the steps
    up and the steps down give lags further apart than their errors, and the
    reported error includes that spread."""
    res, _ = _steps_on(tmp_path, {"device": "imu"})
    gap = abs(res["motor_tau_up_s"] - res["motor_tau_down_s"])
    assert res["direction_spread_s"] > 0.0 and gap > 3e-3, res
    assert res["motor_tau_sigma"] >= res["direction_spread_s"], res


RIG_TOML = """\
# my stand
[serial]
port = "sim"

[model]
mass_kg = 0.181     # scale
l_m_m = 0.13882     # balance point
l_t_m = 0.254       # tape measure
f_max_n = 8.0       # datasheet guess
"""


@pytest.mark.long(32)
def test_identify_write_fills_the_model_step_by_step(
    swing_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Free swing, staircase, steps, each with `--write rig.toml`: the file keeps
    its comments, stays valid, and ends with a model `rigd tune` accepts, close
    to the simulator's beam."""
    from rigd.config import load

    toml = tmp_path / "rig.toml"
    toml.write_text(RIG_TOML)
    angles = [30.0, 60.0, 90.0, 120.0, 150.0]
    profile = [{"t_s": 4.0 * k, "setpoint_deg": a} for k, a in enumerate(angles)]
    cfg = RigConfig.model_validate({"control": {"profile": profile}})
    stairs = tmp_path / "stairs.mcap"
    meta = run_metadata(cfg, "virtual", WALL0, 26.0, "staircase")
    run_virtual(cfg, 26.0, None, McapSink(stairs, meta, WALL0, block_when_full=True))
    steps = steps_log(tmp_path / "steps.mcap", 0.03)
    for log in (swing_log, stairs, steps):
        assert main(["identify", str(log), "--write", str(toml)]) == 0, capsys.readouterr().err
    text = toml.read_text()
    assert "# my stand" in text and "# tape measure" in text and "rigd identify steps" in text
    model, true = load(toml).model, RigConfig().sim.plant
    assert model is not None
    assert model.j_kgm2 == pytest.approx(true.j_kgm2, rel=0.02)
    assert model.f_max_n == pytest.approx(true.f_max_n, rel=0.03)
    assert model.motor_tau_s == pytest.approx(true.motor_tau_s, rel=0.15)
    # accepted by `rigd tune` (a token search: the search itself is test_tune_search's)
    assert (
        main(["tune", "--config", str(toml), "--maxiter", "1", "--restarts", "2", "--jobs", "1"])
        == 0
    )


def test_identify_write_never_leaves_an_invalid_file(
    swing_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A free swing written into a rig.toml without l_t_m and f_max_n would make
    [model] incomplete: one line naming the key, exit 2, the file untouched."""
    toml = tmp_path / "rig.toml"
    toml.write_text('[serial]\nport = "sim"\n')
    args = ["identify", str(swing_log), "--mass-kg", "0.181", "--l-m-m", "0.13882"]
    assert main([*args, "--write", str(toml)]) == 2
    err = capsys.readouterr().err
    assert "model.l_t_m" in err and len(err.strip().splitlines()) == 1
    assert toml.read_text() == '[serial]\nport = "sim"\n'


def test_a_step_window_with_a_host_stall_is_left_out() -> None:
    """A window in which the daemon ran late (the device kept an older command than
    the log shows) is not fitted; neither is one that does not start from a hold."""
    from rigd.identify.motorlag import HOLD_CYCLES, _unusable

    def rec(k: int, state: str = "RUN", late: float = 0.0) -> dict[str, object]:
        return {"t": k * 0.005, "state": state, "late": late, "frame_age": 0.004}

    start, inside = HOLD_CYCLES, 120
    good = [rec(k) for k in range(start + inside)]
    assert _unusable(good, start, inside, 0.6) == ""
    stalled = [*good[:50], rec(50, late=0.15), *good[51:]]
    assert _unusable(stalled, start, inside, 0.6) == "host stall"
    lifted = [rec(k, "LIFT") for k in range(start)] + good[start:]
    assert _unusable(lifted, start, inside, 0.6) == "not from a hold"
