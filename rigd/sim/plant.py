"""The simulated stand's beam: the equation of rigd.core.beam, which the tune's
batch and the trajectory reference share, with what only a real stand has: the
mechanical end stops, a beam held still (fault injection) and a tipped stand
(gravity scaled by the cosine of the tip). θ is measured from rest (hanging),
so the seed's φ does not appear.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from rigd.config import PlantConfig
from rigd.core import beam
from rigd.core.beam import Beam


@dataclass(slots=True)
class PlantState:
    theta: float = 0.0  # rad
    omega: float = 0.0  # rad/s
    u_motor: float = 0.0  # the motor's state, 0…1 (thrust is the curve's of it)


def beam_of(p: PlantConfig) -> Beam[float]:
    """The simulated beam per unit inertia."""
    # k = 0: a linear propeller, without the curve's arithmetic
    return Beam.of_torques(*p.torques(), p.thrust_k or None)


class BeamPlant:
    def __init__(self, p: PlantConfig, state: PlantState | None = None) -> None:
        self.p = p
        self.s = state or PlantState()
        self.gravity_scale = 1.0  # cos of the stand's tip angle
        self.blocked = False  # the beam is held at its current angle (fault injection)
        self._stop = math.radians(p.stop_deg)
        self._upright = beam_of(p)
        self._beam = (1.0, self._upright)  # (gravity scale, the beam at it)

    def _at_tip(self) -> Beam[float]:
        scale, b = self._beam
        if scale != self.gravity_scale:
            b = replace(self._upright, gravity=self._upright.gravity * self.gravity_scale)
            self._beam = (self.gravity_scale, b)
        return b

    def step(self, u_cmd: float, dt_s: float) -> PlantState:
        """Advance by ``dt_s`` with the commanded throttle ``u_cmd`` held constant."""
        s, tau = self.s, self.p.motor_tau_s
        u_cmd = min(1.0, max(0.0, u_cmd))
        decay_half = math.exp(-0.5 * dt_s / tau) if tau > 0.0 else 0.0
        if self.blocked:
            s.u_motor = u_cmd + (s.u_motor - u_cmd) * decay_half * decay_half
            s.omega = 0.0
            return s
        s.theta, s.omega, s.u_motor = beam.step(
            self._at_tip(), s.theta, s.omega, s.u_motor, u_cmd, decay_half, dt_s, math.sin
        )
        if abs(s.theta) > self._stop:  # mechanical end stop: inelastic
            s.theta = math.copysign(self._stop, s.theta)
            s.omega = 0.0
        return s
