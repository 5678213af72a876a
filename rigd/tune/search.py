"""The gain search: independent restarts of differential evolution, and how far
they agree.

One search of a rugged objective can stop in a local optimum and not know it,
so ``rigd tune`` runs several from independent seeds (in parallel processes,
one per core) and keeps the best. Their agreement is the tune's own measure of
its reliability: the best is *confirmed* when a second restart comes within
:data:`AGREE_PCT` of its cost.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass

import numpy as np

from .batch import Arr, LoopSpec
from .tuner import PARAMS, SEARCH, Plant, Scenario, cost, gains_of

AGREE_PCT = 5.0
RESTARTS = 4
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


def search_once(
    plant: Plant,
    loop: LoopSpec,
    sc: Scenario,
    seed: int,
    maxiter: int = MAXITER,
    popsize: int = POPSIZE,
    polish_iter: int = POLISH_ITER,
) -> Restart:
    """One differential evolution over SEARCH's log coordinates, then a second one
    in a box of ±:data:`POLISH_BOX` around its best (starting from it): the global
    search finds the basin in a few dozen generations but creeps within it."""
    from scipy.optimize import differential_evolution

    def objective(z: Arr) -> Arr:  # scipy hands (parameters, candidates)
        return cost(gains_of(np.asarray(z).T, plant), plant, loop, sc)

    bounds = np.log([(lo, hi) for _, lo, hi in SEARCH])
    common = {"vectorized": True, "updating": "deferred", "polish": False, "seed": seed}
    found = differential_evolution(
        objective, bounds, maxiter=maxiter, popsize=popsize, tol=1e-3, recombination=0.9, **common
    )
    box = np.clip(found.x[:, None] + [-POLISH_BOX, POLISH_BOX], bounds[:, :1], bounds[:, 1:])
    polished = differential_evolution(
        objective,
        box,
        maxiter=polish_iter,
        popsize=POLISH_POPSIZE,
        tol=1e-4,
        recombination=0.9,
        x0=found.x,
        **common,
    )
    x = gains_of(polished.x[None, :], plant)[0]
    gains = dict(zip(PARAMS, (float(v) for v in x), strict=True))
    return Restart(seed, gains, float(polished.fun), int(found.nit + polished.nit))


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
) -> TuneResult:
    """``restarts`` searches from seeds derived from ``seed``, ``jobs`` at a time
    (default: one per core); the same seed gives the same result, however many jobs."""
    sc = sc or Scenario()
    seeds = [seed * 1000 + k for k in range(restarts)]
    jobs = max(1, min(restarts, jobs or os.cpu_count() or 1))
    done: list[Restart] = []
    if jobs == 1:
        for s in seeds:
            done.append(search_once(plant, loop, sc, s, maxiter, popsize, polish_iter))
            if on_restart is not None:
                on_restart(done[-1])
    else:
        with ProcessPoolExecutor(jobs) as pool:
            futures = [
                pool.submit(search_once, plant, loop, sc, s, maxiter, popsize, polish_iter)
                for s in seeds
            ]
            for fut in as_completed(futures):
                done.append(fut.result())
                if on_restart is not None:
                    on_restart(done[-1])
    return TuneResult(tuple(sorted(done, key=lambda r: (r.cost, r.seed))))
