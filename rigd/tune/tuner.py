"""Choose the PID gains on the identified model by closed-loop simulation: the
objective and the search space (:mod:`.search` runs the search).

Objective: integrated time-weighted absolute error (ITAE) and the time outside
the 2 % band over a step from rest to the target and steps between angles,
subject to overshoot ≤ 2 % on the nominal model, no throttle chatter once
settled, and robustness: the same gains must settle on every model with one
parameter off by ±20 %. Each evaluation of a population is one batched
simulation (:mod:`.batch`), and the objective is built to be smooth in the
gains (docs/identification.md, "The objective").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from rigd.replay.steps import StepTracker
from rigd.tune.batch import Arr, BeamModel, Gains, LoopSpec, simulate

PARAMS = ("kp", "ki", "kd", "d_filter_hz", "setpoint_rate_deg_s", "i_band_deg")
# The search runs in the loop's own terms, each on a log scale: the PD pair as the
# closed loop's natural frequency and damping (J·θ̈ = F·l·(kp·e − kd·ω)), the
# integrator as a frequency relative to kp, the ramp as a share of the fastest one
# the model's thrust and gravity allow. In kp and kd directly, good gains lie along
# a narrow diagonal (ζ constant), and the bounds depended on the beam.
SEARCH = (
    ("omega_c_rad_s", 2.0, 60.0),
    ("zeta", 0.2, 4.0),
    ("omega_i_per_s", 0.1, 10.0),
    ("d_filter_hz", 5.0, 60.0),
    ("ramp_share", 0.1, 2.0),
    ("i_band_deg", 1.0, 30.0),
)
# The daemon enters RUN with the integrator seeded for a bumpless start; what is left
# of that seed is a disturbance the integrator must remove. Typical: a few % throttle.
I_SEED = 0.0
PERTURBED = ("j_kgm2", "mgl_nm", "thrust_nm", "k_v", "k_a", "motor_tau_s")
MAX_OVERSHOOT_PCT = 2.0
# The step's quality (ITAE, settling, overshoot) is measured on the nominal model with
# an exact sensor and the throttle the sensor's noise gives on average (batch.simulate's
# `exact`). Measured through ORIENT8's quantisation and noise instead, it is a chaotic
# function of the gains: a change of 1e-6 in a gain moved a candidate's overshoot of
# the 60→120° step from 1.9 to 3.4 %, so the search picked whichever candidates were
# lucky with their three noise draws, a different one for every seed. The noisy runs
# stay for what noise does to the loop itself: chatter, and settling on every model.
NOISY_RUNS = 2
SMOOTH, NOISY = 0, slice(1, 1 + NOISY_RUNS)  # variant indices
SETTLE_WEIGHT = 0.1  # per second outside the 2 % band, against ITAE's few hundredths a step
UNSETTLED_WEIGHT = 1000.0  # per unit of the step the worst model is still off at its end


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


def fastest_ramp_rad_s(plant: Plant, step_rad: float = math.pi / 2) -> float:
    """The peak rate of the fastest 0→90° climb: full thrust against gravity at 90°,
    then coasting to a stop on gravity alone."""
    up = (plant.thrust_nm - plant.mgl_nm) / plant.j_kgm2
    down = plant.mgl_nm / plant.j_kgm2
    return math.sqrt(2.0 * step_rad * up * down / (up + down))


def gains_of(z: Arr, plant: Plant) -> Arr:
    """Search coordinates (S, 6), the logs of SEARCH's quantities, to gains (S, 6)
    in PARAMS' order."""
    wc, zeta, wi, f_hz, share, band = np.exp(np.asarray(z, dtype=np.float64)).T
    per_torque = plant.j_kgm2 / plant.thrust_nm  # throttle per rad/s² of acceleration
    kp = per_torque * wc**2
    kd = 2.0 * zeta * per_torque * wc
    ramp = share * math.degrees(fastest_ramp_rad_s(plant))
    return np.stack([kp, kp * wi, kd, f_hz, ramp, band], axis=1)


def _models(plant: Plant, n: int) -> tuple[BeamModel, int]:
    """The nominal model 1 + NOISY_RUNS times (the first with an exact sensor, the
    others each with its own sensor noise), then each parameter ×0.8 and ×1.2:
    (model arrays for n candidates, variants)."""
    variants = [plant] * (1 + NOISY_RUNS)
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
        exact=np.arange(s * reps) < s,
    )
    return trace, reps


def cost(x: Arr, plant: Plant, loop: LoopSpec, sc: Scenario) -> Arr:
    """ITAE plus penalties, per candidate; ``x`` has shape (S, 6)."""
    trace, reps = run_batch(x, plant, loop, sc)
    s = x.shape[0]
    seg_n = round(sc.segment_s * loop.rate_hz)
    total = np.zeros(s)
    prev = 0.0
    for k, target_deg in enumerate(sc.targets_deg):
        sl = slice(k * seg_n, (k + 1) * seg_n)
        th = trace.theta[sl].reshape(seg_n, reps, s)
        u = trace.u[sl].reshape(seg_n, reps, s)
        total += _segment_cost(th, u, math.radians(prev), math.radians(target_deg), loop, sc)
        prev = target_deg
    return np.asarray(total, dtype=np.float64)


def _segment_cost(
    th: Arr, u: Arr, start: float, target: float, loop: LoopSpec, sc: Scenario
) -> Arr:
    """One step's cost per candidate; ``th`` and ``u`` are (samples, variants, S)."""
    span = target - start
    err = np.abs(target - th)
    smooth = err[:, SMOOTH, :]
    tau = np.arange(th.shape[0]) / loop.rate_hz
    itae = np.sum(tau[:, None] * smooth, axis=0) / loop.rate_hz
    over_pct = np.max(np.sign(span) * (th[:, SMOOTH, :] - target), axis=0) / abs(span) * 100
    # every model must be inside ±2 % of the step over the segment's last 0.5 s;
    # the penalty grows with the distance (a flat one is a plateau on which the
    # search's population converges, far from any feasible gains)
    tail = err[-round(0.5 * loop.rate_hz) :]
    unsettled = np.maximum(0.0, np.max(tail, axis=(0, 1)) / abs(span) - 0.02)
    sat = (u[-round(1.0 * loop.rate_hz) :, NOISY, :] <= 0.0) | (
        u[-round(1.0 * loop.rate_hz) :, NOISY, :] >= 1.0
    )
    chatter = np.max(np.sum(np.abs(np.diff(sat.astype(int), axis=0)), axis=0), axis=0)
    return np.asarray(
        itae
        + SETTLE_WEIGHT * _time_outside_s(smooth, 0.02 * abs(span), loop.rate_hz)
        + 500.0 * np.maximum(0.0, over_pct - sc.max_overshoot_pct)
        + UNSETTLED_WEIGHT * unsettled
        + 0.5 * np.maximum(0, chatter - 2),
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


def step_metrics(
    gains: dict[str, float],
    plant: Plant,
    loop: LoopSpec,
    target_deg: float = 90.0,
    duration_s: float = 4.0,
    draws: int = 16,
) -> dict[str, Any]:
    """The predicted 0→target step of one gain set on the nominal model: the metrics
    of the expected step (exact sensor, the noise's mean effect on the throttle: what
    the search optimised), and under ``"noise"`` the range of each over ``draws``
    runs through the sensor's noise and quantisation, as the daemon sees it."""
    x = np.array([gains[p] for p in PARAMS])
    n = 1 + draws
    values = (x[0], x[1], x[2], plant.hover_gain, x[3], 0.5, math.radians(x[5]))
    g = Gains(*(np.full(n, v) for v in values))
    model = BeamModel(**{name: np.full(n, getattr(plant, name)) for name in PERTURBED})
    trace = simulate(
        model,
        g,
        replace(loop, setpoint_rate_rad_s=math.radians(x[4])),
        np.array([math.radians(target_deg)]),
        np.array([0.0]),
        duration_s,
        i_term0=I_SEED,
        exact=np.arange(n) == 0,
    )
    runs = [_metrics(trace.t, trace.theta[:, k], target_deg) for k in range(n)]
    m = runs[0]
    keys = ("rise_time_s", "settling_time_s", "overshoot_pct")
    m["noise"] = {
        key: (min(r[key] for r in runs[1:]), max(r[key] for r in runs[1:]))
        for key in keys
        if all(r[key] is not None for r in runs[1:])
    }
    m["trace"] = (trace.t, trace.theta[:, 0], trace.u[:, 0])
    return m


def _metrics(t: Arr, theta: Arr, target_deg: float) -> dict[str, Any]:
    st = StepTracker(0.0, 0.0, math.radians(target_deg))
    for tt, th in zip(t, theta, strict=True):
        st.add(float(tt), float(th))
    return st.metrics()
