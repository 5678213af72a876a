"""The gain search is not a lottery: restarts, their agreement, and its report."""

from __future__ import annotations

import pytest

from rigd.cli.tune import loop_of, plant_of
from rigd.config import RigConfig
from rigd.tune.search import Restart, TuneResult, tune
from rigd.tune.tuner import step_metrics

CFG = RigConfig()
PLANT, LOOP = plant_of(CFG, True, "defaults"), loop_of(CFG)


def result(*costs: float) -> TuneResult:
    return TuneResult(tuple(Restart(k, {}, c, 1) for k, c in enumerate(costs)))


def test_report_confirms_a_best_that_a_second_restart_reached() -> None:
    """One line with the best and how far each other restart is from it; a second
    line, a warning, only when no other restart came within 5 % of the best."""
    ok = result(0.250, 0.255, 0.40)
    assert ok.confirmed and ok.distances_pct() == pytest.approx([2.0, 60.0])
    (line,) = ok.report()
    assert "best cost 0.2500" in line and "+2.0 %" in line and "+60.0 %" in line
    lone = result(0.250, 0.30, 0.31)
    assert not lone.confirmed
    assert len(lone.report()) == 2 and "warning" in lone.report()[1]


def test_the_same_seed_gives_the_same_gains_however_many_jobs() -> None:
    """Restarts run in parallel processes; their seeds derive from the tune's seed,
    so one job or two give the same result (a short search: 2 + 2 generations)."""
    kw = {"seed": 7, "restarts": 2, "maxiter": 2, "polish_iter": 2}
    one, two = tune(PLANT, LOOP, jobs=1, **kw), tune(PLANT, LOOP, jobs=2, **kw)
    assert one == two
    assert {r.seed for r in one.restarts} == {7000, 7001}


def test_seeds_agree_with_a_reduced_budget() -> None:
    """Three seeds, each with two restarts instead of four (about 50 s each on two
    cores): the tuned gains' predicted 0→90° settling spreads by at most 5 %, with
    the overshoot bound held. Today's search before issue 14 (differential evolution
    over the raw gains, stepped penalties, 60 generations) gave 0.565, 0.34 and
    0.705 s on seeds 1–3 of this model, the second on gains that failed the
    robustness check (its cost 60, a penalty)."""
    settling, overshoot = [], []
    for seed in (1, 2, 3):
        m = step_metrics(tune(PLANT, LOOP, seed=seed, restarts=2).gains, PLANT, LOOP)
        settling.append(m["settling_time_s"])
        overshoot.append(m["overshoot_pct"])
    assert max(settling) <= 1.05 * min(settling), settling
    assert max(overshoot) <= 2.0, overshoot
