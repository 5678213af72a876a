"""`rigd tune`'s stand limit (rigd/tune/limit.py): the time-optimal step under
the same model, bang–coast–hold, against which a tuned step is judged."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from rigd.cli.tune import plant_of
from rigd.config import RigConfig
from rigd.tune.batch import per_inertia, step_plant
from rigd.tune.limit import DT_S, STAY_S, time_optimal


def _fly(plant, burst: float, full_s: float, coast_s: float, hold: float, window_s: float = 1.5):  # type: ignore[no-untyped-def]
    """The step flown again, one beam stepped a millisecond at a time."""
    b = per_inertia(plant.columns(1))
    decay_half = np.full(1, math.exp(-0.5 * DT_S / plant.motor_tau_s))
    th, om, um = np.zeros(1), np.zeros(1), np.zeros(1)
    out = []
    for k in range(round(window_s / DT_S)):
        t = k * DT_S
        u = np.full(1, burst if t < full_s else 0.0 if t < full_s + coast_s else hold)
        th, om, um = step_plant(b, th, om, um, u, decay_half, DT_S)
        out.append(float(th[0]))
    return np.array(out)


def test_the_limit_settles_as_it_says_and_nothing_simpler_is_faster() -> None:
    """On the seed's beam (a linear propeller: the burst's throttle is its share):
    the bang–coast–hold it reports, flown again one beam at a time, is inside the
    2 % band from its settling time for STAY_S; a burst 5 % longer or shorter is
    not; and a weaker motor's limit is never the faster."""
    plant = plant_of(RigConfig(), True, "sim")
    lim = time_optimal(plant)
    target = math.pi / 2
    hold = plant.hover_gain  # linear seed propeller
    theta = _fly(plant, lim.burst_share, lim.full_s, lim.coast_s, hold)
    k0 = round(lim.settling_s / DT_S) - 1
    stay = theta[k0 : k0 + round(STAY_S / DT_S)]
    assert np.all(np.abs(stay - target) <= 0.02 * target)
    assert abs(theta[k0 - 2] - target) > 0.02 * target  # it had only just arrived
    for scale in (0.95, 1.05):
        off = _fly(plant, lim.burst_share, lim.full_s * scale, lim.coast_s, hold)
        assert np.any(np.abs(off[k0 : k0 + round(STAY_S / DT_S)] - target) > 0.02 * target)
    weak = time_optimal(replace(plant, thrust_nm=plant.thrust_nm / 3))
    assert weak.settling_s >= lim.settling_s
    assert 0.2 < lim.settling_s < 0.5  # the seed's beam: the pid mode's tune settles in 0.60 s
