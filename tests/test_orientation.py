"""Orientation math over random rotations, mountings and heading drift."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from rigd.core.orientation import (
    angle_between,
    axis_tilt,
    beam_angle,
    calibrate_axis,
    is_rotation,
    is_rotation_rows,
    project_to_rotation,
    rot,
    rotation_angle,
)
from rigd.sim.device import random_rotation

UP = np.array([0.0, 0.0, 1.0])
seeds = st.integers(0, 2**32 - 1)


def stand(seed: int, heading_rad: float):  # type: ignore[no-untyped-def]
    """A stand with a horizontal bearing axis at ``heading`` and a random mounting."""
    axis = np.array([math.cos(heading_rad), math.sin(heading_rad), 0.0])
    mount = random_rotation(seed)

    def pose(theta: float, drift: float = 0.0, tip: float = 0.0) -> np.ndarray:
        across = np.cross(UP, axis)
        return rot(UP, drift) @ rot(across, tip) @ rot(axis, theta) @ mount

    return pose


@given(seeds)
def test_rotation_angle_matches_acos_on_exact_rotations(seed: int) -> None:
    """The atan2 form equals the seed's acos((tr − 1)/2) for exact rotations."""
    m = random_rotation(seed)
    c = max(-1.0, min(1.0, (np.trace(m) - 1) / 2))
    assert math.isclose(rotation_angle(m), math.acos(c), abs_tol=1e-6)


def test_rotation_angle_is_robust_to_short_rows() -> None:
    """A pose compared with itself reads ≈ 0 even when its rows are 1 % short."""
    m = 0.99 * random_rotation(1)
    assert math.degrees(angle_between(m, m)) < 0.01
    c = (np.trace(m @ m.T) - 1) / 2  # what the seed's formula would say
    assert math.degrees(math.acos(c)) > 5


@given(
    seeds,
    st.floats(0, 2 * math.pi),
    st.floats(math.radians(20), math.radians(60)),
    st.floats(math.radians(-170), math.radians(170)),
    st.floats(-0.05, 0.05),
)
def test_calibration_then_angle_over_the_whole_range(
    seed: int, heading: float, lift: float, theta: float, drift: float
) -> None:
    """Calibrating from rest and a lift recovers the signed angle anywhere in ±170°,
    unaffected by heading drift, with the lift direction positive."""
    pose = stand(seed, heading)
    cal = calibrate_axis(pose(0.0), pose(lift))
    assert cal is not None
    assert math.isclose(cal.lift_rad, lift, abs_tol=1e-6)
    assert math.degrees(cal.axis_tilt_rad) < 1e-4
    m = pose(theta, drift=drift * 40)  # up to ±2 rad of heading drift
    assert math.isclose(beam_angle(m[2], cal), theta, abs_tol=1e-6)
    assert abs(axis_tilt(m[2], cal)) < 1e-6


@given(
    seeds, st.floats(0, 2 * math.pi), st.floats(math.radians(1), math.radians(60)), st.floats(-3, 3)
)
def test_tilt_measures_the_stand_tipping_over(
    seed: int, heading: float, tip: float, theta: float
) -> None:
    """Tipping the stand by γ about the horizontal across the axis shows as tilt γ."""
    pose = stand(seed, heading)
    cal = calibrate_axis(pose(0.0), pose(0.6))
    assert cal is not None
    tilted = pose(theta, tip=tip)
    assert math.isclose(abs(axis_tilt(tilted[2], cal)), tip, abs_tol=1e-6)


def test_axis_not_horizontal_is_measured_at_calibration() -> None:
    """A stand mounted on a 12° slope calibrates to an axis 12° off horizontal."""
    mount = random_rotation(5)
    axis = rot(np.array([0.0, 1.0, 0.0]), math.radians(12)) @ np.array([1.0, 0.0, 0.0])
    cal = calibrate_axis(mount, rot(axis, 0.5) @ mount)
    assert cal is not None
    assert math.isclose(math.degrees(cal.axis_tilt_rad), 12.0, abs_tol=1e-6)


def test_calibration_refuses_identical_poses() -> None:
    """Two equal poses define no axis."""
    m = random_rotation(3)
    assert calibrate_axis(m, m) is None


@given(seeds, st.floats(0.0, 0.004))
def test_quantised_frames_are_rotations_and_others_are_not(seed: int, noise: float) -> None:
    """ORIENT8-quantised noisy rotations pass the check; scaled, reflected,
    degenerate and non-finite matrices fail it."""
    m = random_rotation(seed)
    rng = np.random.default_rng(seed)
    q = np.rint((m + rng.normal(scale=noise, size=(3, 3))) * 127) / 127
    assert is_rotation(q, 0.06)
    assert not is_rotation(0.6 * m, 0.06)
    assert not is_rotation(m @ np.diag([1.0, 1.0, -1.0]), 0.06)
    assert not is_rotation(np.zeros((3, 3)), 0.06)
    bad = m.copy()
    bad[1, 1] = math.nan
    assert not is_rotation(bad, 0.06)


@given(seeds)
def test_projection_gives_the_nearest_rotation(seed: int) -> None:
    """Projecting a noisy rotation returns a rotation close to the original."""
    m = random_rotation(seed)
    noisy = m + np.random.default_rng(seed).normal(scale=0.01, size=(3, 3))
    p = project_to_rotation(noisy)
    assert is_rotation(p, 1e-9)
    assert math.degrees(angle_between(m, p)) < 3


@given(
    st.lists(
        st.one_of(st.floats(-1.5, 1.5), st.sampled_from([math.nan, math.inf, -math.inf])),
        min_size=9,
        max_size=9,
    ),
    st.integers(0, 2**31),
    st.floats(0.0, 0.3),
)
def test_scalar_rotation_check_agrees_with_numpy(
    noise: list[float], seed: int, scale: float
) -> None:
    """The per-frame scalar check gives the numpy check's answer, on rotations,
    perturbed rotations, reflections and non-finite matrices."""
    base = random_rotation(seed % 1000)
    if seed % 3 == 0:
        base = base @ np.diag([1.0, 1.0, -1.0])
    with np.errstate(invalid="ignore"):  # 0 × inf is NaN, as intended
        m = base + scale * np.array(noise).reshape(3, 3)
    rows = m.tolist()
    assert is_rotation_rows(rows, 0.06) == is_rotation(m, 0.06)
