"""The gain search: independent restarts of differential evolution, and how far
they agree.

One search of a rugged objective can stop in a local optimum and not know it,
so ``rigd tune`` runs several from independent seeds and keeps the best: up to
:data:`LOCKSTEP` of them in lockstep in one process (:mod:`.lockstep`), the
groups in parallel processes, one per core. Their agreement is the tune's own measure of
its reliability: the best is *confirmed* when a second restart comes within
:data:`AGREE_PCT` of its cost.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any

import numpy as np

from rigd.tune.batch import Arr, LoopSpec
from rigd.tune.lockstep import run_lockstep
from rigd.tune.objective import cost
from rigd.tune.tuner import Plant, Scenario, gains_of

AGREE_PCT = 5.0
RESTARTS = 8
LOCKSTEP = 4  # restarts a batch at most: 288 candidates, 1.7x the throughput of 72
MAXITER = 30  # generations of the global search, each restart
POPSIZE = 12  # × 6 parameters: 72 candidates a generation
POLISH_BOX = 0.15  # the polish's half-width in log coordinates (±16 %)
POLISH_ITER = 20
POLISH_POPSIZE = 6


@dataclass(frozen=True)
class Restart:
    seed: int
    gains: dict[str, float]
    cost: float
    generations: int


@dataclass(frozen=True)
class TuneResult:
    restarts: tuple[Restart, ...]  # best first

    @property
    def best(self) -> Restart:
        return self.restarts[0]

    @property
    def gains(self) -> dict[str, float]:
        return self.best.gains

    def distances_pct(self) -> list[float]:
        """How far each other restart's cost is above the best's, in percent."""
        best = self.best.cost
        return [100.0 * (r.cost - best) / abs(best) for r in self.restarts[1:]]

    @property
    def confirmed(self) -> bool:
        d = self.distances_pct()
        return bool(d) and d[0] <= AGREE_PCT

    def report(self) -> list[str]:
        """The reliability line, and a warning line when the best is not confirmed."""
        d = ", ".join(f"+{x:.1f} %" for x in self.distances_pct()) or "none"
        lines = [
            f"search: {len(self.restarts)} independent restarts, best cost "
            f"{self.best.cost:.4f} (seed {self.best.seed}); the others: {d}"
        ]
        if not self.confirmed:
            lines.append(
                f"rigd tune: warning: no second restart came within {AGREE_PCT:.0f} % of the "
                "best: the search may not have found the optimum (raise --restarts or --maxiter)"
            )
        return lines


@dataclass(frozen=True)
class Budget:
    maxiter: int = MAXITER
    popsize: int = POPSIZE
    polish_iter: int = POLISH_ITER
    reject_early: bool = True  # a trial's flight ends once it has lost (evolve)


def search_once(
    cost_z: Callable[[Arr, Arr], Arr],
    seed: int,
    budget: Budget,
    gains_at: Callable[[Arr], dict[str, float]],
    search: tuple[tuple[str, float, float], ...],
) -> Restart:
    """One differential evolution over ``search``'s log coordinates, then a second one
    in a box of ±:data:`POLISH_BOX` around its best (starting from it): the global
    search finds the basin in a few dozen generations but creeps within it.
    ``cost_z`` costs candidates (S, 6) in those coordinates, each within a bound
    (objective.cost's); ``gains_at`` turns one point of them into gains."""
    bounds = np.log([(lo, hi) for _, lo, hi in search])
    # `rng`: what differential_evolution hands its solver for `seed`
    common = {"vectorized": True, "updating": "deferred", "polish": False, "rng": seed}
    found = evolve(
        cost_z,
        bounds,
        budget.reject_early,
        maxiter=budget.maxiter,
        popsize=budget.popsize,
        tol=1e-3,
        recombination=0.9,
        **common,
    )
    box = np.clip(found.x[:, None] + [-POLISH_BOX, POLISH_BOX], bounds[:, :1], bounds[:, 1:])
    polished = evolve(
        cost_z,
        box,
        budget.reject_early,
        maxiter=budget.polish_iter,
        popsize=POLISH_POPSIZE,
        tol=1e-4,
        recombination=0.9,
        x0=found.x,
        **common,
    )
    generations = int(found.nit + polished.nit)
    return Restart(seed, gains_at(polished.x), float(polished.fun), generations)


def evolve(
    cost_z: Callable[[Arr, Arr], Arr], bounds: Arr, reject_early: bool, **options: Any
) -> Any:
    """scipy's differential evolution (``updating="deferred"``, ``vectorized``), each
    generation's trials costed within their parents' costs when ``reject_early``.

    A generation's trial k replaces parent k only if its cost is no higher (scipy's
    selection), so beyond the parent's cost the exact value is never used: a
    trial past it is dropped from the simulation there (objective.cost). The
    solver class is scipy's own, behind ``differential_evolution``; its
    ``population_energies`` are the parents' costs, in the trials' order, when
    the objective is called (test_tune_search holds the result to the plain
    search's, bit for bit)."""
    from scipy.optimize._differentialevolution import DifferentialEvolutionSolver

    solvers: list[Any] = []  # the one below, once made

    def objective(z: Arr) -> Arr:  # scipy hands (parameters, candidates)
        trials = np.ascontiguousarray(np.asarray(z).T)
        parents = getattr(solvers[0], "population_energies", None) if solvers else None
        within = np.full(trials.shape[0], np.inf)
        if reject_early and parents is not None and np.shape(parents) == within.shape:
            within = np.array(parents, dtype=np.float64)
        return cost_z(trials, within)

    with DifferentialEvolutionSolver(objective, bounds, **options) as solver:
        solvers.append(solver)
        return solver.solve()


def search_group(
    plant: Plant, loop: LoopSpec, sc: Scenario, seeds: Sequence[int], budget: Budget
) -> list[Restart]:
    """The restarts ``seeds`` in lockstep (:mod:`.lockstep`): one batched simulation
    a generation for all of them."""

    def evaluate(z: Arr, within: Arr) -> Arr:
        return cost(gains_of(z, plant, sc), plant, loop, sc, within)

    def gains_at(z: Arr) -> dict[str, float]:
        x = gains_of(np.asarray(z)[None, :], plant, sc)[0]
        return dict(zip(sc.params, (float(v) for v in x), strict=True))

    return run_lockstep(
        lambda cost_z, s: search_once(cost_z, s, budget, gains_at, sc.search), evaluate, seeds
    )


def groups_of(seeds: Sequence[int], jobs: int, lockstep: int = LOCKSTEP) -> list[list[int]]:
    """Consecutive seeds in groups of at most ``lockstep``, at least one group a
    job: a group is one process, its restarts one batch."""
    n = max(min(jobs, len(seeds)), math.ceil(len(seeds) / lockstep))
    parts = np.array_split(np.asarray(seeds), n)
    return [[int(s) for s in part] for part in parts if len(part)]


def tune(
    plant: Plant,
    loop: LoopSpec,
    sc: Scenario | None = None,
    seed: int = 1,
    restarts: int = RESTARTS,
    maxiter: int = MAXITER,
    popsize: int = POPSIZE,
    jobs: int | None = None,
    on_restart: Callable[[Restart], None] | None = None,
    polish_iter: int = POLISH_ITER,
    lockstep: int = LOCKSTEP,
    reject_early: bool = True,
) -> TuneResult:
    """``restarts`` searches from seeds derived from ``seed``, in lockstep groups
    spread over ``jobs`` processes (default: one per core); the same seed gives the
    same result, however many jobs."""
    sc = sc or Scenario()
    budget = Budget(maxiter, popsize, polish_iter, reject_early)
    seeds = [seed * 1000 + k for k in range(restarts)]
    jobs = max(1, jobs or os.cpu_count() or 1)
    groups = groups_of(seeds, jobs, lockstep)
    done: list[Restart] = []

    def collect(found: list[Restart]) -> None:
        for r in found:
            done.append(r)
            if on_restart is not None:
                on_restart(r)

    if jobs == 1 or len(groups) == 1:
        for g in groups:
            collect(search_group(plant, loop, sc, g, budget))
    else:
        with ProcessPoolExecutor(min(jobs, len(groups))) as pool:
            futures = [pool.submit(search_group, plant, loop, sc, g, budget) for g in groups]
            for fut in as_completed(futures):
                collect(fut.result())
    return TuneResult(tuple(sorted(done, key=lambda r: (r.cost, r.seed))))
