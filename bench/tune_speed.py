"""Closed-loop simulation speed: rigd's batched numpy loop against scipy's solve_ivp.

Plain command, not a test: `python bench/tune_speed.py`. The same 10 s scenario
(the seed's beam, 30 ms motor lag, 200 Hz loop and frames, seed gains, a 0→90°
step from rest) runs three ways, each timed as the median of 3 runs:

- solve_ivp (RK45, rtol 1e-6) between control updates, one candidate;
- rigd.tune.batch with one candidate;
- rigd.tune.batch with 1000 candidates at once.

Writes bench/results/tune_speed.json with simulated seconds per wall second
and the per-candidate speed-up of the batch over solve_ivp.
"""

from __future__ import annotations

import json
import math
import platform
import statistics
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from rigd.config import RigConfig
from rigd.core.pid import Pid, PidGains
from rigd.tune.batch import BeamModel, Gains, LoopSpec
from rigd.tune.batchrun import simulate

DURATION_S = 10.0
CFG = RigConfig()
P, C = CFG.sim.plant, CFG.control
MGL, THRUST = P.mass_kg * P.g_m_s2 * P.l_m_m, P.f_max_n * P.l_t_m


def with_solve_ivp() -> float:
    """The obvious way: integrate the plant with RK45 over each control period."""
    pid = Pid(PidGains(C.kp, C.ki, C.kd, C.d_filter_hz, C.i_limit))
    state = np.array([0.0, 0.0, 0.0])  # theta, omega, u_motor
    window: list[float] = [0.0] * 4
    tk = np.arange(4) - 1.5
    sp, dt = 0.0, 0.005
    rng = np.random.default_rng(0)
    for _ in range(round(DURATION_S / dt)):
        sp = min(math.pi / 2, sp + math.radians(C.setpoint_rate_deg_s) * dt)
        rate = float(np.dot(tk, window) / (np.sum(tk**2) * dt))
        u = pid.update(sp, window[-1], rate, C.ks * math.sin(sp), dt).u

        def f(_t: float, y: np.ndarray, u: float = u) -> list[float]:
            th, om, um = y
            acc = (THRUST * um - MGL * math.sin(th) - P.k_v * om - P.k_a * om * abs(om)) / P.j_kgm2
            return [om, acc, (u - um) / P.motor_tau_s]

        state = solve_ivp(f, (0.0, dt), state, method="RK45", rtol=1e-6, atol=1e-9).y[:, -1]
        meas = state[0] + rng.normal(scale=0.002)
        window = [*window[1:], round(meas * 127) / 127]
    return float(state[0])


def with_batch(n: int) -> float:
    full = lambda x: np.full(n, x)  # noqa: E731
    model = BeamModel(
        full(P.j_kgm2), full(MGL), full(THRUST), full(P.k_v), full(P.k_a), full(P.motor_tau_s)
    )
    gains = Gains(
        full(C.kp), full(C.ki), full(C.kd), full(C.ks), full(C.d_filter_hz), full(C.i_limit)
    )
    loop = LoopSpec(setpoint_rate_rad_s=math.radians(C.setpoint_rate_deg_s))
    trace = simulate(model, gains, loop, np.array([math.pi / 2]), np.array([0.0]), DURATION_S)
    return float(trace.theta[-1, 0])


def timed(fn, *args) -> float:  # type: ignore[no-untyped-def]
    runs = []
    for _ in range(3):
        t = time.perf_counter()
        fn(*args)
        runs.append(time.perf_counter() - t)
    return statistics.median(runs)


def main() -> None:
    ivp = timed(with_solve_ivp)
    one = timed(with_batch, 1)
    n = 1000
    many = timed(with_batch, n)
    result = {
        "what": "10 s closed-loop step, seed beam, 30 ms motor lag, 200 Hz, median of 3",
        "machine": f"{platform.machine()}, Python {platform.python_version()}",
        "solve_ivp_rk45": {"wall_s": ivp, "sim_s_per_wall_s": DURATION_S / ivp},
        "batch_1": {"wall_s": one, "sim_s_per_wall_s": DURATION_S / one},
        f"batch_{n}": {"wall_s": many, "sim_s_per_wall_s_per_candidate": n * DURATION_S / many},
        "speedup_per_candidate_batch_vs_solve_ivp": ivp / (many / n),
        "speedup_single_vs_solve_ivp": ivp / one,
        "target": "batch per candidate ≥ 25× solve_ivp",
    }
    out = Path(__file__).parent / "results" / "tune_speed.json"
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
