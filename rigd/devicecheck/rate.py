"""The device's rate, where it sends one (docs/protocol.md, "The rate"): pure
checks of a recording. The rate must be the gyro's with its bias removed, in
rad/s about the sensor's axes, of the same sample as the matrix: so over any
short window the rate integrated is the rotation the matrices make, in
magnitude, axis and sign."""

from __future__ import annotations

import math

import numpy as np

from rigd.core.orientation import rotation_angle, rotation_axis
from rigd.core.protocol import Orientation
from rigd.devicecheck.checks import Check
from rigd.devicecheck.clock import mcu_seconds
from rigd.devicecheck.session import Recording

WINDOW_FRAMES = 10  # 50 ms at 200 Hz: ORIENT8's steps are small against the turn
MOVING_RAD = 0.05  # a window that turned less is quantisation, not motion (2.9°)
MIN_WINDOWS = 10  # what a swing by hand gives many times over
SCALE_TOL = 0.1  # the rate's magnitude within 10 % of the matrices'
DIRECTION_TOL_DEG = 10.0
REST_RAD_S = 0.01  # at rest, a bias left in is larger than this (0.57 °/s)
RATE_CHECK = "rate against the matrices' rotation"
REST_CHECK = "rate at rest (its bias removed)"


def checks(rec: Recording, rest_end_s: float) -> list[Check]:
    """Nothing for a device that sends no rate; else the rate in every frame, its
    mean over the first listen (``rest_end_s``: its end), and its agreement with
    the matrices."""
    frames = [f for _, f in rec.frames]
    with_rate = sum(f.rate_raw is not None for f in frames)
    if with_rate == 0:
        return []
    if with_rate < len(frames):
        text = f"in {with_rate} of {len(frames)} frames"
        return [Check(RATE_CHECK, text, "in every frame, or in none", False)]
    return [_at_rest(rec, rest_end_s), _against_matrices(frames)]


def _at_rest(rec: Recording, rest_end_s: float) -> Check:
    rates = [f.rate_rad_s() for t, f in rec.frames if t < rest_end_s]
    mean = np.mean(np.array(rates, dtype=np.float64), axis=0) if rates else np.zeros(3)
    size = float(np.linalg.norm(mean))
    return Check(
        REST_CHECK,
        f"{size * 1e3:.1f} mrad/s (mean over the first listen)",
        f"≤ {REST_RAD_S * 1e3:.0f} mrad/s",
        bool(rates) and size <= REST_RAD_S,
    )


def turns(frames: list[Orientation]) -> list[tuple[np.ndarray, np.ndarray]]:
    """For each window of WINDOW_FRAMES that turned more than MOVING_RAD: (the
    matrices' rotation vector, the rate integrated), both in the sensor's axes."""
    t = mcu_seconds([f.t_us for f in frames])
    mats = [np.array(f.matrix(), dtype=np.float64) for f in frames]
    rates = np.array([f.rate_rad_s() for f in frames], dtype=np.float64)
    out = []
    for a in range(0, len(frames) - WINDOW_FRAMES, WINDOW_FRAMES // 2):
        b = a + WINDOW_FRAMES
        turn = mats[a].T @ mats[b]  # sensor axes at a to those at b
        angle, axis = rotation_angle(turn), rotation_axis(turn)
        if axis is None or angle < MOVING_RAD:
            continue
        dt = np.diff(t[a : b + 1])
        # each frame's rate is the mean over the interval before it (docs/protocol.md)
        integrated = (rates[a + 1 : b + 1] * dt[:, None]).sum(axis=0)
        out.append((axis * angle, integrated))
    return out


def _against_matrices(frames: list[Orientation]) -> Check:
    limit = (
        f"scale 1 ± {SCALE_TOL:.1f}, direction within {DIRECTION_TOL_DEG:.0f}° "
        f"(over {MIN_WINDOWS} or more turns of {math.degrees(MOVING_RAD):.0f}° in "
        f"{WINDOW_FRAMES} frames)"
    )
    pairs = turns(frames)
    if len(pairs) < MIN_WINDOWS:
        figure = f"not judged: the beam turned in {len(pairs)} windows (swing it by hand)"
        return Check(RATE_CHECK, figure, limit, False, warning=True)
    mat = np.array([p[0] for p in pairs])
    dev = np.array([p[1] for p in pairs])
    scale = float(np.sum(dev * mat) / np.sum(mat * mat))
    norms = np.linalg.norm(dev, axis=1) * np.linalg.norm(mat, axis=1)
    # a window whose rate is nil has no direction: as far off as can be
    cos = np.divide(
        np.sum(dev * mat, axis=1), norms, out=np.full(len(pairs), -1.0), where=norms > 0
    )
    off_deg = math.degrees(float(np.arccos(np.clip(np.median(cos), -1.0, 1.0))))
    ok = abs(scale - 1.0) <= SCALE_TOL and off_deg <= DIRECTION_TOL_DEG
    figure = f"scale {scale:+.3f}, direction {off_deg:.1f}° off (median), {len(pairs)} turns"
    return Check(RATE_CHECK, figure, limit, ok)
