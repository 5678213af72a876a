"""Orientation math: rotation checks, the seed's axis calibration, the beam angle.

Conventions follow the seed article: ``M`` maps sensor to world
(``v_world = M · v_sensor``); columns are the sensor axes, rows their projections
on north, west and up. Row 3 of ``M`` is therefore "up" seen in sensor
coordinates, and it is unaffected by heading drift (a rotation of the world
estimate about the vertical), which is why the running angle is measured with it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

Mat3 = npt.NDArray[np.float64]
Vec3 = npt.NDArray[np.float64]


def orthonormality_error(m: Mat3) -> float:
    """Largest absolute element of ``MᵀM − I``."""
    return float(np.max(np.abs(m.T @ m - np.eye(3))))


def is_rotation(m: Mat3, tol: float) -> bool:
    """True when ``m`` is finite, orthonormal within ``tol`` and right-handed."""
    if not np.all(np.isfinite(m)):
        return False
    return orthonormality_error(m) <= tol and float(np.linalg.det(m)) > 0.0


def is_rotation_rows(rows: Sequence[Sequence[float]], tol: float) -> bool:
    """:func:`is_rotation` on a row-major 3×3 of floats, in scalar arithmetic: it
    runs on every frame, where numpy's per-call overhead costs tens of µs."""
    (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = rows
    if not math.isfinite(a0 + a1 + a2 + b0 + b1 + b2 + c0 + c1 + c2):
        return False
    gram = (  # MᵀM − I, the six distinct entries
        a0 * a0 + b0 * b0 + c0 * c0 - 1.0,
        a1 * a1 + b1 * b1 + c1 * c1 - 1.0,
        a2 * a2 + b2 * b2 + c2 * c2 - 1.0,
        a0 * a1 + b0 * b1 + c0 * c1,
        a0 * a2 + b0 * b2 + c0 * c2,
        a1 * a2 + b1 * b2 + c1 * c2,
    )
    g0, g1, g2, g3, g4, g5 = gram  # unrolled: a generator here cost a µs per frame
    if abs(g0) > tol or abs(g1) > tol or abs(g2) > tol:
        return False
    if abs(g3) > tol or abs(g4) > tol or abs(g5) > tol:
        return False
    det = a0 * (b1 * c2 - b2 * c1) - a1 * (b0 * c2 - b2 * c0) + a2 * (b0 * c1 - b1 * c0)
    return det > 0.0


def project_to_rotation(m: Mat3) -> Mat3:
    """The nearest rotation in the Frobenius norm (SVD, determinant forced to +1)."""
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt)) or 1.0
    return np.asarray(u @ np.diag([1.0, 1.0, d]) @ vt, dtype=np.float64)


def rotation_angle(m_tr: Mat3) -> float:
    """Angle ψ (0…π) of the rotation ``m_tr``.

    The seed uses ``acos((tr − 1)/2)``. For an exact rotation that equals
    ``atan2(‖a‖, tr − 1)`` with ``a`` the antisymmetric part (``‖a‖ = 2 sin ψ``),
    but acos is ill-conditioned near 0: a quantised frame whose rows are 1 %
    short reads as 8° away from itself. The atan2 form stays within the noise.
    """
    tr = float(m_tr[0, 0] + m_tr[1, 1] + m_tr[2, 2])
    ax = float(m_tr[2, 1] - m_tr[1, 2])
    ay = float(m_tr[0, 2] - m_tr[2, 0])
    az = float(m_tr[1, 0] - m_tr[0, 1])
    return math.atan2(math.sqrt(ax * ax + ay * ay + az * az), tr - 1.0)


def angle_between(m_a: Mat3, m_b: Mat3) -> float:
    """Unsigned angle of the rotation that takes ``m_a`` to ``m_b`` (radians)."""
    return rotation_angle(m_b @ m_a.T)


def angles_between(stack: npt.NDArray[np.float64], m_ref: Mat3) -> npt.NDArray[np.float64]:
    """:func:`angle_between` for every matrix of an (n, 3, 3) stack at once."""
    p = stack @ m_ref.T
    tr = p[:, 0, 0] + p[:, 1, 1] + p[:, 2, 2]
    a = np.stack([p[:, 2, 1] - p[:, 1, 2], p[:, 0, 2] - p[:, 2, 0], p[:, 1, 0] - p[:, 0, 1]])
    return np.asarray(np.arctan2(np.linalg.norm(a, axis=0), tr - 1.0), dtype=np.float64)


def rotation_axis(m_tr: Mat3) -> Vec3 | None:
    """Unit axis from the antisymmetric part (the seed's formula), or None if ψ ≈ 0.

    The seed divides by ``2 sin ψ``; with noise the result is not unit length,
    so it is normalised instead, which gives the same direction.
    """
    a = np.array(
        [m_tr[2, 1] - m_tr[1, 2], m_tr[0, 2] - m_tr[2, 0], m_tr[1, 0] - m_tr[0, 1]],
        dtype=np.float64,
    )
    norm = float(np.linalg.norm(a))
    if norm < 1e-9:
        return None
    return a / norm


@dataclass(frozen=True, slots=True)
class AxisCalibration:
    """The bearing axis found from the rest pose M1 and a lifted pose M2."""

    lift_rad: float  # ψ between M1 and M2
    axis_world: Vec3  # unit, oriented so that the lift is a positive rotation
    axis_sensor: Vec3  # the same axis in sensor coordinates (fixed to the beam)
    up_rest_sensor: Vec3  # "up" in sensor coordinates at rest (row 3 of M1)
    axis_tilt_rad: float  # angle between the axis and the horizontal plane at calibration

    # The same two vectors as plain floats, for the per-frame scalar maths.
    axis_sensor_tuple: tuple[float, float, float] = (0.0, 0.0, 0.0)
    up_rest_perp: tuple[float, float, float] = (0.0, 0.0, 0.0)  # rest up ⊥ axis


def calibrate_axis(m1: Mat3, m2: Mat3) -> AxisCalibration | None:
    """The seed's calibration: ``M_tr = M2·M1ᵀ``, ψ from the trace, axis from the
    antisymmetric part. None when the two poses are too close to define an axis."""
    m_tr = m2 @ m1.T
    axis_world = rotation_axis(m_tr)
    if axis_world is None:
        return None
    lift = rotation_angle(m_tr)
    # The axis is fixed to the beam, so it has the same sensor coordinates in
    # both poses; M1ᵀ is M1⁻¹ for a rotation.
    axis_sensor = m1.T @ axis_world
    axis_sensor /= float(np.linalg.norm(axis_sensor))
    tilt = math.asin(max(-1.0, min(1.0, abs(float(axis_world[2])))))
    up_rest = m1[2].copy()
    perp = up_rest - float(axis_sensor @ up_rest) * axis_sensor
    return AxisCalibration(
        lift,
        axis_world,
        axis_sensor,
        up_rest,
        tilt,
        (float(axis_sensor[0]), float(axis_sensor[1]), float(axis_sensor[2])),
        (float(perp[0]), float(perp[1]), float(perp[2])),
    )


def beam_angle(up_sensor: Vec3 | Sequence[float], cal: AxisCalibration) -> float:
    """Signed beam angle (radians, −π…π), 0 at rest, positive in the lift direction.

    "Up" in sensor coordinates turns about the axis by −θ when the beam turns by
    +θ; the angle is measured between the projections of rest-up and current-up
    on the plane normal to the axis, so it is continuous through ±π/2 and beyond.
    Written in scalars: it runs every frame, and numpy's cross product costs
    tens of microseconds on 3-vectors.
    """
    dx, dy, dz = cal.axis_sensor_tuple
    ax, ay, az = cal.up_rest_perp
    ux, uy, uz = float(up_sensor[0]), float(up_sensor[1]), float(up_sensor[2])
    k = dx * ux + dy * uy + dz * uz
    bx, by, bz = ux - k * dx, uy - k * dy, uz - k * dz
    # d · (b × a) and a · b
    cross = dx * (by * az - bz * ay) + dy * (bz * ax - bx * az) + dz * (bx * ay - by * ax)
    return math.atan2(cross, ax * bx + ay * by + az * bz)


def axis_tilt(up_sensor: Vec3 | Sequence[float], cal: AxisCalibration) -> float:
    """Signed angle between the bearing axis and the horizontal (radians).

    Zero while the stand stands upright; it grows when the stand tips over.
    Rotation about the axis and heading drift leave it unchanged.
    """
    dx, dy, dz = cal.axis_sensor_tuple
    ux, uy, uz = float(up_sensor[0]), float(up_sensor[1]), float(up_sensor[2])
    n = math.sqrt(ux * ux + uy * uy + uz * uz)
    if n == 0.0 or not math.isfinite(n):
        return math.nan
    return math.asin(max(-1.0, min(1.0, (dx * ux + dy * uy + dz * uz) / n)))


def rot(axis: Vec3, angle_rad: float) -> Mat3:
    """Rodrigues' rotation matrix about a unit ``axis``."""
    k = np.asarray(axis, dtype=np.float64)
    k = k / float(np.linalg.norm(k))
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    s, c = math.sin(angle_rad), math.cos(angle_rad)
    return np.asarray(np.eye(3) + s * kx + (1.0 - c) * (kx @ kx), dtype=np.float64)
