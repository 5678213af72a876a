"""The trajectory mode's reference: the identified model, flown by a virtual pilot
that knows its state exactly, one step per cycle.

On a setpoint change the reference heads for the new target as fast as the
model allows with thrust to spare: full thrust (less a margin) toward it, or
the floor going down, then braking (upward that is gravity against the floor
of thrust: there is no reverse thrust; downward a share of the thrust above the
hover), switched where the braking just stops the model at the target, and a
linear capture that brings the thrust to the target's hover throttle as the
beam arrives. The throttle the virtual pilot
commands is the feed-forward: the model's own response to it *is* the
reference, so the feed-forward needs no inverse of the model, and the motor's
lag is in it. The PID works on what is left (θ − θ_ref, ω − ω_ref).

Pure and deterministic: the same floats in the same order give the same
reference, so ``rigd replay --verify`` reproduces a run exactly. No solve and no
search: a cycle heading toward the target integrates the lag's 3 τ once (six
RK4 steps) to place the switch, the switch's cycle twice, others none.
"""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass

from rigd.config import ModelConfig, TrajectoryConfig
from rigd.core import beam
from rigd.core.beam import Beam


@dataclass(frozen=True, slots=True)
class Dynamics(Beam[float]):
    """The stand's beam (rigd.core.beam) as the virtual pilot flies it: one beam,
    in floats, θ from rest."""

    @classmethod
    def of(cls, m: ModelConfig) -> Dynamics:
        if m.j_kgm2 is None or m.k_v is None or m.k_a is None or m.motor_tau_s is None:
            raise ValueError("the trajectory mode needs [model] j_kgm2, k_v, k_a and motor_tau_s")
        mgl, thrust = m.mass_kg * m.g_m_s2 * m.l_m_m, m.f_max_n * m.l_t_m
        return cls.per_inertia(m.j_kgm2, mgl, thrust, m.k_v, m.k_a, m.motor_tau_s, m.curve_k)

    @classmethod
    def per_inertia(
        cls,
        j_kgm2: float,
        mgl_nm: float,
        thrust_nm: float,
        k_v: float,
        k_a: float,
        tau_s: float,
        thrust_k: float | None = None,
    ) -> Dynamics:
        """From the torques (N·m, as ``rigd tune``'s Plant holds them) and J."""
        return cls(mgl_nm / j_kgm2, thrust_nm / j_kgm2, k_v / j_kgm2, k_a / j_kgm2, tau_s, thrust_k)

    def hover(self, theta: float) -> float:
        """The throttle that holds ``theta``."""
        return beam.throttle_for(
            self.thrust_k, self.gravity * math.sin(theta) / self.thrust, math.sqrt
        )

    def force(self, u: float) -> float:
        """The thrust's angular acceleration at the throttle (or motor state) ``u``."""
        return self.thrust * beam.thrust_of(self, u)

    def accel(self, theta: float, omega: float, u_m: float) -> float:
        return beam.accel(self, theta, omega, u_m, math.sin)

    def step(
        self, theta: float, omega: float, u_m: float, u: float, dt_s: float
    ) -> tuple[float, float, float]:
        """One RK4 step with the throttle ``u`` held (rigd.core.beam)."""
        tau = self.motor_tau_s
        decay_half = math.exp(-0.5 * dt_s / tau) if tau > 0.0 else 0.0
        return beam.step(self, theta, omega, u_m, u, decay_half, dt_s, math.sin)


_LAG_STEPS = 6  # half a motor lag each: the lag's first 3 τ, integrated


class Phase(enum.Enum):
    TOWARD = "toward"  # full thrust (or the floor) toward the target
    BRAKE = "brake"  # the floor upward, a share of the headroom downward
    CAPTURE = "capture"  # linear, onto the target's hover throttle


@dataclass(frozen=True, slots=True)
class RefPoint:
    theta: float  # rad
    omega: float  # rad/s
    u_ff: float  # the throttle the model needs here (the virtual pilot's command)


class Reference:
    """The reference's state and its virtual pilot. :meth:`start` on entering RUN,
    :meth:`aim` on a new target, :meth:`step` once a cycle."""

    def __init__(self, dyn: Dynamics, cfg: TrajectoryConfig) -> None:
        self.dyn = dyn
        self.limits(cfg)
        self.theta = self.omega = self.u_m = 0.0
        self.target = 0.0
        self.phase = Phase.CAPTURE
        self._gains = (0.0, 0.0, 0.0)
        self._up = True
        self._brake_down = 0.0

    def limits(self, cfg: TrajectoryConfig) -> None:
        """The pilot's limits (on a change of gains mid-run, re-aim after it)."""
        self.u_floor = cfg.floor
        self.u_ceiling = 1.0 - cfg.margin
        self._capture_rad_s = cfg.capture_hz * 2.0 * math.pi
        self._descent_brake = cfg.descent_brake

    def start(self, theta: float, omega: float, u_m: float) -> None:
        """Begin where the beam is, holding it there (bumpless)."""
        self.theta, self.omega, self.u_m = theta, omega, u_m
        self.aim(theta)

    def aim(self, target: float) -> None:
        """A new target: from the reference's own state (it is continuous), toward
        it unless the capture alone can reach it inside the limits."""
        self.target = target
        self._up = target > self.theta
        hover = self.dyn.hover(target)
        # Braking a descent with full thrust stops the beam within one lag, the capture
        # then meets the thrust still decaying and the beam turns back up: a share of
        # the headroom above the hover throttle brakes longer and ends nearer rest
        # (90→30°: 0.455 s and 2.8 % past at full thrust; 0.315 s and 0.7 % at 0.15).
        self._brake_down = hover + self._descent_brake * (self.u_ceiling - hover)
        self._gains = _capture_gains(self.dyn, target, self._capture_rad_s)
        lin = self._linear()
        inside = self.u_floor < lin < self.u_ceiling
        self.phase = Phase.CAPTURE if inside else Phase.TOWARD

    def step(self, dt_s: float) -> RefPoint:
        """The command for the coming period, and the model advanced over it."""
        u = self._command(dt_s)
        self.theta, self.omega, self.u_m = self.dyn.step(self.theta, self.omega, self.u_m, u, dt_s)
        return RefPoint(self.theta, self.omega, u)

    def _command(self, dt_s: float) -> float:
        toward, brake = (
            (self.u_ceiling, self.u_floor) if self._up else (self.u_floor, self._brake_down)
        )
        if self.phase is Phase.TOWARD:
            share = self._toward_share(toward, brake, dt_s)
            if share >= 1.0:
                return toward
            # The switch falls inside this period: the period's command is the share
            # of it before the switch (through the lag, nearly the same impulse), so
            # that the braking stops the model at the target, not a period's worth
            # of full thrust (several degrees, at 200 Hz) past or short of it.
            self.phase = Phase.BRAKE
            return brake + share * (toward - brake)
        if self.phase is Phase.BRAKE:
            if not self._capture_can_stop():
                return brake
            self.phase = Phase.CAPTURE
        return min(self.u_ceiling, max(self.u_floor, self._linear()))

    def _toward_share(self, toward: float, brake: float, dt_s: float) -> float:
        """How much of this period may still go toward the target: 1 if braking can
        wait for the next period, else the share that leaves the braking to stop
        the model exactly at the target (a secant between braking now and braking
        next period: the margin is smooth in the share)."""
        after_toward = self._margin(brake, toward, dt_s)
        if after_toward < 0.0:
            return 1.0
        after_brake = self._margin(brake, brake, dt_s)
        if after_brake >= 0.0:
            return 0.0
        return after_brake / (after_brake - after_toward)

    def _margin(self, u: float, first: float, dt_s: float) -> float:
        """How far past the target (rad; negative: short of it) the model stops,
        commanded ``first`` for one period and ``u`` from then on.

        The motor's lag decides most of it (at full thrust, the thrust still to
        decay after a switch adds several rad/s) and acts within a few τ: the
        first 3 τ are integrated (six RK4 steps), and a stop inside them is
        placed by its last step's deceleration. Past them, ½ω² − W(θ), with W the
        work that the thrust ``u`` and gravity do from θ to the target, is the
        energy left at the target: constant under a constant thrust without drag,
        with the rest of the lag counted as if at once (exact for a constant
        deceleration), and turned into an angle by the deceleration there. Drag is
        left out: it brakes a little more, and the capture takes up the difference."""
        d = self.dyn
        sign = 1.0 if self._up else -1.0
        tau = max(d.motor_tau_s, 1e-3)
        state = (self.theta, self.omega, self.u_m)
        for k in range(_LAG_STEPS + 1):
            command, h = (first, dt_s) if k == 0 else (u, 0.5 * tau)
            theta, omega, u_m = d.step(*state, command, h)
            if sign * omega <= 0.0 < sign * state[1]:
                a = d.accel(*state)
                stop = state[0] - state[1] * state[1] / (2.0 * a) if a * sign < 0.0 else theta
                return sign * (stop - self.target)
            state = (theta, omega, u_m)
        theta, omega, u_m = state
        kick = d.thrust * (beam.thrust_of(d, u_m) - beam.thrust_of(d, u)) * tau
        theta_e, omega_e = theta - kick * tau, omega + kick
        work = d.gravity * (math.cos(theta_e) - math.cos(self.target)) + d.force(u) * (
            theta_e - self.target
        )
        decel = abs(d.force(u) - d.gravity * math.sin(self.target))
        return (0.5 * omega_e * omega_e - work) / max(decel, 1e-6)

    def _capture_can_stop(self) -> bool:
        """The capture takes over where the thrust, commanded to the target's hover
        throttle now, would stop the beam as its lag catches up: the capture starts
        near rest, inside its linear range, instead of braking with authority it
        does not have."""
        d = self.dyn
        share = beam.thrust_of(d, self.u_m) - beam.thrust_of(d, d.hover(self.target))
        kick = d.thrust * share * d.motor_tau_s
        omega_e = self.omega + kick
        return omega_e * (1.0 if self._up else -1.0) <= 0.0

    def _linear(self) -> float:
        k_theta, k_omega, k_u = self._gains
        u_f = self.dyn.hover(self.target)
        return (
            u_f
            - k_theta * (self.theta - self.target)
            - k_omega * self.omega
            - k_u * (self.u_m - u_f)
        )


def _capture_gains(dyn: Dynamics, target: float, pole_rad_s: float) -> tuple[float, float, float]:
    """State feedback u = u_f − k·x on the model linearised at the target, with
    x = (θ − θ_t, ω, u_m − u_f), placing all three poles at −``pole_rad_s``:
    critically damped, no overshoot of its own. The open loop's characteristic
    gravity's stiffness there is g·cos θ_t; the motor's input gain b = thrust·f'(u_f)/τ,
    the thrust curve's slope at the target's hover throttle."""
    tau = max(dyn.motor_tau_s, 1e-3)
    g_lin = dyn.gravity * math.cos(target)
    p = pole_rad_s
    c2, c1, c0 = 3 * p, 3 * p * p, p**3  # (s + p)³
    b = dyn.thrust * beam.slope(dyn.thrust_k, dyn.hover(target)) / tau
    # Closed loop: s³ + (k_v + c) s² + (k_v c + g_lin + b k_ω) s + (g_lin c + b k_θ),
    # c = (1 + k_u)/τ
    k_u = (c2 - dyn.k_v) * tau - 1.0
    c = (1.0 + k_u) / tau
    k_omega = (c1 - dyn.k_v * c - g_lin) / b
    k_theta = (c0 - g_lin * (1.0 + k_u) / tau) / b
    return k_theta, k_omega, k_u


# The gyro's rate (docs/protocol.md) is its mean over the interval before the frame:
# it lags the beam as a two-point slope does, half a period.
GYRO_WINDOW = 2


class LaggedRate:
    """The reference's rate as the measured rate sees it. The rate is a
    least-squares slope over the last ``window`` frames: it lags the beam by half
    the window, so the reference's is compared as it was then (else, climbing at
    400 rad/s², the D term would fight the climb by several rad/s of lag)."""

    def __init__(self, window: int) -> None:
        self._lag = (window - 1) / 2.0
        self._whole = int(self._lag)
        self._rates: deque[float] = deque(maxlen=self._whole + 2)

    def clear(self) -> None:
        self._rates.clear()

    def push(self, omega: float) -> float:
        """Add this cycle's reference rate; the rate ``window``/2 cycles ago."""
        rates, whole = self._rates, self._whole
        rates.append(omega)
        if len(rates) < whole + 2:
            return rates[0]
        frac = self._lag - whole
        return rates[-1 - whole] * (1.0 - frac) + rates[-2 - whole] * frac
