"""Choose the PID gains on the identified model by closed-loop simulation.

Objective: integrated time-weighted absolute error (ITAE) and the 2 % settling
time over a step from rest to the target and steps between angles, subject to overshoot ≤ 2 % on the
nominal model, no throttle chatter once settled, and robustness: the same
gains must settle on every model with one parameter off by ±20 %. The search is
scipy's differential evolution with a vectorised objective, so every
generation is one batched simulation (:mod:`.batch`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..replay.steps import StepTracker
from .batch import Arr, BeamModel, Gains, LoopSpec, simulate

PARAMS = ("kp", "ki", "kd", "d_filter_hz", "setpoint_rate_deg_s", "i_band_deg")
BOUNDS = ((0.05, 4.0), (0.2, 4.0), (0.005, 0.4), (5.0, 60.0), (60.0, 3600.0), (1.0, 30.0))
# The daemon enters RUN with the integrator seeded for a bumpless start; what is left
# of that seed is a disturbance the integrator must remove. Typical: a few % throttle.
I_SEED = 0.0
PERTURBED = ("j_kgm2", "mgl_nm", "thrust_nm", "k_v", "k_a", "motor_tau_s")
MAX_OVERSHOOT_PCT = 2.0
# The overshoot bound must hold for noise the search did not see: it is checked on
# the nominal model under several noise draws, the worst of them.
NOMINAL_RUNS = 3
SETTLE_WEIGHT = 0.1  # per second of 2 % settling, against ITAE's few hundredths per step


@dataclass(frozen=True)
class Plant:
    j_kgm2: float
    mgl_nm: float
    thrust_nm: float
    k_v: float
    k_a: float
    motor_tau_s: float

    @property
    def hover_gain(self) -> float:
        """The feed-forward gain m·g·l_m/(F_max·l_T): throttle to hold 90°."""
        return self.mgl_nm / self.thrust_nm


@dataclass(frozen=True)
class Scenario:
    targets_deg: tuple[float, ...] = (90.0, 60.0, 120.0)
    segment_s: float = 2.5
    max_overshoot_pct: float = MAX_OVERSHOOT_PCT  # on the nominal model

    @property
    def duration_s(self) -> float:
        return self.segment_s * len(self.targets_deg)


def _models(plant: Plant, n: int) -> tuple[BeamModel, int]:
    """The nominal model NOMINAL_RUNS times (each with its own sensor noise), then
    each parameter ×0.8 and ×1.2: (model arrays for n candidates, variants)."""
    variants = [plant] * NOMINAL_RUNS
    for name in PERTURBED:
        for f in (0.8, 1.2):
            variants.append(replace(plant, **{name: getattr(plant, name) * f}))
    v = len(variants)
    cols = {name: np.repeat([getattr(p, name) for p in variants], n) for name in PERTURBED}
    return BeamModel(**cols), v


def run_batch(x: Arr, plant: Plant, loop: LoopSpec, sc: Scenario) -> tuple[Any, int]:
    """Simulate candidates ``x`` (shape (S, 6)) on every model variant; a variant's
    sensor noise is the same for every candidate and every call."""
    s = x.shape[0]
    model, reps = _models(plant, s)
    g = Gains(
        np.tile(x[:, 0], reps),
        np.tile(x[:, 1], reps),
        np.tile(x[:, 2], reps),
        np.full(s * reps, plant.hover_gain),
        np.tile(x[:, 3], reps),
        np.full(s * reps, 0.5),
        np.radians(np.tile(x[:, 5], reps)),
    )
    lp = replace(loop, setpoint_rate_rad_s=0.0)
    rate = np.radians(np.tile(x[:, 4], reps))
    trace = simulate(
        model,
        g,
        lp,
        np.radians(sc.targets_deg),
        np.arange(len(sc.targets_deg), dtype=np.float64) * sc.segment_s,
        sc.duration_s,
        setpoint_rate=rate,
        i_term0=I_SEED,
        noise_block=s,
    )
    return trace, reps


def cost(x: Arr, plant: Plant, loop: LoopSpec, sc: Scenario) -> Arr:
    """ITAE plus penalties, per candidate; ``x`` has shape (S, 6)."""
    trace, reps = run_batch(x, plant, loop, sc)
    s = x.shape[0]
    t = trace.t
    total = np.zeros(s)
    seg_n = round(sc.segment_s * loop.rate_hz)
    prev = 0.0
    for k, target_deg in enumerate(sc.targets_deg):
        sl = slice(k * seg_n, (k + 1) * seg_n)
        th = trace.theta[sl].reshape(seg_n, reps, s)
        u = trace.u[sl].reshape(seg_n, reps, s)
        target, span = math.radians(target_deg), math.radians(target_deg - prev)
        tau = t[sl] - t[sl][0]
        err = np.abs(target - th)
        itae = np.sum(tau[:, None] * err[:, 0, :], axis=0) / loop.rate_hz
        nominal = th[:, :NOMINAL_RUNS, :]
        over = np.max(np.sign(span) * (nominal - target), axis=(0, 1)) / abs(span) * 100
        # 2 % settling time of the nominal step: ITAE alone lets it drift between runs
        outside = err[:, 0, :] > 0.02 * abs(span)
        last_out = seg_n - np.argmax(outside[::-1], axis=0)  # index after the last excursion
        settle_s = np.where(outside.any(axis=0), last_out, 0) / loop.rate_hz
        # every model must be inside ±2 % of the step over the segment's last 0.5 s
        tail = err[-round(0.5 * loop.rate_hz) :]
        unsettled = np.max(tail, axis=(0, 1)) / abs(span) > 0.02
        sat = (u <= 0.0) | (u >= 1.0)
        chatter = np.sum(
            np.abs(np.diff(sat[-round(1.0 * loop.rate_hz) :, 0, :].astype(int), axis=0)), axis=0
        )
        total += (
            itae
            + SETTLE_WEIGHT * settle_s
            + 500.0 * np.maximum(0.0, over - sc.max_overshoot_pct)
            + 20.0 * unsettled
            + 0.5 * np.maximum(0, chatter - 2)
        )
        prev = target_deg
    return np.asarray(total, dtype=np.float64)


def step_metrics(
    gains: dict[str, float],
    plant: Plant,
    loop: LoopSpec,
    target_deg: float = 90.0,
    duration_s: float = 4.0,
) -> dict[str, Any]:
    """The predicted 0→target step of one gain set on the nominal model."""
    x = np.array([[gains[p] for p in PARAMS]])
    sc = Scenario((target_deg,), duration_s)
    trace, _ = run_batch(x, plant, loop, sc)
    trace.theta, trace.u = trace.theta[:, :1], trace.u[:, :1]  # the first nominal run
    st = StepTracker(0.0, 0.0, math.radians(target_deg))
    for tt, th in zip(trace.t, trace.theta[:, 0], strict=True):
        st.add(float(tt), float(th))
    m = st.metrics()
    m["trace"] = (trace.t, trace.theta[:, 0], trace.u[:, 0])
    return m


def tune(
    plant: Plant,
    loop: LoopSpec,
    sc: Scenario | None = None,
    seed: int = 1,
    maxiter: int = 60,
    popsize: int = 12,
    on_generation: Callable[[], None] | None = None,
) -> dict[str, float]:
    from scipy.optimize import differential_evolution

    sc = sc or Scenario()

    def objective(x: Arr) -> Arr:  # scipy hands (parameters, candidates)
        return cost(np.asarray(x).T, plant, loop, sc)

    def callback(*_: Any, **__: Any) -> None:
        if on_generation is not None:
            on_generation()

    result = differential_evolution(
        objective,
        BOUNDS,
        vectorized=True,
        updating="deferred",
        maxiter=maxiter,
        popsize=popsize,
        seed=seed,
        polish=False,
        tol=1e-3,
        callback=callback,
    )
    return dict(zip(PARAMS, (float(v) for v in result.x), strict=True))
