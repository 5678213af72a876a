"""Choose the PID gains on the identified model by closed-loop simulation: the
objective and the search space (:mod:`.search` runs the search).

Objective: integrated time-weighted absolute error (ITAE) and the time outside
the 2 % band over a step from rest to the target and steps between angles,
subject to overshoot ≤ 2 % on the nominal model, no throttle chatter once
settled, and robustness: the same gains must settle on every model with one
parameter off by as much as `identify` can be off (±20 % in the trajectory mode,
a narrower hover ratio in the pid mode: VARIANTS_PID). Each evaluation of a
population is one batched simulation (:mod:`.batch`), and the objective is built
to be smooth in the gains (docs/identification.md, "The objective").
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from rigd.config import TrajectoryConfig
from rigd.core.trajectory import Dynamics
from rigd.recording.steps import StepTracker
from rigd.tune.batch import Arr, BeamModel, Gains, LoopSpec, RefTrace
from rigd.tune.batchrun import simulate
from rigd.tune.reference import reference_trace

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
# The trajectory mode's PID works on what the reference leaves: the same loop terms,
# without the ramp (the reference is the ramp's business: its margins are the
# config's, [control.trajectory]).
# Its pilot's thrust floor and capture are searched too: the floor is the PID's only
# room to brake harder than planned (there is no reverse thrust), so robustness to
# a beam 20 % stronger than the model costs braking; that trade is the tune's. They
# are snapped to a grid (0.005 of throttle, 0.5 Hz) so that the references, one
# per grid point, are flown once and cached.
PARAMS_TRAJECTORY = ("kp", "ki", "kd", "d_filter_hz", "i_band_deg", "floor", "capture_hz")
SEARCH_TRAJECTORY = (
    *(s for s in SEARCH if s[0] != "ramp_share"),
    ("floor", 0.005, 0.09),
    ("capture_hz", 2.0, 12.0),
)
FLOOR_STEP, CAPTURE_STEP_HZ = 0.005, 0.5
# The daemon enters RUN with the integrator seeded for a bumpless start; what is left
# of that seed is a disturbance the integrator must remove. Typical: a few % throttle.
I_SEED = 0.0
BEAM_FIELDS = ("j_kgm2", "mgl_nm", "thrust_nm", "k_v", "k_a", "motor_tau_s")
# The search's other models: (parameter, factor down, factor up), one parameter of the
# beam off at a time, each way in turn. The trajectory mode's: each of them ±20 %.
Variants = tuple[tuple[str, float, float], ...]
VARIANTS: Variants = tuple((name, 0.8, 1.2) for name in BEAM_FIELDS)
# The pid mode's: what a builder's measurements leave. J, k_v and k_a ±20 %; the hover
# ratio's two parts ±5 % (a scale and a tape give m·g·l_m, the staircase F_max within
# 5 %: docs/stands.md); the motor lag ×0.8 to ×1.4, as `identify` reads it short
# through a sensor. With ±20 % on both parts (a hover ratio 20 % off, an error the
# chain does not make) the costs were penalties, flat along the settling: on drawn
# stands the seeds' winners settled up to 18 % apart and the tune chose slow ramps;
# with this set within 0.6–3.8 %, and 0.825–0.845 s where they had taken 1.37–1.53 s
# (bench/results/tune_seed_basins.json, "today" against "measured").
VARIANTS_PID: Variants = (
    *((name, 0.8, 1.2) for name in ("j_kgm2", "k_v", "k_a")),
    ("mgl_nm", 0.95, 1.05),
    ("thrust_nm", 0.95, 1.05),
    ("motor_tau_s", 0.8, 1.4),
)


def default_variants(
    trajectory: TrajectoryConfig | None, variants: Variants | None = None
) -> Variants:
    """``variants`` where given, else the mode's robust set: the trajectory mode's
    ±20 %, the pid mode's measured one. The one rule Scenario and models_range share."""
    if variants is not None:
        return variants
    return VARIANTS if trajectory is not None else VARIANTS_PID


MAX_OVERSHOOT_PCT = 2.0
# ...and on every one of the other models (the robust set). Bounded on the nominal model
# alone, the search sits where the nominal step just touches its 2 %, a knife's edge: on drawn
# stands whose motor lag `identify` read 14–29 % short, gains predicted at 1.5–1.8 %
# overshot 10–14 % on the stand's true model (bench/population_chain.py, stands 12
# and 14). Bounded at 2 % or 4 % there, the search fell into the slow-ramp basin
# (the seed's beam: settling 0.91–0.92 s from 0.545 s); at 6 % it kept the fast one
# (0.60 s, overshoot 0.35 %) and the true models overshot 0.8–1.2 %. That was on the
# ±20 % set. On VARIANTS_PID it stays 6 %: three drawn stands fly 2.5–4.0 % through
# their IMUs (12, 16, 17; their twins ≤ 0.5 %: the sensor path's, which no model of
# the tune has), and at 3 % those fly 0.3–1.1 %, but at rigd tune's own budget
# stands 0, 3 and 4 fall into the slow basin (0.59 → 0.99–1.09 s, 0.84 → 1.31 s,
# 0.82 → 1.48–1.51 s), stand 0's seeds 9.6 % apart (docs/identification.md).
ROBUST_OVERSHOOT_PCT_PID = 6.0
# The trajectory mode's: without reverse thrust a beam 20 % heavier than its model (or
# 20 % lighter in gravity) coasts past whatever the reference planned unless the
# pilot's floor keeps room to brake harder, and that room is paid for in the nominal
# step: bounding every step at 3 % (issue 18's goal for 0→90°) made the search raise
# the floor to 0.045 and slowed the nominal 0→90° to 0.46 s and 90→30° to 0.73 s, the
# restarts 127–1489 % apart. At 8 % it finds floor 0.035: nominal 0.37 s and 0.33 s,
# and with ±20 % the 0→90° step stays within 1.7 % and 0.6 s, the restarts within 1 %.
ROBUST_OVERSHOOT_PCT_TRAJECTORY = 8.0


@dataclass(frozen=True)
class Plant:
    j_kgm2: float
    mgl_nm: float
    thrust_nm: float
    k_v: float
    k_a: float
    motor_tau_s: float
    thrust_k: float = 0.0  # the propeller's thrust curve (rigd.core.beam)

    @property
    def hover_gain(self) -> float:
        """The feed-forward gain m·g·l_m/(F_max·l_T): the share of thrust to hold 90°."""
        return self.mgl_nm / self.thrust_nm

    @property
    def curve_k(self) -> float | None:
        return self.thrust_k or None

    def columns(self, n: int) -> BeamModel:
        """``n`` loops of this beam, as the batch takes them."""
        cols = {name: np.full(n, getattr(self, name)) for name in BEAM_FIELDS}
        return BeamModel(**cols, thrust_k=self.curve_column(n))

    def variants(self, spec: Variants = VARIANTS) -> list[Plant]:
        """This beam with one parameter of ``spec`` scaled down, then up, in turn."""
        return [
            replace(self, **{name: getattr(self, name) * f})
            for name, down, up in spec
            for f in (down, up)
        ]

    def curve_column(self, n: int) -> Arr | None:
        """The thrust curve's k for ``n`` loops (None: linear, no arithmetic)."""
        return None if self.curve_k is None else np.full(n, self.thrust_k)


@dataclass(frozen=True)
class Scenario:
    targets_deg: tuple[float, ...] = (90.0, 60.0, 120.0)
    segment_s: float = 2.5
    max_overshoot_pct: float = MAX_OVERSHOOT_PCT  # on the nominal model
    trajectory: TrajectoryConfig | None = None  # tune the trajectory mode's PID on it
    # overshoot bound on every model variant (None: only the nominal one's is bound)
    robust_overshoot_pct: float | None = ROBUST_OVERSHOOT_PCT_PID
    # the other models the gains must settle on (None: the mode's, default_variants)
    variants: Variants | None = None

    @property
    def robust_set(self) -> Variants:
        return default_variants(self.trajectory, self.variants)

    @property
    def params(self) -> tuple[str, ...]:
        return PARAMS if self.trajectory is None else PARAMS_TRAJECTORY

    @property
    def search(self) -> tuple[tuple[str, float, float], ...]:
        return SEARCH if self.trajectory is None else SEARCH_TRAJECTORY

    @property
    def duration_s(self) -> float:
        return self.segment_s * len(self.targets_deg)


def fastest_ramp_rad_s(plant: Plant, step_rad: float = math.pi / 2) -> float:
    """The peak rate of the fastest 0→90° climb: full thrust against gravity at 90°,
    then coasting to a stop on gravity alone."""
    up = (plant.thrust_nm - plant.mgl_nm) / plant.j_kgm2
    down = plant.mgl_nm / plant.j_kgm2
    return math.sqrt(2.0 * step_rad * up * down / (up + down))


def gains_of(z: Arr, plant: Plant, sc: Scenario | None = None) -> Arr:
    """Search coordinates (S, P), the logs of the scenario's SEARCH quantities, to
    gains (S, P) in its PARAMS' order."""
    cols = np.exp(np.asarray(z, dtype=np.float64)).T
    trajectory = sc is not None and sc.trajectory is not None
    if trajectory:
        wc, zeta, wi, f_hz, band, floor, capture = cols
    else:
        wc, zeta, wi, f_hz, share, band = cols
    per_torque = plant.j_kgm2 / plant.thrust_nm  # throttle per rad/s² of acceleration
    kp = per_torque * wc**2
    kd = 2.0 * zeta * per_torque * wc
    if trajectory:
        floor = np.round(floor / FLOOR_STEP) * FLOOR_STEP
        capture = np.round(capture / CAPTURE_STEP_HZ) * CAPTURE_STEP_HZ
        return np.stack([kp, kp * wi, kd, f_hz, band, floor, capture], axis=1)
    ramp = share * math.degrees(fastest_ramp_rad_s(plant))
    return np.stack([kp, kp * wi, kd, f_hz, ramp, band], axis=1)


@functools.lru_cache(maxsize=256)
def _reference(
    plant: Plant,
    loop: LoopSpec,
    pilot: TrajectoryConfig,
    targets_deg: tuple[float, ...],
    segment_s: float,
) -> RefTrace:
    dyn = Dynamics.per_inertia(
        plant.j_kgm2,
        plant.mgl_nm,
        plant.thrust_nm,
        plant.k_v,
        plant.k_a,
        plant.motor_tau_s,
        plant.curve_k,
    )
    times = np.arange(len(targets_deg), dtype=np.float64) * segment_s
    duration = segment_s * len(targets_deg)
    return reference_trace(dyn, pilot, loop, np.radians(targets_deg), times, duration)


def reference_of(
    plant: Plant,
    loop: LoopSpec,
    sc: Scenario,
    pilots: list[tuple[float, float]],
    reps: int,
) -> RefTrace | None:
    """The scenario's references on the nominal model for the candidates' pilots
    ((floor, capture_hz) each), every loop pointed at its candidate's (loops are
    the candidates ``reps`` times over); None in the pid mode."""
    if sc.trajectory is None:
        return None
    distinct = sorted(set(pilots))
    refs = [
        _reference(
            plant,
            loop,
            sc.trajectory.model_copy(update={"floor": f, "capture_hz": c}),
            sc.targets_deg,
            sc.segment_s,
        )
        for f, c in distinct
    ]
    column = np.tile([distinct.index(p) for p in pilots], reps)
    return RefTrace(
        np.stack([r.theta for r in refs], axis=1),
        np.stack([r.omega_seen for r in refs], axis=1),
        np.stack([r.ff for r in refs], axis=1),
        column,
    )


def _nominal(gains: dict[str, float], plant: Plant, n: int) -> tuple[Gains, BeamModel]:
    """One gain set and the nominal model, ``n`` loops of each."""
    values = (
        gains["kp"],
        gains["ki"],
        gains["kd"],
        plant.hover_gain,
        gains["d_filter_hz"],
        0.5,
        math.radians(gains["i_band_deg"]),
    )
    g = Gains(*(np.full(n, v) for v in values))
    return g, plant.columns(n)


def step_metrics(
    gains: dict[str, float],
    plant: Plant,
    loop: LoopSpec,
    target_deg: float = 90.0,
    duration_s: float = 4.0,
    draws: int = 16,
    trajectory: TrajectoryConfig | None = None,
    believed: Plant | None = None,
) -> dict[str, Any]:
    """The predicted 0→target step of one gain set on the nominal model: the metrics
    of the expected step (exact sensor, the noise's mean effect on the throttle: what
    the search optimised), and under ``"noise"`` the range of each over ``draws``
    runs through the sensor's noise and quantisation, as the daemon sees it. With
    ``trajectory``, the gains are the trajectory mode's, flying its reference, planned
    on ``believed`` (the [model] the daemon has; default ``plant``) as the daemon
    plans it, whatever the beam it flies on."""
    n = 1 + draws
    g, model = _nominal(gains, plant, n)
    ramp = gains.get("setpoint_rate_deg_s", 0.0)
    sc = Scenario(targets_deg=(target_deg,), segment_s=duration_s, trajectory=trajectory)
    pilot = (gains["floor"], gains["capture_hz"]) if trajectory is not None else None
    trace = simulate(
        model,
        g,
        replace(loop, setpoint_rate_rad_s=math.radians(ramp)),
        np.array([math.radians(target_deg)]),
        np.array([0.0]),
        duration_s,
        i_term0=I_SEED,
        exact=np.arange(n) == 0,
        reference=None if pilot is None else reference_of(believed or plant, loop, sc, [pilot], n),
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


def models_range(
    gains: dict[str, float],
    plant: Plant,
    loop: LoopSpec,
    target_deg: float = 90.0,
    trajectory: TrajectoryConfig | None = None,
    variants: Variants | None = None,
) -> dict[str, tuple[float, float] | None]:
    """The expected step on every model of ``variants`` (the search's other models,
    by default the mode's, default_variants): each metric's range over them, None
    where one of them never settles. What a model off by as much as `identify` can
    be off costs the step. The trajectory mode's reference is the nominal model's on
    every one, as the search's objective has it: the daemon plans it on [model], not
    on the beam."""
    runs = [
        step_metrics(gains, model, loop, target_deg, draws=1, trajectory=trajectory, believed=plant)
        for model in plant.variants(default_variants(trajectory, variants))
    ]
    keys = ("rise_time_s", "settling_time_s", "overshoot_pct")
    values = {key: [r[key] for r in runs] for key in keys}
    return {k: None if None in v else (min(v), max(v)) for k, v in values.items()}


def _metrics(t: Arr, theta: Arr, target_deg: float) -> dict[str, Any]:
    st = StepTracker(0.0, 0.0, math.radians(target_deg))
    for tt, th in zip(t, theta, strict=True):
        st.add(float(tt), float(th))
    return st.metrics()


def flight_prediction(
    gains: dict[str, float],
    plant: Plant,
    loop: LoopSpec,
    up_deg: float,
    down_deg: float,
    hold_s: float,
    trajectory: TrajectoryConfig | None = None,
) -> tuple[Arr, Arr, Arr]:
    """What ``rigd tune --fly`` flies, predicted on the nominal model (exact sensor,
    the noise's mean effect on the throttle): a step from rest to ``up_deg``, then
    after ``hold_s`` one to ``down_deg``, held as long. (t, θ, setpoint) arrays,
    t from the first step."""
    g, model = _nominal(gains, plant, 1)
    targets = (up_deg, down_deg)
    sc = Scenario(targets_deg=targets, segment_s=hold_s, trajectory=trajectory)
    pilot = (gains["floor"], gains["capture_hz"]) if trajectory is not None else None
    trace = simulate(
        model,
        g,
        replace(loop, setpoint_rate_rad_s=math.radians(gains.get("setpoint_rate_deg_s", 0.0))),
        np.radians(targets),
        np.array([0.0, hold_s]),
        2.0 * hold_s,
        i_term0=I_SEED,
        exact=np.ones(1, dtype=bool),
        reference=None if pilot is None else reference_of(plant, loop, sc, [pilot], 1),
    )
    return trace.t, trace.theta[:, 0], trace.setpoint[:, 0]
