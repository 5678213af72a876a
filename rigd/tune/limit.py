"""The stand's own limit: the fastest 0→target step its motor allows.

A PID's step is judged against what the beam could do at all: full thrust,
then none (gravity brakes: thrust never pulls down), then the thrust that holds
the target. Over the two switching times this bang–coast–hold is the
time-optimal step for a throttle in [0, 1] (Pontryagin: bang–bang, the second
bang the floor), here searched on a grid in one batch of the same beam the
tune flies (rigd.core.beam), with the motor's lag and the thrust curve.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rigd.core import beam
from rigd.core.beam import Arr
from rigd.tune.batch import per_inertia
from rigd.tune.tuner import Plant

DT_S = 0.001
GRID = 24  # per switching time, per pass
CAPS = (1.0, 0.7, 0.5, 0.35, 0.25)  # the bursts' thrust, of full
STAY_S = 0.3  # in the band this long, open loop, counts as settled


@dataclass(frozen=True)
class Limit:
    settling_s: float  # into the 2 % band to stay, from the step
    full_s: float  # the burst for this long...
    coast_s: float  # ...then none for this long, then the thrust that holds
    burst_share: float = 1.0  # the burst's thrust, of full


def time_optimal(plant: Plant, target_deg: float = 90.0, window_s: float = 2.0) -> Limit:
    """The bang–coast–hold step from rest at 0 to ``target_deg`` that settles in
    the 2 % band soonest. Its burst may be below full thrust: with a motor's lag
    the fastest burst is not always the strongest (the true optimum pulses the
    throttle), so each cap of CAPS is searched (all in one batch) and the best
    kept, which also makes a stronger motor's limit never the slower one.

    Per cap: the burst whose coast peaks at the target (every millisecond of
    burst), then grids around it and every switch to the hold before that peak,
    then two finer grids around the best."""
    target = math.radians(target_deg)
    u_caps = np.array([float(beam.throttle_for(plant.curve_k, c, math.sqrt)) for c in CAPS])
    full_s, peak_s = _burst(plant, target, window_s, u_caps)
    # a stay of STAY_S after the latest peak, and some: the rest flies nothing new
    window_s = min(window_s, float(np.max(peak_s)) + STAY_S + 0.2)
    full = np.stack([full_s * 0.7, full_s * 1.05], axis=1)
    coast = np.stack([np.zeros_like(full_s), peak_s - full_s], axis=1)
    best = _search(plant, target, window_s, u_caps, full, coast)
    for _ in range(2):
        d_full = (full[:, 1] - full[:, 0]) / GRID
        d_coast = (coast[:, 1] - coast[:, 0]) / GRID
        full = np.stack([np.maximum(0.0, best[1] - 2 * d_full), best[1] + 2 * d_full], axis=1)
        coast = np.stack([np.maximum(0.0, best[2] - 2 * d_coast), best[2] + 2 * d_coast], axis=1)
        best = _search(plant, target, window_s, u_caps, full, coast)
    i = int(np.argmin(best[0]))
    return Limit(float(best[0][i]), float(best[1][i]), float(best[2][i]), CAPS[i])


def _beam(plant: Plant, n: int) -> beam.Beam[Arr]:
    return per_inertia(plant.columns(n))


def _burst(plant: Plant, target: float, window_s: float, u_caps: Arr) -> tuple[Arr, Arr]:
    """Per cap, the burst (s) whose coast peaks nearest ``target``, and the peak's time."""
    bursts = np.arange(1, round(window_s / 2 / DT_S)) * DT_S
    m, caps = bursts.size, u_caps.size
    t_full, u_burst = np.tile(bursts, caps), np.repeat(u_caps, m)
    n = t_full.size
    b = _beam(plant, n)
    decay_half = np.full(n, math.exp(-0.5 * DT_S / max(plant.motor_tau_s, 1e-9)))
    theta, omega, u_m = np.zeros(n), np.zeros(n), np.zeros(n)
    peak, peak_t = np.zeros(n), np.zeros(n)
    for k in range(round(window_s / DT_S)):
        t = k * DT_S
        u = np.where(t < t_full, u_burst, 0.0)
        theta, omega, u_m = beam.step(b, theta, omega, u_m, u, decay_half, DT_S, np.sin)
        higher = theta > peak
        peak, peak_t = np.where(higher, theta, peak), np.where(higher, t + DT_S, peak_t)
        if k % 50 == 0 and np.all((t > t_full) & (omega < 0.0)):
            break  # every coast is past its peak
    i = np.argmin(np.abs(peak - target).reshape(caps, m), axis=1) + np.arange(caps) * m
    return t_full[i], peak_t[i]


def _search(
    plant: Plant,
    target: float,
    window_s: float,
    u_caps: Arr,
    full: Arr,
    coast: Arr,
) -> tuple[Arr, Arr, Arr]:
    """Per cap (a row of ``full`` and ``coast``: each its range), the bang–coast–hold
    on a GRID × GRID grid that settles soonest: (settling, burst, coast) per cap."""
    grids = [
        np.meshgrid(
            np.linspace(float(full[c, 0]), float(full[c, 1]), GRID),
            np.linspace(float(coast[c, 0]), float(coast[c, 1]), GRID),
        )
        for c in range(u_caps.size)
    ]
    t_full = np.concatenate([f.ravel() for f, _ in grids])
    t_coast = np.concatenate([c.ravel() for _, c in grids])
    u_burst = np.repeat(u_caps, GRID * GRID)
    n = t_full.size
    b = _beam(plant, n)
    hold = float(beam.throttle_for(plant.curve_k, plant.hover_gain * math.sin(target), math.sqrt))
    decay_half = np.full(n, math.exp(-0.5 * DT_S / max(plant.motor_tau_s, 1e-9)))
    theta, omega, u_m = np.zeros(n), np.zeros(n), np.zeros(n)
    band = 0.02 * target
    inside_since = np.full(n, math.inf)  # when the current stay in the band began
    settled = np.full(n, math.inf)
    for k in range(round(window_s / DT_S)):
        t = k * DT_S
        u = np.where(t < t_full, u_burst, np.where(t < t_full + t_coast, 0.0, hold))
        theta, omega, u_m = beam.step(b, theta, omega, u_m, u, decay_half, DT_S, np.sin)
        inside = np.abs(theta - target) <= band
        inside_since = np.where(inside, np.minimum(inside_since, t + DT_S), math.inf)
        # open loop at 90° the beam balances on nothing: a stay of STAY_S is what
        # a holding controller then takes over (the PID must then hold, not land)
        stayed = inside & (t + DT_S - inside_since >= STAY_S)
        settled = np.where(stayed, np.minimum(settled, inside_since), settled)
    per = GRID * GRID
    i = np.argmin(settled.reshape(u_caps.size, per), axis=1) + np.arange(u_caps.size) * per
    return settled[i], t_full[i], t_coast[i]
