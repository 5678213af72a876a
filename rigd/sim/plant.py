"""The seed's beam equation with a first-order motor, integrated with RK4.

    θ̈ = (F_max·u_m·l_T − m·g·l_m·sin θ − k_v·θ̇ − k_a·θ̇²·sign θ̇) / J
    u̇_m = (u − u_m) / τ

θ is measured from rest (hanging), so the seed's φ does not appear.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rigd.config import PlantConfig


@dataclass(slots=True)
class PlantState:
    theta: float = 0.0  # rad
    omega: float = 0.0  # rad/s
    u_motor: float = 0.0  # thrust fraction actually produced, 0…1


class BeamPlant:
    def __init__(self, p: PlantConfig, state: PlantState | None = None) -> None:
        self.p = p
        self.s = state or PlantState()
        self.gravity_scale = 1.0  # cos of the stand's tip angle
        self.blocked = False  # the beam is held at its current angle (fault injection)
        self._stop = math.radians(p.stop_deg)

    def _deriv(self, theta: float, omega: float, u_m: float) -> tuple[float, float]:
        p = self.p
        torque = (
            p.f_max_n * u_m * p.l_t_m
            - p.mass_kg * p.g_m_s2 * self.gravity_scale * p.l_m_m * math.sin(theta)
            - p.k_v * omega
            - p.k_a * omega * abs(omega)
        )
        return omega, torque / p.j_kgm2

    def step(self, u_cmd: float, dt_s: float) -> PlantState:
        """Advance by ``dt_s`` with the commanded throttle ``u_cmd`` held constant."""
        s, p = self.s, self.p
        u_cmd = min(1.0, max(0.0, u_cmd))
        if p.motor_tau_s > 0.0:
            # The motor lag is linear: integrate it exactly, then use the mean
            # thrust over the step for the mechanics.
            decay = math.exp(-dt_s / p.motor_tau_s)
            u_next = u_cmd + (s.u_motor - u_cmd) * decay
        else:
            u_next = u_cmd
        u_mid = 0.5 * (s.u_motor + u_next)
        s.u_motor = u_next
        if self.blocked:
            s.omega = 0.0
            return s
        th, om = s.theta, s.omega
        k1t, k1o = self._deriv(th, om, u_mid)
        k2t, k2o = self._deriv(th + 0.5 * dt_s * k1t, om + 0.5 * dt_s * k1o, u_mid)
        k3t, k3o = self._deriv(th + 0.5 * dt_s * k2t, om + 0.5 * dt_s * k2o, u_mid)
        k4t, k4o = self._deriv(th + dt_s * k3t, om + dt_s * k3o, u_mid)
        s.theta = th + dt_s / 6.0 * (k1t + 2 * k2t + 2 * k3t + k4t)
        s.omega = om + dt_s / 6.0 * (k1o + 2 * k2o + 2 * k3o + k4o)
        if abs(s.theta) > self._stop:  # mechanical end stop: inelastic
            s.theta = math.copysign(self._stop, s.theta)
            s.omega = 0.0
        return s
