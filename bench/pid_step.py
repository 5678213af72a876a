"""One PID step: rigd.core.pid against simple-pid, in the same run.

Plain command, not a test: `python bench/pid_step.py` (needs the `bench`
extra: `pip install -e '.[bench]'`). Both controllers get the same inputs and
the measured dt; each is timed over 200 000 steps, 7 repeats, median reported.
rigd's step does more: the D low-pass, the integral band, conditional
integration, the I + FF clamp and the term record. Writes bench/results/pid_step.json.
"""

from __future__ import annotations

import json
import math
import platform
import statistics
import time
from pathlib import Path

from simple_pid import PID

from rigd.core.pid import Pid, PidGains

N = 200_000
REPEATS = 7


def _inputs() -> list[tuple[float, float]]:
    return [(math.sin(k * 0.01), math.cos(k * 0.01)) for k in range(N)]


def time_rigd(inputs: list[tuple[float, float]]) -> float:
    pid = Pid(PidGains(0.4, 0.3, 0.06, 45.0, 0.5, i_band=math.radians(4)))
    update = pid.update
    t0 = time.perf_counter()
    for theta, rate in inputs:
        update(1.0, theta, rate, 0.05, 0.005)
    return (time.perf_counter() - t0) / N * 1e6


def time_simple_pid(inputs: list[tuple[float, float]]) -> float:
    pid = PID(0.4, 0.3, 0.06, setpoint=1.0, output_limits=(0.0, 1.0), sample_time=None)
    t0 = time.perf_counter()
    for theta, _ in inputs:
        pid(theta, dt=0.005)
    return (time.perf_counter() - t0) / N * 1e6


def main() -> None:
    inputs = _inputs()
    rigd_us = statistics.median(time_rigd(inputs) for _ in range(REPEATS))
    simple_us = statistics.median(time_simple_pid(inputs) for _ in range(REPEATS))
    result = {
        "what": "one PID step, same inputs, median of repeats",
        "machine": f"{platform.machine()}, Python {platform.python_version()}",
        "repeats": REPEATS,
        "rigd_us": rigd_us,
        "simple_pid_us": simple_us,
        "ratio_rigd_to_simple_pid": rigd_us / simple_us,
    }
    out = Path(__file__).parent / "results" / "pid_step.json"
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
