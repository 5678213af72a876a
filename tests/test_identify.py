"""Free-swing identification recovers the simulated beam."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from rigd.cli import main
from rigd.config import RigConfig
from rigd.experiments import FreeSwing
from rigd.identify.freeswing import identify
from rigd.identify.fromlog import free_swing
from rigd.mcaplog import McapSink, run_metadata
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
