"""The chain from a new stand to flying gains, on the suite's drawn stands: the
code path of bench/population_chain.py (which runs it on twenty, with the full
search budget), here with a small budget.

What a builder knows is a scale, a tape measure and a datasheet (F_max 30 %
off); the free swing, the staircase and the steps each fly what the ones before
them found, `identify` writes each into rig.toml, `rigd tune` tunes, and the
tuned step is flown and measured on the simulator's true angle.

This asserts what the chain holds on every stand today: the experiments end
without FAULT and within 10° of their highest setpoint, J, F_max and the thrust
curve are found (J within 2 %, F_max within 5 %, k within 0.05), the stand's
limit is a real step, and the tuned step flies without FAULT: on the stand's
ideal-device twin (the same beam, its attitude the truth plus noise) with
≤ 2 % overshoot and inside the range predicted for it (the model without the
IMU's sensor lag), and through the stand's own
IMU with less than 10 %. The issue's further goals (the motor lag within 20 %,
≤ 2 % through the IMU, settling within 2× the limit, uncertainties that cover)
are the bench's to measure: they do not hold yet
(docs/stands.md, "The chain on the population")."""

from __future__ import annotations

import importlib.util
import math
import sys
from types import ModuleType

import pytest
from test_population import SUITE_STANDS

from conftest import ROOT


def _bench() -> ModuleType:
    path = ROOT / "bench" / "population_chain.py"
    spec = importlib.util.spec_from_file_location("population_chain", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("population_chain", module)
    spec.loader.exec_module(module)
    return module


@pytest.mark.long(60)
@pytest.mark.parametrize("seed", SUITE_STANDS)
def test_the_chain_on_a_drawn_stand(seed: int) -> None:
    bench = _bench()
    # three restarts: with two, stand 2's search (its motor lag read 55.3 ms, not
    # 55.6) ended on gains predicted at 3.4 % overshoot, 3.56 s; three find 1.44 %,
    # 1.25 s (the bench's 4 × 20 flies all three twins within 2 %)
    r = bench.chain(seed, restarts=3, maxiter=8)
    assert "identify_error" not in r, r.get("identify_error")
    for kind, flight in r["experiments"].items():
        assert flight["faults"] == [], (kind, flight)
    assert r["experiments"]["staircase"]["true_peak_deg"] < 100.0
    assert r["experiments"]["steps"]["true_peak_deg"] < 100.0
    judged = bench.judge(r)
    within = judged["within_tolerance"]
    assert within["j_kgm2"] and within["f_max_n"] and within["thrust_k"], r["identified"]
    step, twin = r["step"], r["step_ideal"]
    assert step["faults"] == [] and step["flown"]["overshoot_pct"] < 10.0, step
    assert twin["faults"] == [] and twin["flown"]["overshoot_pct"] <= 2.0, twin
    predicted = r["tune"]["predicted_range_ideal"]  # without the IMU's [model] sensor_lag_s
    assert judged["overshoot_in_range_ideal"] and judged["settling_in_range_ideal"], (
        twin,
        predicted,
    )
    assert 0.1 < r["limit"]["settling_s"] < math.inf


def test_the_trajectory_modes_step_is_judged_on_the_same_criteria() -> None:
    """bench/population_chain.py --modes pid trajectory: the trajectory mode's
    flown steps are judged against its own predicted range and the stand's limit,
    apart from the pid mode's, and counted in the summary."""
    bench = _bench()
    fast = {"rise_time_s": 0.2, "settling_time_s": 0.4, "overshoot_pct": 0.5}
    predicted = {"rise_time_s": [0.2, 0.2], "settling_time_s": [0.38, 0.41]}
    predicted["overshoot_pct"] = [0.4, 0.6]
    tune = {"predicted_range": predicted, "predicted_range_ideal": predicted}
    r = {
        "seed": 0,
        "experiments": {},
        "truth": {},
        "limit": {"settling_s": 0.25},
        "tune": tune,
        "step": {"flown": {**fast, "settling_time_s": 1.0}},  # the pid mode: 4× the limit
        "trajectory": {
            "tune": tune,
            "step": {"flown": fast},
            "step_ideal": {"flown": {**fast, "overshoot_pct": 3.0}},
        },
    }
    r["judged"] = judged = bench.judge(r)
    assert judged["settling_le_2x_limit_trajectory"] and not judged["settling_le_2x_limit"]
    assert judged["overshoot_in_range_trajectory"] and judged["settling_in_range_trajectory"]
    assert judged["overshoot_le_2pct_trajectory"]
    assert not judged["overshoot_le_2pct_trajectory_ideal"]
    meeting = bench.summary([r])["meeting"]
    assert meeting["settling_le_2x_limit_trajectory"] == 1
    assert (
        meeting["settling_le_2x_limit"] == 0 and meeting["overshoot_le_2pct_trajectory_ideal"] == 0
    )
