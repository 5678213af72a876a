"""The MCU clock against the host's, from when its frames arrived: pure.

y = host − MCU time is the transport delay plus the clocks' offset. A busy host
only ever adds delay, so the frames that came soonest trace the clocks' drift,
not a least-squares line through every late one."""

from __future__ import annotations

from collections.abc import Sequence
from itertools import pairwise

import numpy as np

# A clock that stood still: after an arrival gap the host − MCU offset stays this
# much higher. rigd sim and the firmware's simulated board take their own stalls
# of over 20 ms out of the device's time (so that their watchdog does not live a
# stall of the machine); a busy host stalls them too, every few seconds at worst.
STOP_S = 0.010
STOP_WINDOW_S = 0.5  # the floor before and after a gap: long enough to reach it


def mcu_seconds(t_us: Sequence[int]) -> np.ndarray:
    """The frames' MCU times (``t_us``, wrapping at 2³²) as one rising count, in s."""
    return np.asarray(np.unwrap(np.asarray(t_us, dtype=float), period=2.0**32) * 1e-6)


def floor_slope(x: np.ndarray, y: np.ndarray, starts: Sequence[int] = ()) -> float:
    """The slope of the delay's floor, one offset per segment (``starts``: the index
    where each segment after the first begins, x in order).

    For one segment it is the edge of the lower convex hull of (x, y) above the
    mean of x: the linear programme of Moon, Skelly & Towsley (1999), "Estimation
    and removal of clock skew from network delay measurements" (the line under
    every point with the least total distance to them). With more segments, the
    same programme with an offset of its own for each: its slope is where moving
    the line no longer lowers the total. The floor itself wanders (the device's
    own latency, the host's wake-ups); the line lies under every point and highest
    at the mean, so a floor within W of its lowest misreads the slope by at most
    2 W over the span of x. The span is what bounds the error: minima per window
    with a line through them, or the common lower tangent of the two ends, did no
    better on recordings here."""
    edges: list[tuple[float, float]] = []  # (slope, how far it moves the touch point)
    lean = 0.0  # the total's derivative below every slope: each segment's first vertex
    for i, j in pairwise([0, *starts, len(x)]):
        xs, ys = x[i:j], y[i:j]
        if len(xs) == 0:
            continue
        hull = _lower_hull(xs, ys)
        lean += len(xs) * float(xs[hull[0]] - np.mean(xs))
        for a, b in pairwise(hull):
            if xs[b] > xs[a]:
                slope = float((ys[b] - ys[a]) / (xs[b] - xs[a]))
                edges.append((slope, len(xs) * float(xs[b] - xs[a])))
    for slope, step in sorted(edges):
        lean += step
        if lean >= 0:
            return slope
    return 0.0


def _lower_hull(x: np.ndarray, y: np.ndarray) -> list[int]:
    hull: list[int] = []
    for k in np.argsort(x, kind="stable"):
        while len(hull) >= 2 and _cross(x, y, hull[-2], hull[-1], int(k)) <= 0:
            hull.pop()
        hull.append(int(k))
    return hull


def _cross(x: np.ndarray, y: np.ndarray, o: int, a: int, b: int) -> float:
    """> 0 when o → a → b turns counter-clockwise (a stays on the lower hull)."""
    return float((x[a] - x[o]) * (y[b] - y[o]) - (y[a] - y[o]) * (x[b] - x[o]))


def clock_stops(host_s: np.ndarray, mcu_s: np.ndarray) -> list[tuple[int, float]]:
    """Where the MCU clock stood still while the host's ran: an arrival gap longer
    than the MCU's by over STOP_S, after which the floor of host − MCU stays over
    STOP_S / 2 higher. A host that was late to read leaves a gap too, but the frames
    that waited then come in at once and the floor does not move. (index, seconds)."""
    y = host_s - mcu_s
    out: list[tuple[int, float]] = []
    since = 0  # the floor before a gap is the one since the last stop
    for k in np.flatnonzero(np.diff(host_s) - np.diff(mcu_s) > STOP_S) + 1:
        first = max(since, int(np.searchsorted(mcu_s, mcu_s[k - 1] - STOP_WINDOW_S)))
        before = y[first:k].min()
        after = y[k : np.searchsorted(mcu_s, mcu_s[k] + STOP_WINDOW_S)].min()
        if after - before > STOP_S / 2:
            out.append((int(k), float(after - before)))
            since = int(k)
    return out


def drift_ppm(host_s: np.ndarray, mcu_s: np.ndarray) -> tuple[float, list[tuple[int, float]]]:
    """How fast the MCU clock runs against the host's (ppm, + fast), from every
    frame, the stretches between its stops each with its own offset; and the stops."""
    stops = clock_stops(host_s, mcu_s)
    slope = floor_slope(mcu_s, host_s - mcu_s, [k for k, _ in stops]) + 1.0  # host s per MCU s
    return ((1.0 / slope - 1.0) * 1e6 if slope > 0 else float("inf")), stops
