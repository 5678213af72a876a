"""The throttle: the lift's ramp, the setpoint's ramp, feed-forward and PID, the rest brake.

Which of them runs is the state's (the sequencer's); what they compute is here.
"""

from __future__ import annotations

import json
import math

from pydantic import ValidationError

from rigd.config import ControlConfig, RigConfig, TrajectoryConfig
from rigd.core.beam import curve, throttle_for
from rigd.core.estimator import Estimate
from rigd.core.inputs import RunInputs
from rigd.core.pid import Pid, PidGains, PidTerms
from rigd.core.records import SetpointEvent
from rigd.core.restbrake import RestBrake
from rigd.core.safety import State
from rigd.core.setpoint import Ramp, SetpointProfile
from rigd.core.trajectory import GYRO_WINDOW, Dynamics, LaggedRate, Reference
from rigd.units import NS


class Controller:
    def __init__(self, cfg: RigConfig) -> None:
        self.cfg = cfg
        c = cfg.control
        # The mode's own gains: in the trajectory mode the PID works on what the
        # reference leaves (θ − θ_ref, ω − ω_ref), a different loop from the pid mode's.
        g = c.trajectory if c.mode == "trajectory" else c
        self.pid = Pid(self._pid_gains(g))
        self._gains = ""  # the run's gains override (RunInputs.gains): none
        self.reference: Reference | None = None
        if c.mode == "trajectory" and cfg.model is not None:
            self.reference = Reference(Dynamics.of(cfg.model), c.trajectory)
        self._tracking = False  # the reference is flying this cycle (RUN, not resting)
        self._ref_live = False  # the reference's state is the beam's (started since)
        self._omega_ref_seen = LaggedRate(c.rate_window_frames)
        # the gyro's rate is the mean over the frame's interval: half a period late
        self._omega_ref_gyro = LaggedRate(GYRO_WINDOW)
        self.omega_ref: float | None = None
        self._theta_ref = 0.0
        # Where a reference starts: out of the lift, the beam's own rate (it is
        # climbing); after the ramp has flown (a rest, a slow descent), the ramp's:
        # the measured rate of a still beam is ORIENT8's noise (0.5 rad/s from one
        # 0.45° step in the rate fit), and a reference started on it lagged the
        # prediction by 1.6° all through the climb.
        self._from_lift = False
        self._ramp_rate = 0.0
        self.profile = SetpointProfile(c.setpoint_deg, c.profile)
        # The PID, the feed-forward and the rest brake command a share of full
        # thrust; the throttle is the propeller's curve's inverse of it (PX4's
        # THR_MDL_FAC), so the loop's gain is the same at every throttle. Without
        # a model's curve the two are the same.
        self._curve_k = None if cfg.model is None else cfg.model.curve_k
        # The thrust that holds 90°: the model's when there is one, else ks.
        self._hover_gain = c.ks if cfg.model is None else cfg.model.hover_gain
        self.rest_brake = RestBrake(self._hover_gain, cfg.loop.rate_hz)
        self._setpoint_rate = math.radians(c.setpoint_rate_deg_s)
        self.ramp = Ramp(self._setpoint_rate)
        self.u = 0.0
        self.terms: PidTerms | None = None
        self.target: float | None = None  # the setpoint the ramp is heading for (rad)

    def _pid_gains(self, g: ControlConfig | TrajectoryConfig) -> PidGains:
        i_band = math.radians(g.i_band_deg)
        return PidGains(g.kp, g.ki, g.kd, g.d_filter_hz, self.cfg.control.i_limit, i_band=i_band)

    def retune(self, gains: str) -> None:
        """Fly other gains for the mode than the config's (``rigd tune --fly``'s
        candidate, or back to the config's with ""), from this cycle on. The
        integrator keeps its trim; a reference in flight re-aims under its new
        limits. Gains that do not validate leave the config's: this runs inside the
        cycle, where an exception would stop the loop."""
        self._gains = gains
        c = self.cfg.control
        section: ControlConfig | TrajectoryConfig = c.trajectory if self.reference else c
        try:
            update = json.loads(gains) if gains else {}
            g = type(section).model_validate({**section.model_dump(), **update})
        except (ValueError, TypeError, ValidationError):
            g = section
        self.pid.gains = self._pid_gains(g)
        if isinstance(g, TrajectoryConfig) and self.reference is not None:
            self.reference.limits(g)
            if self._ref_live:
                self.reference.aim(self.reference.target)
        elif isinstance(g, ControlConfig):
            self._setpoint_rate = math.radians(g.setpoint_rate_deg_s)
            if self.cfg.model is None:
                self._hover_gain = g.ks

    def feed_forward(self, setpoint: float) -> float:
        return self._hover_gain * math.sin(setpoint)

    def _throttle(self, thrust: float) -> float:
        """The throttle that gives ``thrust`` (a share of full, 0…1)."""
        return throttle_for(self._curve_k, thrust, math.sqrt)

    @property
    def thrust(self) -> float:
        """The share of full thrust the last throttle commanded."""
        return curve(self._curve_k, self.u)

    def on_enter(self, st: State, est: Estimate, calibrated: bool) -> None:
        """A bumpless start of the PID where the beam is, on entering RUN or LANDING."""
        if st is State.RUN:
            self.ramp.reset(est.theta)
            ff = self.feed_forward(est.theta)
            self.pid.seed(self.thrust, est.theta, est.theta, est.omega, ff)
            self._ref_live = False
            self._from_lift = True
        elif st is State.LANDING:
            self.ramp.rate = math.radians(self.cfg.landing.rate_deg_s)
            # The landing is the ramp's, in either mode: slow and known. Out of the
            # trajectory mode the integrator held a trim on the reference's
            # feed-forward, not on the ramp's, so the PID is seeded afresh.
            if calibrated and (self.terms is None or self._ref_live):
                self._ref_live = False
                # Stopped straight out of the lift: land from where the beam is.
                ff = self.feed_forward(est.theta)
                self.ramp.reset(est.theta)
                self.pid.seed(self.thrust, est.theta, est.theta, est.omega, ff)

    def lift(self, in_state_s: float) -> float:
        """The lift: a throttle ramp up to its cap, before the axis is known."""
        cal = self.cfg.calibration
        return min(cal.lift_cap, cal.lift_ramp_per_s * in_state_s)

    def unwind(self, dt_s: float) -> float:
        """Landing straight out of the lift (no axis yet): the lift's ramp, down."""
        return max(0.0, self.u - self.cfg.calibration.lift_ramp_per_s * dt_s)

    def aim(
        self, run: RunInputs, running: bool, in_state_s: float, t_ns: int, cycle_index: int
    ) -> tuple[float, bool, SetpointEvent | None]:
        """Where the ramp heads, whether to rest, and the event of a new final value
        (replay measures each step by it). 0° when landing or resting, else the
        operator's or the experiment's target, else the profile's."""
        if run.gains != self._gains:
            self.retune(run.gains)
        rest = running and run.rest
        target = 0.0
        if running and not rest:
            target = self.profile.target(in_state_s) if run.target_rad is None else run.target_rad
            rate = run.target_rate_rad_s
            self.ramp.rate = self._setpoint_rate if rate is None else rate
        # An asked-for rate (an experiment's slow descent) is the ramp's to keep.
        self._tracking = (
            self.reference is not None and running and not rest and run.target_rate_rad_s is None
        )
        if target == self.target:
            return target, rest, None
        self.target = target
        if self.reference is not None and self._ref_live:
            self.reference.aim(target)
        event: SetpointEvent = {
            "t": t_ns / NS,
            "kind": "setpoint",
            "cycle": cycle_index,
            "target": target,
            "from": self.ramp.value,
        }
        return target, rest, event

    @property
    def setpoint(self) -> float:
        """What the PID steers to: the reference, or the ramp."""
        if self._tracking and self.reference is not None:
            return self._theta_ref
        return self.ramp.value

    def fly(self, target: float, rest: bool, est: Estimate, t_ns: int, dt_s: float) -> float:
        """The ramp's step toward the target, then the PID, or resting, the rest brake;
        in the trajectory mode, the reference's step and the PID on what it leaves."""
        if self._tracking:
            return self._track(target, est, dt_s)
        self._ref_live, self.omega_ref, self._from_lift = False, None, False
        before = self.ramp.value
        sp = self.ramp.step(target, dt_s)
        self._ramp_rate = (sp - before) / dt_s if dt_s > 0.0 else 0.0
        ff = self.feed_forward(sp)
        # Resting, the PID runs with a ceiling of 0, which holds its integrator at
        # zero at 0° (no feed-forward there), so that the hand-back is bumpless.
        self.terms = self.pid.update(sp, est.theta, est.omega, ff, dt_s, 0.0 if rest else None)
        if rest:
            return self._throttle(self.rest_brake.update(t_ns / NS, est.theta))
        self.rest_brake.reset()
        return self._throttle(self.terms.u)

    def _track(self, target: float, est: Estimate, dt_s: float) -> float:
        ref = self.reference
        assert ref is not None
        if not self._ref_live:
            # from where the beam is (bumpless: the PID seeded on entering RUN); the
            # gyro's rate is the beam's, rest or not
            omega = est.omega if self._from_lift or est.gyro else self._ramp_rate
            ref.start(est.theta, omega, self.u)
            ref.aim(target)
            self._omega_ref_seen.clear()
            self._omega_ref_gyro.clear()
            self._ref_live, self._from_lift = True, False
        # The beam now against the reference now; then the reference steps on.
        self._theta_ref = ref.theta
        # the fit lags the beam by half its window, and sees the reference as it was;
        # the gyro's rate by half a period (the interval's mean)
        fit, gyro = self._omega_ref_seen.push(ref.omega), self._omega_ref_gyro.push(ref.omega)
        self.omega_ref = gyro if est.gyro else fit
        point = ref.step(dt_s)
        self.ramp.reset(self._theta_ref)  # a hand-back to the ramp starts here
        # The pilot commands a throttle (its model has the curve); the PID adds thrust.
        ff = curve(self._curve_k, point.u_ff)
        self.terms = self.pid.update(
            self._theta_ref, est.theta, est.omega - self.omega_ref, ff, dt_s
        )
        self.rest_brake.reset()
        return self._throttle(self.terms.u)
