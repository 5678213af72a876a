"""The stand's beam, written once: the simulated rig, the tune's batch and the
trajectory mode's reference all step this.

    θ̈ = thrust·f(u_m) − gravity·sin θ − k_v·θ̇ − k_a·θ̇·|θ̇|      per unit inertia, θ from rest
    τ·u̇_m = u − u_m                                              the motor, first order
    f(u) = u + k·(u² − u)                                        the propeller's thrust curve

``f`` is PX4's ``THR_MDL_FAC`` model, (1 − k)·u + k·u²: thrust grows about with
the square of the motor's speed, so k = 0 is a linear propeller and k near 0.65
(ArduPilot's ``MOT_THST_EXPO`` default) a real one.

The same text serves one beam in Python floats and a batch of them in numpy
arrays: it uses only the arithmetic both share, and takes ``sin`` (``math.sin``
or ``np.sin``). The RK4 step takes the motor's thrust at each stage from the
lag's exact solution, so one step may span a whole loop period: the lag is what
would need small steps if it were averaged.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np
import numpy.typing as npt

Arr = npt.NDArray[np.float64]
X = TypeVar("X", float, Arr)


@dataclass(frozen=True, slots=True)
class Beam(Generic[X]):
    """The beam per unit inertia (floats for one beam, arrays for a batch)."""

    gravity: X  # m·g·l_m / J, rad/s²
    thrust: X  # F_max·l_T / J, rad/s² at full thrust
    k_v: X  # viscous drag / J, 1/s
    k_a: X  # aerodynamic drag / J, 1/rad
    motor_tau_s: X
    # The thrust curve's k; None is a linear propeller, and skips the curve's
    # arithmetic (k = 0 gives the same numbers, bit for bit, with three more
    # operations a stage).
    thrust_k: X | None = None

    @classmethod
    def of_torques(
        cls,
        j_kgm2: X,
        mgl_nm: X,
        thrust_nm: X,
        k_v: X,
        k_a: X,
        motor_tau_s: X,
        thrust_k: X | None = None,
    ) -> Beam[X]:
        """From the torques (N·m: m·g·l_m, F_max·l_T; the drags' N·m·s, N·m·s²) and J."""
        return cls(
            mgl_nm / j_kgm2, thrust_nm / j_kgm2, k_v / j_kgm2, k_a / j_kgm2, motor_tau_s, thrust_k
        )


def thrust_of(beam: Beam[X], u_m: X) -> X:
    """f(u_m): the share of full thrust at the motor's state ``u_m``."""
    return curve(beam.thrust_k, u_m)


def curve(k: X | float | None, u: X) -> X:
    """f(u) for a thrust curve ``k`` (None: linear): the share of full thrust."""
    return u if k is None else u + k * (u * u - u)


def slope(k: float | None, u: X) -> X | float:
    """f'(u): the thrust's share per unit of throttle at ``u``."""
    return 1.0 if k is None else 1.0 - k + 2.0 * k * u


def throttle_for(k: X | float | None, share: X, sqrt: Callable[[X], X]) -> X:
    """f⁻¹: the throttle whose thrust is ``share`` of full (0…1), as PX4 maps its
    thrust command through ``THR_MDL_FAC``: a controller that commands thrust has
    the same loop gain at every throttle. The root is written 2T/(b + √(b² + 4kT)),
    b = 1 − k, which is exact at k = 0 (T itself) and does not cancel near it; k < 1
    keeps b > 0, so a share of 0 is a throttle of 0."""
    if k is None:
        return share
    b = 1.0 - k
    return 2.0 * share / (b + sqrt(b * b + 4.0 * k * share))


def accel(beam: Beam[X], theta: X, omega: X, u_m: X, sin: Callable[[X], X]) -> X:
    """θ̈ at (θ, θ̇) with the motor at ``u_m``."""
    drag = omega * (beam.k_v + beam.k_a * abs(omega))
    return beam.thrust * thrust_of(beam, u_m) - beam.gravity * sin(theta) - drag


def lagged(seen: X, before: X, after: X, decay: float, c: float) -> X:
    """A first-order lag's output after one step of its input from ``before`` to
    ``after`` (exact for an input linear over the step): the attitude a sensor
    with that lag reports. ``decay`` is e^(−dt/τ) and ``c`` τ·(1 − decay)/dt."""
    return decay * seen + (1.0 - c) * after + (c - decay) * before


def lag_terms(tau_s: float, dt_s: float) -> tuple[float, float]:
    """(decay, c) of :func:`lagged` for a lag ``tau_s`` stepped by ``dt_s``."""
    decay = math.exp(-dt_s / tau_s)
    return decay, tau_s * (1.0 - decay) / dt_s


def step(
    beam: Beam[X],
    theta: X,
    omega: X,
    u_m: X,
    u: X,
    decay_half: X,
    dt_s: float,
    sin: Callable[[X], X],
) -> tuple[X, X, X]:
    """One RK4 step with the throttle ``u`` held: (θ, θ̇, u_m) after ``dt_s``.
    ``decay_half`` is e^(−dt/2τ) (0 for a motor without lag)."""
    u_half = u + (u_m - u) * decay_half
    u_end = u + (u_half - u) * decay_half
    a1 = accel(beam, theta, omega, u_m, sin)
    o2 = omega + 0.5 * dt_s * a1
    a2 = accel(beam, theta + 0.5 * dt_s * omega, o2, u_half, sin)
    o3 = omega + 0.5 * dt_s * a2
    a3 = accel(beam, theta + 0.5 * dt_s * o2, o3, u_half, sin)
    o4 = omega + dt_s * a3
    a4 = accel(beam, theta + dt_s * o3, o4, u_end, sin)
    theta_next = theta + dt_s / 6.0 * (omega + 2 * o2 + 2 * o3 + o4)
    omega_next = omega + dt_s / 6.0 * (a1 + 2 * a2 + 2 * a3 + a4)
    # u_m after dt_s with the decay squared first, not u_end's two roundings: the
    # tune's committed results were computed with this expression
    return theta_next, omega_next, u + (u_m - u) * (decay_half * decay_half)
