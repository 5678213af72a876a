"""The tune's objective: a candidate's cost, flown on the nominal model and on every
model with one parameter off (the scenario's variants) in one batched simulation
(:mod:`.batchrun`), and judged step by step (docs/identification.md, "The
objective"); and the search's shortcut, a candidate dropped as soon as it is
decided (:func:`cost`'s ``bound``).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import numpy.typing as npt

from rigd.tune.batch import Arr, BeamModel, Gains, LoopSpec
from rigd.tune.batchrun import BatchRun
from rigd.tune.tuner import BEAM_FIELDS, I_SEED, Plant, Scenario, Variants, reference_of

# The step's quality (ITAE, settling, overshoot) is measured on the nominal model with
# an exact sensor and the throttle the sensor's noise gives on average (batchrun.simulate's
# `exact`). Measured through ORIENT8's quantisation and noise instead, it is a chaotic
# function of the gains: a change of 1e-6 in a gain moved a candidate's overshoot of
# the 60→120° step from 1.9 to 3.4 %, so the search picked whichever candidates were
# lucky with their three noise draws, a different one for every seed. The noisy runs
# stay for what noise does to the loop itself: chatter, and settling on every model.
NOISY_RUNS = 2
SMOOTH, NOISY = 0, slice(1, 1 + NOISY_RUNS)  # variant indices
SETTLE_WEIGHT = 0.1  # per second outside the 2 % band, against ITAE's few hundredths a step
UNSETTLED_WEIGHT = 1000.0  # per unit of the step the worst model is still off at its end
# How often a bounded candidate's cost so far is weighed against its bound, in
# seconds of the flight: often enough that a lost trial stops soon, seldom enough
# that weighing costs little beside flying.
CHECK_S = 0.5


def _models(plant: Plant, n: int, spec: Variants) -> tuple[BeamModel, int]:
    """The nominal model 1 + NOISY_RUNS times (the first with an exact sensor, the
    others each with its own sensor noise), then the models of ``spec`` (the
    scenario's variants): (model arrays for n candidates, variants)."""
    variants = [plant] * (1 + NOISY_RUNS) + plant.variants(spec)
    v = len(variants)
    cols = {name: np.repeat([getattr(p, name) for p in variants], n) for name in BEAM_FIELDS}
    # The curve is not perturbed: the cycle maps thrust through the model's curve, and
    # a curve off by some share is the thrust's gain off by about as much (thrust_nm's).
    return BeamModel(**cols, thrust_k=plant.curve_column(n * v)), v


def batch_run(x: Arr, plant: Plant, loop: LoopSpec, sc: Scenario) -> tuple[BatchRun, int]:
    """Candidates ``x`` (shape (S, P), the scenario's PARAMS) on every model variant,
    ready to fly: (the run, variants). A variant's sensor noise is the same for
    every candidate and every call."""
    s = x.shape[0]
    model, reps = _models(plant, s, sc.robust_set)
    col = {name: np.tile(x[:, k], reps) for k, name in enumerate(sc.params)}
    g = Gains(
        col["kp"],
        col["ki"],
        col["kd"],
        np.full(s * reps, plant.hover_gain),
        col["d_filter_hz"],
        np.full(s * reps, 0.5),
        np.radians(col["i_band_deg"]),
    )
    rate = np.radians(col["setpoint_rate_deg_s"]) if "setpoint_rate_deg_s" in col else None
    run = BatchRun(
        model,
        g,
        replace(loop, setpoint_rate_rad_s=0.0),
        np.radians(sc.targets_deg),
        np.arange(len(sc.targets_deg), dtype=np.float64) * sc.segment_s,
        setpoint_rate=rate,
        i_term0=I_SEED,
        noise_block=s,
        exact=np.arange(s * reps) < s,
        reference=reference_of(plant, loop, sc, _pilots(col, s), reps),
    )
    return run, reps


def _pilots(col: dict[str, Arr], s: int) -> list[tuple[float, float]]:
    if "floor" not in col:
        return []
    return [(float(col["floor"][k]), float(col["capture_hz"][k])) for k in range(s)]


def cost(x: Arr, plant: Plant, loop: LoopSpec, sc: Scenario, bound: Arr | None = None) -> Arr:
    """ITAE plus penalties, per candidate; ``x`` has shape (S, P).

    With ``bound`` (per candidate), a candidate is flown only while its cost so far
    stays within its bound: every term of the cost only grows along the run, so
    one already past it is decided. Its value is then that cost so far, which is
    above its bound and below its cost; every other candidate's is exact. The
    search bounds a trial by its parent's cost, the only comparison it makes."""
    run, reps = batch_run(x, plant, loop, sc)
    flight = _Flight(run, reps, x.shape[0], bound)
    seg_n = round(sc.segment_s * loop.rate_hz)
    check_n = seg_n if bound is None else max(1, round(CHECK_S * loop.rate_hz))
    prev = 0.0
    for target_deg in sc.targets_deg:
        span = (math.radians(prev), math.radians(target_deg))
        th: list[Arr] = []
        u: list[Arr] = []
        flown = 0
        terms = _Terms(*span, loop, sc, reps, flight.live.size)
        while flight.live.size and flown < seg_n:
            stretch = run.advance(min(check_n, seg_n - flown))
            th.append(stretch.theta.reshape(-1, reps, flight.live.size))
            u.append(stretch.u.reshape(-1, reps, flight.live.size))
            flown += len(stretch.t)
            whole = flown == seg_n
            if whole:  # in one piece, as without a bound: the same cost, bit for bit
                seg = _segment_cost(np.concatenate(th), np.concatenate(u), *span, loop, sc)
            else:  # the step so far, stretch by stretch: a lower bound of its cost
                terms.add(th[-1], flown - len(stretch.t))
                seg = terms.value()
            kept = flight.judge(seg, whole)
            th, u = [a[:, :, kept] for a in th], [a[:, :, kept] for a in u]
            terms.keep(kept)
        prev = target_deg
    return flight.total


class _Flight:
    """The candidates of one costing: their totals, and which are still flown."""

    def __init__(self, run: BatchRun, reps: int, s: int, bound: Arr | None) -> None:
        self.run, self.reps = run, reps
        self.total = np.zeros(s)
        self.live = np.arange(s)
        # a relative margin for rounding: a sum in another order may differ in its last bits
        self.limit = None if bound is None else bound + 1e-9 * np.abs(bound)

    def judge(self, seg: Arr, whole: bool) -> npt.NDArray[np.bool_]:
        """Add a finished segment's cost, or weigh an unfinished one's so far; drop
        the candidates past their bound. Which of the live ones fly on."""
        if whole:
            self.total[self.live] += seg
            so_far = self.total[self.live]
        else:
            so_far = self.total[self.live] + seg
        if self.limit is None:
            return np.ones(self.live.size, dtype=bool)
        out = so_far > self.limit[self.live]
        if out.any():
            self.total[self.live[out]] = so_far[out]
            self.run.keep(np.tile(~out, self.reps))
            self.live = self.live[~out]
        return ~out


class _Terms:
    """The terms of a step's cost that only grow along it (ITAE, the time outside the
    band, the largest overshoot; and the robust ones), summed over the samples so
    far, a stretch at a time: per candidate, (variants, S) samples in."""

    def __init__(
        self, start: float, target: float, loop: LoopSpec, sc: Scenario, reps: int, s: int
    ) -> None:
        self.target, self.span, self.loop, self.sc = target, target - start, loop, sc
        self.band = 0.02 * abs(self.span)
        self.itae, self.outside = np.zeros(s), np.zeros(s)
        self.beyond = np.full((reps, s), -np.inf)  # the largest overshoot, per variant
        self.outside_v = np.zeros((reps, s))  # the time outside, per variant

    def add(self, th: Arr, first: int) -> Arr:
        """The samples ``th`` (samples, variants, S), the first of them the step's
        ``first``; their errors |target − θ|."""
        rate = self.loop.rate_hz
        err = np.abs(self.target - th)
        smooth = err[:, SMOOTH, :]
        tau = (first + np.arange(th.shape[0])) / rate
        self.itae = self.itae + np.sum(tau[:, None] * smooth, axis=0) / rate
        self.outside = self.outside + _time_outside_s(smooth, self.band, rate)
        beyond = np.max(np.sign(self.span) * (th - self.target), axis=0) / abs(self.span) * 100
        self.beyond = np.maximum(self.beyond, beyond)
        if self.sc.robust_overshoot_pct is not None:
            flat = _time_outside_s(err.reshape(err.shape[0], -1), self.band, rate)
            self.outside_v = self.outside_v + flat.reshape(err.shape[1:])
        return err

    def value(self) -> Arr:
        """The step's cost so far: a lower bound of the whole step's."""
        so_far, robust = self.parts()
        return np.asarray(so_far + robust, dtype=np.float64)

    def parts(self) -> tuple[Arr, Arr | float]:
        """(the nominal model's terms, the robust ones: 0 without a robust bound)."""
        sc = self.sc
        so_far = (
            self.itae
            + SETTLE_WEIGHT * self.outside
            + 500.0 * np.maximum(0.0, self.beyond[SMOOTH] - sc.max_overshoot_pct)
        )
        if sc.robust_overshoot_pct is None:
            return so_far, 0.0
        # and the worst model's time outside the band, as the nominal one's counts
        robust = 500.0 * np.maximum(0.0, np.max(self.beyond, axis=0) - sc.robust_overshoot_pct)
        return so_far, robust + SETTLE_WEIGHT * np.max(self.outside_v, axis=0)

    def keep(self, kept: npt.NDArray[np.bool_]) -> None:
        self.itae, self.outside = self.itae[kept], self.outside[kept]
        self.beyond, self.outside_v = self.beyond[:, kept], self.outside_v[:, kept]


def _segment_cost(
    th: Arr, u: Arr, start: float, target: float, loop: LoopSpec, sc: Scenario
) -> Arr:
    """One whole step's cost per candidate; ``th`` and ``u`` are (samples, variants, S)."""
    terms = _Terms(start, target, loop, sc, th.shape[1], th.shape[2])
    err = terms.add(th, 0)
    span = target - start
    # every model must be inside ±2 % of the step over the segment's last 0.5 s;
    # the penalty grows with the distance (a flat one is a plateau on which the
    # search's population converges, far from any feasible gains)
    tail = err[-round(0.5 * loop.rate_hz) :]
    unsettled = np.maximum(0.0, np.max(tail, axis=(0, 1)) / abs(span) - 0.02)
    sat = (u[-round(1.0 * loop.rate_hz) :, NOISY, :] <= 0.0) | (
        u[-round(1.0 * loop.rate_hz) :, NOISY, :] >= 1.0
    )
    chatter = np.max(np.sum(np.abs(np.diff(sat.astype(int), axis=0)), axis=0), axis=0)
    so_far, robust = terms.parts()
    return np.asarray(
        so_far + UNSETTLED_WEIGHT * unsettled + 0.5 * np.maximum(0, chatter - 2) + robust,
        dtype=np.float64,
    )


def _time_outside_s(err: Arr, band: float, rate_hz: float) -> Arr:
    """Time spent outside the band, per candidate (``err`` is (samples, S)), each
    sample counted in part within ±25 % of the band's edge: a continuous stand-in
    for the settling time. The settling time itself (the last exit from the band)
    jumps where a swing's peak touches the band, and the search then chased narrow
    ledges of the gains where a peak just stayed inside (a different one per seed)."""
    weight = np.clip((err - band) / (0.5 * band) + 0.5, 0.0, 1.0)
    return np.asarray(np.sum(weight, axis=0) / rate_hz, dtype=np.float64)
