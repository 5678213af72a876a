"""Closed-loop simulation of many gain sets at once, vectorised with numpy.

Every array has one entry per simulated loop (a candidate gain set, or a
candidate on a perturbed model), so one Python step advances them all. The
loop reproduces what the daemon does (``rigd.core.pid`` and ``rigd.core.estimator``):
frames at the frame rate, quantised and noisy, used a frame late; the rate a
least-squares slope over the last frames; derivative on measurement through a
first-order filter; conditional integration that bleeds toward zero outside a band,
and an integrator limit; the output clamped to [0, 1]; the setpoint ramped. The
plant is the seed's beam with a first-order motor: RK4 over each loop period,
the motor's lag exact at every stage.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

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
    # How old the newest frame is when a cycle uses it, in frame periods. A fixed-rate
    # loop runs at a phase to the frames that nothing sets, anywhere from 0 to 1
    # period plus the transport; the tune takes the worst (with half a period, by
    # interpolation, it chose gains that the daemon flew with 1.2–7.9 % overshoot
    # for 1.9 % predicted).
    delay_frames: int = 1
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
    u_ff: Arr
    column: npt.NDArray[np.intp] | None = None

    def at(self, k: int) -> tuple[Arr, Arr, Arr]:
        """Period ``k``'s θ_ref, ω_ref seen and feed-forward, per loop."""
        if self.column is None:
            return self.theta[k], self.omega_seen[k], self.u_ff[k]
        c = self.column
        return self.theta[k, c], self.omega_seen[k, c], self.u_ff[k, c]


@dataclass
class Trace:
    t: Arr  # (T,)
    theta: Arr  # (T, N)
    u: Arr  # (T, N)
    setpoint: Arr  # (T, N)
    extra: dict[str, Arr] = field(default_factory=dict)


def per_inertia(m: BeamModel) -> BeamModel:
    """The model's torques divided by J once (the plant step needs accelerations)."""
    j = m.j_kgm2
    return BeamModel(j / j, m.mgl_nm / j, m.thrust_nm / j, m.k_v / j, m.k_a / j, m.motor_tau_s)


def _deriv(m: BeamModel, theta: Arr, omega: Arr, u_m: Arr) -> Arr:
    """θ̈ of a model from :func:`per_inertia` (J = 1)."""
    drag = omega * (m.k_v + m.k_a * np.abs(omega))
    return np.asarray(m.thrust_nm * u_m - m.mgl_nm * np.sin(theta) - drag, dtype=np.float64)


def step_plant(
    m: BeamModel, theta: Arr, omega: Arr, u_m: Arr, u: Arr, decay_half: Arr, dt: float
) -> tuple[Arr, Arr, Arr]:
    """One RK4 step of the beam (a model from :func:`per_inertia`) with the throttle
    ``u`` held: (θ, θ̇, u_m) after ``dt``. The motor's thrust at each stage is the
    first-order lag's exact value there (``decay_half`` = e^(−dt/2τ)), so a step
    can span a whole loop period: the lag is what needs small steps if it is
    averaged."""
    u_half = u + (u_m - u) * decay_half
    u_end = u + (u_half - u) * decay_half
    a1 = _deriv(m, theta, omega, u_m)
    o2 = omega + 0.5 * dt * a1
    a2 = _deriv(m, theta + 0.5 * dt * omega, o2, u_half)
    o3 = omega + 0.5 * dt * a2
    a3 = _deriv(m, theta + 0.5 * dt * o2, o3, u_half)
    o4 = omega + dt * a3
    a4 = _deriv(m, theta + dt * o3, o4, u_end)
    theta_next = theta + dt / 6.0 * (omega + 2 * o2 + 2 * o3 + o4)
    omega_next = omega + dt / 6.0 * (a1 + 2 * a2 + 2 * a3 + a4)
    # u_m after dt, as u_end but in one rounding (the bench's committed results were
    # computed with this expression)
    return theta_next, omega_next, u + (u_m - u) * decay_half**2


def simulate(
    model: BeamModel,
    gains: Gains,
    loop: LoopSpec,
    targets: Arr,
    step_times: Arr,
    duration_s: float,
    theta0: float = 0.0,
    setpoint_rate: Arr | None = None,
    i_term0: float = 0.0,
    noise_block: int = 1,
    exact: Arr | None = None,
    reference: RefTrace | None = None,
) -> Trace:
    """Run every loop for ``duration_s``; the target switches to ``targets[k]`` at
    ``step_times[k]`` (seconds, ascending; ``step_times[0]`` = 0). ``setpoint_rate``
    (rad/s, per loop) overrides the loop's ramp rate. Each run of ``noise_block``
    consecutive loops sees the same sensor noise (common random numbers: candidates
    are then compared on their gains, not on their luck with the noise). Loops where
    ``exact`` (per loop) is true see the angle without noise or quantisation, and
    get the throttle that the noise would give on average: a smooth function of
    the gains, where the noisy loops' outcomes are chaotic in them. With a
    ``reference`` (the trajectory mode) the PID steers to it, with its feed-forward,
    and its D term works on the rate less the reference's; ``targets`` are then
    the reference's business, and the ramp is not used."""
    n = np.broadcast(model.j_kgm2, gains.kp).shape or (1,)
    dt_loop = 1.0 / loop.rate_hz
    dt = dt_loop / loop.substeps
    steps = round(duration_s * loop.rate_hz)
    rng = np.random.default_rng(loop.seed)
    theta, omega, u_m = np.full(n, theta0), np.zeros(n), np.zeros(n)
    i_term, rate_f, u = np.full(n, i_term0), np.zeros(n), np.zeros(n)
    sp = np.full(n, theta0)
    ramp = (
        np.full(n, loop.setpoint_rate_rad_s)
        if setpoint_rate is None
        else np.broadcast_to(setpoint_rate, n)
    ) * dt_loop
    w = loop.rate_window
    tk = np.arange(w) - (w - 1) / 2.0
    slope_w = tk / (np.sum(tk**2) * (1.0 / loop.frame_rate_hz))  # LS slope weights
    # The last w + delay frames; the controller sees the ones `delay` frames old.
    delay = loop.delay_frames
    window = np.full((w + delay, *n), theta0)
    frames_per_loop = loop.frame_rate_hz / loop.rate_hz
    frame_clock = 0.0
    plant = per_inertia(model)
    decay_half = np.exp(-0.5 * dt / np.maximum(model.motor_tau_s, 1e-9))
    alpha = dt_loop / (dt_loop + 1.0 / (2 * np.pi * gains.d_filter_hz))
    # the expected throttle only where it is used (the exact loops: few of them)
    exact_at = np.flatnonzero(np.broadcast_to(exact, n)) if exact is not None else np.arange(0)
    sigma_u = np.broadcast_to(_output_noise(gains, loop, slope_w, alpha), n)[exact_at]
    out_t, out_th, out_u, out_sp = (
        np.empty(steps),
        np.empty((steps, *n)),
        np.empty((steps, *n)),
        np.empty((steps, *n)),
    )
    for k in range(steps):
        t = k * dt_loop
        target = targets[np.searchsorted(step_times, t, side="right") - 1]
        seen = window[:w]
        meas = seen[-1]
        # element-wise, not a matrix product: a loop's result must not depend on how
        # many others share its batch (BLAS may block a product by its size)
        rate = sum((slope_w[i] * seen[i] for i in range(w)), np.zeros(n))
        if reference is None:
            sp = sp + np.clip(target - sp, -ramp, ramp)
            ff = gains.ks * np.sin(sp)
        else:
            theta_ref, omega_seen, u_ff = reference.at(k)
            sp = np.broadcast_to(theta_ref, n).copy()
            ff = np.broadcast_to(u_ff, n)
            rate = rate - omega_seen
        rate_f = rate_f + alpha * (rate - rate_f)
        err = sp - meas
        p, d = gains.kp * err, -gains.kd * rate_f
        unclamped = p + i_term + d + ff
        frozen = ((unclamped >= 1.0) & (err > 0)) | ((unclamped <= 0.0) & (err < 0))
        # as rigd.core.pid: far from the setpoint the integrator bleeds toward zero
        bleed_max = gains.ki * gains.i_band_rad * dt_loop
        bleed = np.clip(i_term, -bleed_max, bleed_max)
        integrated = np.where(frozen, i_term, i_term + gains.ki * err * dt_loop)
        i_term = np.clip(
            np.where(np.abs(err) >= gains.i_band_rad, i_term - bleed, integrated),
            -gains.i_limit,
            gains.i_limit,
        )
        # as rigd.core.pid: I + FF stays inside the output range
        i_term = np.clip(i_term, 0.0 - ff, np.maximum(0.0 - ff, 1.0 - ff))
        total = p + i_term + d + ff
        u = np.clip(total, 0.0, 1.0)
        if exact_at.size:
            u[exact_at] = _expected_clip(total[exact_at], sigma_u)
        out_t[k], out_th[k], out_u[k], out_sp[k] = t, theta, u, sp
        for _ in range(loop.substeps):
            theta, omega, u_m = step_plant(plant, theta, omega, u_m, u, decay_half, dt)
        frame_clock += frames_per_loop
        if frame_clock >= 1.0 - 1e-9:  # a new frame this period
            frame_clock -= 1.0
            window = np.roll(window, -1, axis=0)
            window[-1] = _sense(theta, loop, rng, noise_block, exact)
    return Trace(out_t, out_th, out_u, out_sp)


def _output_noise(gains: Gains, loop: LoopSpec, slope_w: Arr, alpha: Arr) -> Arr:
    """The standard deviation of the PID's output that the sensor's noise and
    quantisation cause (independent frames; the D term's share through the rate
    fit's weights and the filter's noise gain α/(2 − α))."""
    sigma_theta = np.sqrt(loop.noise_rad**2 + loop.quant_rad**2 / 12.0)
    sigma_rate = sigma_theta * np.sqrt(np.sum(slope_w**2) * alpha / (2.0 - alpha))
    return np.asarray(np.hypot(gains.kp * sigma_theta, gains.kd * sigma_rate), dtype=np.float64)


def _expected_clip(x: Arr, sigma: Arr) -> Arr:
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


def _sense(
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
