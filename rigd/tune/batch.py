"""Closed-loop simulation of many gain sets at once, vectorised with numpy.

Every array has one entry per simulated loop (a candidate gain set, or a
candidate on a perturbed model), so one Python step advances them all. The
loop reproduces what the daemon does (``rigd.core.pid`` and ``rigd.core.estimator``):
frames at the frame rate, quantised and noisy, used a frame late; the rate a
least-squares slope over the last frames, or (``LoopSpec.gyro``) the device's
gyro with the angle fused with it (``rigd.core.fusion``); derivative on measurement through a
first-order filter; conditional integration that bleeds toward zero outside a band,
and an integrator limit; the output clamped to [0, 1]; the setpoint ramped. The
plant is the seed's beam with a first-order motor: RK4 over each loop period,
the motor's lag exact at every stage.

This module holds the loop's parameters, the plant's step and the sensor; the
run itself, advanced in stretches, is :mod:`rigd.tune.batchrun`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from rigd.core.beam import Beam, step
from rigd.core.fusion import correction_gain
from rigd.core.protocol import RATE_SCALE

RATE_STEP = 1.0 / RATE_SCALE  # rad/s: one count of the frames' rate

Arr = npt.NDArray[np.float64]


@dataclass
class BeamModel:
    """Per-loop plant parameters (arrays broadcast against each other)."""

    j_kgm2: Arr
    mgl_nm: Arr  # m·g·l_m
    thrust_nm: Arr  # F_max·l_T
    k_v: Arr
    k_a: Arr
    motor_tau_s: Arr
    # The propeller's thrust curve (rigd.core.beam); None: linear. The loop commands
    # thrust and maps it through the curve's inverse, as the daemon's cycle does.
    thrust_k: Arr | None = None


@dataclass
class Gains:
    kp: Arr
    ki: Arr
    kd: Arr
    ks: Arr  # feed-forward on sin(setpoint)
    d_filter_hz: Arr
    i_limit: Arr
    i_band_rad: Arr | float = np.inf


@dataclass(frozen=True)
class LoopSpec:
    rate_hz: float = 200.0
    frame_rate_hz: float = 200.0
    quant_rad: float = 1.0 / 127.0  # ORIENT8: one step of a matrix element
    noise_rad: float = 0.002
    rate_window: int = 4
    # The device sends its gyro's rate and the cycle flies on it (control.rate_source):
    # the rate the frame's own, in RATE_SCALE counts; the angle a complementary
    # filter of the matrices' and the rate's, with time constant fusion_tau_s.
    gyro: bool = False
    fusion_tau_s: float = 0.5
    # How old the newest frame is when a cycle uses it, in frame periods. A fixed-rate
    # loop runs at a phase to the frames that nothing sets, anywhere from 0 to 1
    # period plus the transport; the tune takes the worst (with half a period, by
    # interpolation, it chose gains that the daemon flew with 1.2–7.9 % overshoot
    # for 1.9 % predicted).
    delay_frames: int = 1
    # the device's attitude lags the beam by its sensor's low-pass ([model]
    # sensor_lag_s): the frames carry the lagged angle
    sensor_lag_s: float = 0.0
    setpoint_rate_rad_s: float = np.radians(120.0)
    # RK4 steps of the plant per loop period. One is enough: with the motor's lag
    # exact at each stage, one step a period stays within 1e-4° of 50 a period over
    # the tune's three steps (the motor averaged over each step, as the simulated
    # rig does it at 1 kHz, was within 1e-2°).
    substeps: int = 1
    seed: int = 0


@dataclass(frozen=True)
class RefTrace:
    """The trajectory mode's references, one row a loop period: θ_ref, ω_ref as the
    rate fit sees it, and the feed-forward. A reference is the model the daemon
    believes, flown by its virtual pilot: it depends on the pilot's limits, not on
    the gains, so a few columns serve every loop (``column``: each loop's; None:
    one reference, arrays of shape (T,))."""

    theta: Arr
    omega_seen: Arr
    ff: Arr  # the pilot's throttle as a share of thrust: the PID's feed-forward
    column: npt.NDArray[np.intp] | None = None

    def at(self, k: int) -> tuple[Arr, Arr, Arr]:
        """Period ``k``'s θ_ref, ω_ref seen and feed-forward, per loop."""
        if self.column is None:
            return self.theta[k], self.omega_seen[k], self.ff[k]
        c = self.column
        return self.theta[k, c], self.omega_seen[k, c], self.ff[k, c]


@dataclass
class Trace:
    t: Arr  # (T,)
    theta: Arr  # (T, N)
    u: Arr  # (T, N)
    setpoint: Arr  # (T, N)
    extra: dict[str, Arr] = field(default_factory=dict)


def per_inertia(m: BeamModel) -> Beam[Arr]:
    """The model per unit inertia, as the beam's step takes it (rigd.core.beam)."""
    return Beam.of_torques(m.j_kgm2, m.mgl_nm, m.thrust_nm, m.k_v, m.k_a, m.motor_tau_s, m.thrust_k)


def step_plant(
    beam: Beam[Arr], theta: Arr, omega: Arr, u_m: Arr, u: Arr, decay_half: Arr, dt: float
) -> tuple[Arr, Arr, Arr]:
    """One RK4 step of every loop's beam with the throttle ``u`` held (rigd.core.beam)."""
    return step(beam, theta, omega, u_m, u, decay_half, dt, np.sin)


def fusion_gain(loop: LoopSpec) -> float:
    """The complementary filter's weight on each frame's matrix angle, frames
    1/frame_rate_hz apart (rigd.core.fusion)."""
    return correction_gain(1.0 / loop.frame_rate_hz, loop.fusion_tau_s)


def output_noise(gains: Gains, loop: LoopSpec, slope_w: Arr, alpha: Arr) -> Arr:
    """The standard deviation of the PID's output that the sensor's noise and
    quantisation cause (independent frames; the D term's share through the rate
    fit's weights and the filter's noise gain α/(2 − α)). With the gyro, the angle's
    noise through the fusion's low-pass, the rate's the gyro's counts'."""
    sigma_theta = np.sqrt(loop.noise_rad**2 + loop.quant_rad**2 / 12.0)
    if loop.gyro:
        k = fusion_gain(loop)
        sigma_theta = sigma_theta * np.sqrt(k / (2.0 - k))
        sigma_rate = RATE_STEP / np.sqrt(12.0) * np.sqrt(alpha / (2.0 - alpha))
    else:
        sigma_rate = sigma_theta * np.sqrt(np.sum(slope_w**2) * alpha / (2.0 - alpha))
    return np.asarray(np.hypot(gains.kp * sigma_theta, gains.kd * sigma_rate), dtype=np.float64)


def expected_clip(x: Arr, sigma: Arr) -> Arr:
    """E[clip(x + ε, 0, 1)] for ε ~ N(0, σ²): what a noisy output clamped to the
    throttle's range gives on average. The beam integrates thrust, so the mean is
    what moves it, and near the floor it is not the clamp of the mean: noise there
    is rectified into thrust (during a step's coast, into overshoot)."""
    from scipy.special import ndtr  # the tune extra's

    sigma = np.maximum(sigma, 1e-12)  # no noise: the plain clamp, in the limit

    def ramp(m: Arr) -> Arr:  # E[max(0, m + ε)]
        z = m / sigma
        return np.asarray(m * ndtr(z) + sigma * np.exp(-0.5 * z * z) / np.sqrt(2 * np.pi))

    return np.asarray(ramp(x) - ramp(x - 1.0), dtype=np.float64)


def sense(
    theta: Arr, loop: LoopSpec, rng: np.random.Generator, noise_block: int, exact: Arr | None
) -> Arr:
    """The angle as a frame reports it: noisy, then quantised; exactly, where
    ``exact`` says so (the noise is drawn for those loops too, so every other loop
    sees the same draws either way)."""
    noisy = theta
    if loop.noise_rad:
        draw = rng.normal(scale=loop.noise_rad, size=theta.shape[0] // noise_block)
        noisy = theta + np.repeat(draw, noise_block)
    if loop.quant_rad:
        noisy = np.round(noisy / loop.quant_rad) * loop.quant_rad
    return noisy if exact is None else np.where(exact, theta, noisy)
