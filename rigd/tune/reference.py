"""The trajectory mode's reference for the batch simulation: the daemon's own
:class:`rigd.core.trajectory.Reference`, flown over a scenario's targets, once
for all candidates (it depends on the believed model and the scenario, not on
the gains)."""

from __future__ import annotations

import numpy as np

from rigd.config import TrajectoryConfig
from rigd.core.beam import curve
from rigd.core.trajectory import GYRO_WINDOW, Dynamics, LaggedRate, Reference
from rigd.tune.batch import Arr, LoopSpec, RefTrace


def reference_trace(
    dyn: Dynamics,
    cfg: TrajectoryConfig,
    loop: LoopSpec,
    targets: Arr,
    step_times: Arr,
    duration_s: float,
    theta0: float = 0.0,
) -> RefTrace:
    """As the daemon's controller does it, cycle by cycle: the reference starts at
    rest where the beam is (with the throttle of a beam at rest, 0), aims at each
    target as it comes, and is read before its step (θ_ref, ω_ref through the rate
    fit's lag), its step giving the cycle's feed-forward (the pilot's throttle as
    the thrust it gives: the PID adds thrust)."""
    dt = 1.0 / loop.rate_hz
    steps = round(duration_s * loop.rate_hz)
    ref = Reference(dyn, cfg)
    ref.start(theta0, 0.0, 0.0)
    seen = LaggedRate(GYRO_WINDOW if loop.gyro else loop.rate_window)
    theta, omega, ff = np.empty(steps), np.empty(steps), np.empty(steps)
    aimed: float | None = None
    for k in range(steps):
        target = float(targets[np.searchsorted(step_times, k * dt, side="right") - 1])
        if target != aimed:
            ref.aim(target)
            aimed = target
        theta[k] = ref.theta
        omega[k] = seen.push(ref.omega)
        ff[k] = curve(dyn.thrust_k, ref.step(dt).u_ff)
    return RefTrace(theta, omega, ff)
