"""The batched closed loop as a run that can be advanced in stretches and thinned.

:func:`simulate` flies every loop for a whole duration. The tune's search needs
less: most of its trial candidates lose to their parents, and many are plainly
losing a second into the first step. :class:`BatchRun` advances every loop by a
stretch of periods at a time, and :meth:`BatchRun.keep` drops loops whose outcome
is already decided, so that the rest of the run carries only the live ones.

Dropping loops changes nothing for the others: every array is element-wise in the
loops (a loop's result never depends on its batch, ``rigd.tune.batch``), and the
sensor noise is drawn per noise block, whose count does not change when each
block loses the same loops.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import TypeVar

import numpy as np
import numpy.typing as npt

from rigd.core.beam import Beam, lag_terms, lagged, throttle_for
from rigd.tune.batch import (
    RATE_STEP,
    Arr,
    BeamModel,
    Gains,
    LoopSpec,
    RefTrace,
    Trace,
    expected_clip,
    fusion_gain,
    output_noise,
    per_inertia,
    sense,
    step_plant,
)

_P = TypeVar("_P", Gains, Beam[Arr])


@dataclass
class _LoopState:
    """Everything one loop carries from period to period, one entry per loop."""

    theta: Arr
    omega: Arr
    u_m: Arr
    i_term: Arr
    rate_f: Arr
    sp: Arr
    window: Arr  # (w + delay, N): the angle each of the last periods saw, oldest first
    latest: Arr  # the latest frame's angle (with the gyro: fused)
    sensed: Arr  # the angle the device's sensor reports (the beam's, lagged)
    rates: Arr  # (w + delay, N): with the gyro, the rate each of the last periods saw
    latest_rate: Arr  # the latest frame's gyro rate
    frame_true: Arr  # with the gyro: the sensed angle at the latest frame


class BatchRun:
    """Loops that advance together; arguments as :func:`simulate`'s."""

    def __init__(
        self,
        model: BeamModel,
        gains: Gains,
        loop: LoopSpec,
        targets: Arr,
        step_times: Arr,
        theta0: float = 0.0,
        setpoint_rate: Arr | None = None,
        i_term0: float = 0.0,
        noise_block: int = 1,
        exact: Arr | None = None,
        reference: RefTrace | None = None,
    ) -> None:
        n = np.broadcast(model.j_kgm2, gains.kp).shape or (1,)
        self.loop, self.targets, self.step_times = loop, targets, step_times
        self.dt_loop = 1.0 / loop.rate_hz
        self.rng = np.random.default_rng(loop.seed)
        self.noise_block = noise_block
        self.k = 0  # loop periods flown
        self.frame_clock = 0.0
        w = loop.rate_window
        tk = np.arange(w) - (w - 1) / 2.0
        # the daemon fits its rate to the angle as each cycle saw it, one loop period
        # apart, whatever the frame rate (rigd.core.cycle.perception, fit_rate)
        self.slope_w = tk / (np.sum(tk**2) * self.dt_loop)  # LS slope weights
        self.s = _LoopState(
            np.full(n, theta0),
            np.zeros(n),
            np.zeros(n),
            np.full(n, i_term0),
            np.zeros(n),
            np.full(n, theta0),
            np.full((w + loop.delay_frames, *n), theta0),
            np.full(n, theta0),
            np.full(n, theta0),
            np.zeros((w + loop.delay_frames, *n)),
            np.zeros(n),
            np.full(n, theta0),
        )
        self.fusion_k = fusion_gain(loop)
        rate = loop.setpoint_rate_rad_s if setpoint_rate is None else setpoint_rate
        self.ramp = np.broadcast_to(rate, n) * self.dt_loop
        self.gains = _per_loop(gains, n)
        self.plant = _per_loop(per_inertia(model), n)
        dt = self.dt_loop / loop.substeps
        self.lag = lag_terms(loop.sensor_lag_s, dt) if loop.sensor_lag_s > 0 else None
        self.decay_half = np.broadcast_to(
            np.exp(-0.5 * dt / np.maximum(model.motor_tau_s, 1e-9)), n
        )
        self.alpha = np.broadcast_to(
            self.dt_loop / (self.dt_loop + 1.0 / (2 * np.pi * self.gains.d_filter_hz)), n
        )
        self.exact = np.broadcast_to(np.zeros(n, bool) if exact is None else exact, n)
        self.has_exact = exact is not None
        # the expected throttle only where it is used (the exact loops: few of them)
        self.sigma_u = np.broadcast_to(output_noise(self.gains, loop, self.slope_w, self.alpha), n)
        self.reference = reference

    @property
    def loops(self) -> int:
        return int(self.s.theta.shape[0])

    def keep(self, live: npt.NDArray[np.bool_]) -> None:
        """Fly on only the loops where ``live``; each noise block must keep as many."""
        blocks = self.loops // self.noise_block
        kept = np.count_nonzero(live.reshape(blocks, self.noise_block), axis=1)
        assert np.all(kept == kept[0]), "each noise block keeps the same number of loops"
        self.s = _LoopState(*(getattr(self.s, f.name)[..., live] for f in fields(self.s)))
        self.ramp, self.decay_half = self.ramp[live], self.decay_half[live]
        self.alpha, self.exact, self.sigma_u = (
            self.alpha[live],
            self.exact[live],
            self.sigma_u[live],
        )
        self.gains, self.plant = _select(self.gains, live), _select(self.plant, live)
        if self.reference is not None and self.reference.column is not None:
            self.reference = replace(self.reference, column=self.reference.column[live])
        self.noise_block = int(kept[0])

    def advance(self, periods: int) -> Trace:
        """Fly ``periods`` loop periods; their trace (t, θ, u, setpoint per period)."""
        n = self.loops
        out = Trace(
            np.empty(periods),
            np.empty((periods, n)),
            np.empty((periods, n)),
            np.empty((periods, n)),
        )
        exact_at = np.flatnonzero(self.exact)
        sigma_u = self.sigma_u[exact_at]
        for j in range(periods):
            t = self.k * self.dt_loop
            total, sp = self._control(t)
            u = _clip(total, 0.0, 1.0)
            if exact_at.size:
                u[exact_at] = expected_clip(total[exact_at], sigma_u)
            if self.plant.thrust_k is not None:  # thrust commanded: the throttle that gives it
                u = throttle_for(self.plant.thrust_k, u, np.sqrt)
            out.t[j], out.theta[j], out.u[j], out.setpoint[j] = t, self.s.theta, u, sp
            self._fly(u)
            self.k += 1
        return out

    def _control(self, t: float) -> tuple[Arr, Arr]:
        """This period's PID (as rigd.core.pid) on the frame a delay old: its output
        before the throttle's clamp, and the setpoint."""
        s, g, n = self.s, self.gains, self.loops
        w = self.loop.rate_window
        target = self.targets[np.searchsorted(self.step_times, t, side="right") - 1]
        seen = s.window[:w]
        meas = seen[-1]
        # element-wise, not a matrix product: a loop's result must not depend on how
        # many others share its batch (BLAS may block a product by its size)
        if self.loop.gyro:  # the frame's own rate, as old as its angle
            rate = s.rates[w - 1].copy()
        else:
            rate = self.slope_w[0] * seen[0]
            for i in range(1, w):
                rate += self.slope_w[i] * seen[i]
        if self.reference is None:
            s.sp = s.sp + _clip(target - s.sp, -self.ramp, self.ramp)
            ff = g.ks * np.sin(s.sp)
        else:
            theta_ref, omega_seen, ref_ff = self.reference.at(self.k)
            s.sp = np.broadcast_to(theta_ref, n).copy()
            ff = np.broadcast_to(ref_ff, n)
            rate = rate - omega_seen
        s.rate_f = s.rate_f + self.alpha * (rate - s.rate_f)
        err = s.sp - meas
        p, d = g.kp * err, -g.kd * s.rate_f
        unclamped = p + s.i_term + d + ff
        frozen = ((unclamped >= 1.0) & (err > 0)) | ((unclamped <= 0.0) & (err < 0))
        # as rigd.core.pid: far from the setpoint the integrator bleeds toward zero
        bleed_max = g.ki * g.i_band_rad * self.dt_loop
        bleed = _clip(s.i_term, -bleed_max, bleed_max)
        integrated = np.where(frozen, s.i_term, s.i_term + g.ki * err * self.dt_loop)
        s.i_term = _clip(
            np.where(np.abs(err) >= g.i_band_rad, s.i_term - bleed, integrated),
            -g.i_limit,
            g.i_limit,
        )
        # as rigd.core.pid: I + FF stays inside the output range
        s.i_term = _clip(s.i_term, 0.0 - ff, np.maximum(0.0 - ff, 1.0 - ff))
        return p + s.i_term + d + ff, s.sp

    def _fly(self, u: Arr) -> None:
        """The plant over one period with ``u`` held, a frame when one is due, and the
        angle the next period sees: the latest frame's (the same frame twice when
        frames are slower than the loop, the newest of several when faster)."""
        s, loop = self.s, self.loop
        dt = self.dt_loop / loop.substeps
        for _ in range(loop.substeps):
            before = s.theta
            s.theta, s.omega, s.u_m = step_plant(
                self.plant, s.theta, s.omega, s.u_m, u, self.decay_half, dt
            )
            if self.lag is not None:
                s.sensed = lagged(s.sensed, before, s.theta, *self.lag)
        self.frame_clock += loop.frame_rate_hz / loop.rate_hz
        if self.frame_clock >= 1.0 - 1e-9:  # a new frame this period (the newest of any)
            self.frame_clock -= int(self.frame_clock + 1e-9)
            exact = self.exact if self.has_exact else None
            true = s.theta if self.lag is None else s.sensed
            matrix = sense(true, loop, self.rng, self.noise_block, exact)
            s.latest = self._fused(true, matrix, exact) if loop.gyro else matrix
        s.window[:-1] = s.window[1:]  # the oldest period out (numpy copies the overlap)
        s.window[-1] = s.latest
        if loop.gyro:
            s.rates[:-1] = s.rates[1:]
            s.rates[-1] = s.latest_rate

    def _fused(self, true: Arr, matrix: Arr, exact: Arr | None) -> Arr:
        """The frame's gyro rate, the sensed angle's mean rate since the last frame (in
        the frame's counts; exact where ``exact``), kept; and the fused angle, as
        rigd.core.fusion makes it from the last (s.latest) and the matrix's."""
        s = self.s
        dt = 1.0 / self.loop.frame_rate_hz
        rate_true = (true - s.frame_true) / dt
        s.frame_true = true
        rate = np.round(rate_true / RATE_STEP) * RATE_STEP
        if exact is not None:
            rate = np.where(exact, rate_true, rate)
        s.latest_rate = rate
        predicted = s.latest + rate * dt
        return predicted + self.fusion_k * (matrix - predicted)


def _clip(x: Arr, lo: Arr | float, hi: Arr | float) -> Arr:
    """np.clip's values (NaN stays NaN; lo > hi gives hi) in two ufunc calls: np.clip
    itself goes through three Python layers first, which at a thousand loops cost
    as much as the clipping, five times a period."""
    return np.minimum(np.maximum(x, lo), hi)


def _per_loop(params: _P, n: tuple[int, ...]) -> _P:
    """Every field as an array of one entry per loop (keep() can then select)."""
    return replace(
        params,
        **{
            f.name: np.broadcast_to(getattr(params, f.name), n)
            for f in fields(params)
            if getattr(params, f.name) is not None  # a linear beam's curve
        },
    )


def _select(params: _P, live: npt.NDArray[np.bool_]) -> _P:
    return replace(
        params,
        **{
            f.name: getattr(params, f.name)[live]
            for f in fields(params)
            if getattr(params, f.name) is not None
        },
    )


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
    run = BatchRun(
        model,
        gains,
        loop,
        targets,
        step_times,
        theta0,
        setpoint_rate,
        i_term0,
        noise_block,
        exact,
        reference,
    )
    return run.advance(round(duration_s * loop.rate_hz))
