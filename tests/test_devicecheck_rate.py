"""The device check's judgement of the rate a device sends (docs/protocol.md,
"The rate"), from recordings made up here: a sensor turning about a known axis,
its frames' matrices exact to their resolution, its rate right or broken."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rigd.core.orientation import rot
from rigd.core.protocol import FrameType, Orientation, rate_counts
from rigd.devicecheck import rate
from rigd.devicecheck.checks import Check
from rigd.devicecheck.session import Recording

FRAME_S = 0.005
AXIS = np.array([0.6, 0.0, 0.8])  # the bearing, in the sensor's axes


def swinging(rate_of: object = lambda w: w, seconds: float = 4.0, rest_s: float = 1.0) -> Recording:
    """At rest for ``rest_s``, then swinging ±40° at 1.2 Hz about AXIS; ORIENT8
    frames, each with ``rate_of(true rate)`` (sensor axes, rad/s)."""
    rec = Recording()
    for k in range(round(seconds / FRAME_S)):
        t = k * FRAME_S
        swing = max(0.0, t - rest_s)
        theta = math.radians(40.0) * math.sin(2 * math.pi * 1.2 * swing)
        omega = math.radians(40.0) * 2 * math.pi * 1.2 * math.cos(2 * math.pi * 1.2 * swing)
        omega = omega if t > rest_s else 0.0
        m = rot(AXIS, theta)  # sensor → world, the world being the rest pose's
        raw = tuple(int(v) for v in np.clip(np.rint(m * 127.0), -127, 127).ravel())
        w = rate_of(AXIS * omega)  # type: ignore[operator]
        rec.frames.append(
            (t, Orientation(k & 0xFF, round(t * 1e6), raw, FrameType.ORIENT8, rate_counts(w)))
        )
    return rec


def judged(rec: Recording) -> dict[str, Check]:
    return {c.name: c for c in rate.checks(rec, rest_end_s=1.0)}


def test_the_right_rate_passes_both_checks() -> None:
    got = judged(swinging())
    assert got[rate.RATE_CHECK].passed and got[rate.REST_CHECK].passed, got
    assert (
        got[rate.RATE_CHECK].figure.startswith("scale +1.0")
        or "+0.9" in got[rate.RATE_CHECK].figure
    )


@pytest.mark.parametrize(
    ("broken", "why"),
    [
        (lambda w: -w, "the wrong sign"),
        (lambda w: 0.5 * w, "half the scale (°/s read as rad/s would be 57×)"),
        (lambda w: np.array([-w[0], w[1], w[2]]), "one axis the wrong way"),
        (lambda w: np.array([w[2], w[1], w[0]]), "two axes swapped"),
        (lambda w: 0.0 * w, "no rate at all"),
    ],
)
def test_a_broken_rate_fails_the_rotation_check(broken: object, why: str) -> None:
    got = judged(swinging(broken))
    assert not got[rate.RATE_CHECK].ok, (why, got[rate.RATE_CHECK])


def test_a_bias_left_in_fails_at_rest() -> None:
    bias = np.array([0.02, -0.01, 0.0])  # 1.3 °/s: an MPU6050's, uncorrected
    got = judged(swinging(lambda w: w + bias))
    assert not got[rate.REST_CHECK].passed, got[rate.REST_CHECK]


def test_a_beam_that_never_turns_is_a_warning_not_a_verdict() -> None:
    got = judged(swinging(seconds=1.0, rest_s=2.0))
    check = got[rate.RATE_CHECK]
    assert not check.passed and check.warning and check.ok, check
    assert "not judged" in check.figure


def test_no_rate_no_checks_and_a_rate_in_some_frames_only_fails() -> None:
    rec = swinging()
    assert (
        rate.checks(
            Recording(
                frames=[(t, Orientation(f.seq, f.t_us, f.raw, f.frame_type)) for t, f in rec.frames]
            ),
            1.0,
        )
        == []
    )
    t, f = rec.frames[100]
    rec.frames[100] = (t, Orientation(f.seq, f.t_us, f.raw, f.frame_type))
    (only,) = rate.checks(rec, 1.0)
    assert only.name == rate.RATE_CHECK and not only.ok and "in 799 of 800" in only.figure
