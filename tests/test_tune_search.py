"""The gain search is not a lottery: restarts, their agreement, and its report."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from rigd.cli.tune import loop_of, plant_of
from rigd.config import RigConfig
from rigd.tune.objective import cost
from rigd.tune.search import Restart, TuneResult, groups_of, tune
from rigd.tune.tuner import SEARCH, Scenario, gains_of, step_metrics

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


@pytest.mark.long(110)
def test_seeds_agree_with_a_reduced_budget() -> None:
    """Three seeds, each with two restarts of 45 generations instead of eight of 30
    (about 35 s each, in one process): the tuned gains' predicted 0→90° settling
    spreads by at most 5 %, with the overshoot bound held. (Measured when the pid
    mode's robust set was ±20 % on every parameter, bounded at 6 %:) since the tune
    bounds the overshoot on those models, two restarts of 30 generations end 5.2 % apart
    (0.58, 0.60, 0.61 s), four of 20 are a lottery (0.60–0.85 s); two of 45 give
    0.60–0.62 s, and rigd tune's own eight of 30 0.595–0.60 s. Today's search before
    issue 14 (differential evolution over the raw gains, stepped penalties, 60
    generations) gave 0.565, 0.34 and 0.705 s on seeds 1–3 of this model, the
    second on gains that failed the robustness check (its cost 60, a penalty)."""
    settling, overshoot = [], []
    # jobs=1 in these searches: xdist runs a test on each core already, and the
    # grouping of restarts changes only the speed (the test above).
    for seed in (1, 2, 3):
        found = tune(PLANT, LOOP, seed=seed, restarts=2, maxiter=45, jobs=1)
        m = step_metrics(found.gains, PLANT, LOOP)
        settling.append(m["settling_time_s"])
        overshoot.append(m["overshoot_pct"])
    assert max(settling) <= 1.05 * min(settling), settling
    assert max(overshoot) <= 2.0, overshoot


def test_a_bounded_cost_is_exact_within_its_bound_and_a_lower_bound_past_it() -> None:
    """With a bound per candidate, a candidate within it gets its exact cost; one past
    it, a value between its bound and its cost (its flight ended when it was
    decided), whatever the others' bounds."""
    rng = np.random.default_rng(4)
    box = np.log([(lo, hi) for _, lo, hi in SEARCH])
    x = gains_of(box[:, 0] + rng.random((40, len(SEARCH))) * np.diff(box).T, PLANT)
    exact = cost(x, PLANT, LOOP, Scenario())
    bound = exact * rng.uniform(0.2, 1.5, exact.size)
    got = cost(x, PLANT, LOOP, Scenario(), bound)
    within = exact <= bound
    assert 5 < np.count_nonzero(~within) < 35
    assert np.array_equal(got[within], exact[within])
    assert np.all(got[~within] > bound[~within]) and np.all(got[~within] <= exact[~within])


@pytest.mark.long(15)
def test_dropping_lost_trials_leaves_the_search_as_it_was() -> None:
    """A trial is bounded by its parent's cost, the only comparison the search makes
    with it: every restart ends with the gains, cost and generations of the plain
    search, bit for bit, in both modes (a short search: 36 candidates, 4 + 3
    generations)."""
    kw = {"seed": 5, "restarts": 1, "maxiter": 4, "polish_iter": 3, "popsize": 6, "jobs": 1}
    for sc in (Scenario(), Scenario(trajectory=CFG.control.trajectory)):
        fast = tune(PLANT, LOOP, sc, reject_early=True, **kw)
        assert fast == tune(PLANT, LOOP, sc, reject_early=False, **kw)


def test_restarts_run_in_lockstep_groups_of_at_most_four() -> None:
    """A group is one process and one batch: at least one group a job, none over
    four restarts; consecutive seeds, every seed once."""
    seeds = list(range(8))
    assert groups_of(seeds, 2) == [[0, 1, 2, 3], [4, 5, 6, 7]]
    assert groups_of(seeds, 1) == [[0, 1, 2, 3], [4, 5, 6, 7]]
    assert groups_of(seeds, 4) == [[0, 1], [2, 3], [4, 5], [6, 7]]
    assert groups_of(seeds[:3], 8) == [[0], [1], [2]]


@pytest.mark.long(109)
def test_the_light_beam_tunes_alike_from_two_seeds() -> None:
    """The light beam of bench/tune_reliability.py (J ×0.75, thrust ÷0.75, 20 ms
    motor lag), seeds 6 and 10, the default search: the predicted settling within
    5 %, the overshoot bound held. That beam has two basins of the gains 1–4 %
    apart in cost; with four restarts (the search before they ran in lockstep),
    all four of seed 10 ended in the worse one: 0.445 and 0.48 s, 7.9 %. Eight
    restarts in two lockstep groups (about the time four took) settle 0.445 and
    0.46 s. About two minutes, in one process."""
    light = replace(
        PLANT, j_kgm2=PLANT.j_kgm2 * 0.75, thrust_nm=PLANT.thrust_nm / 0.75, motor_tau_s=0.02
    )
    runs = [
        step_metrics(tune(light, LOOP, seed=seed, jobs=1).gains, light, LOOP) for seed in (6, 10)
    ]
    settling = [m["settling_time_s"] for m in runs]
    assert max(settling) <= 1.05 * min(settling), settling
    assert max(m["overshoot_pct"] for m in runs) <= 2.0, runs
