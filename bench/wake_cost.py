"""What one wake-up of the event loop costs in CPU, with nothing else to do.

Plain command, not a test: `python bench/wake_cost.py`. An asyncio loop whose
only work is rigd's timerfd pacer re-arming itself, at 500 and 1000 Hz for 10 s,
five runs each; its CPU time (user + system) per wake-up. On a virtual machine
a wake-up costs far more than the Python it runs: this is the floor under the
daemon's CPU, paid once per timer expiry and once per frame that arrives.
Writes bench/results/wake_cost.json.
"""

from __future__ import annotations

import asyncio
import json
import platform
import resource
import statistics
import time
from pathlib import Path

from rigd.runtime.pacing import make_pacer


async def one_run(rate_hz: float, duration_s: float) -> float:
    """CPU µs per wake-up."""
    pacer = make_pacer("timerfd")
    done = asyncio.get_running_loop().create_future()
    period = round(1e9 / rate_hz)
    wakes = round(rate_hz * duration_s)
    state = {"n": 0, "deadline": time.monotonic_ns() + period}

    def tick() -> None:
        state["n"] += 1
        state["deadline"] += period
        if state["n"] >= wakes:
            done.set_result(None)
        else:
            pacer.call_at(state["deadline"], tick)

    pacer.call_at(state["deadline"], tick)
    r0 = resource.getrusage(resource.RUSAGE_SELF)
    await done
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    pacer.close()
    cpu_s = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return 1e6 * cpu_s / wakes


def main() -> None:
    result: dict[str, object] = {
        "what": "CPU per wake-up of an asyncio loop paced by rigd's timerfd, no other work",
        "machine": f"{platform.machine()}, {platform.platform()}, "
        f"Python {platform.python_version()}",
        "command": "python bench/wake_cost.py",
    }
    for rate in (500.0, 1000.0):
        runs = [asyncio.run(one_run(rate, 10.0)) for _ in range(5)]
        med = statistics.median(runs)
        result[f"{rate:g}_hz"] = {
            "cpu_us_per_wake_median": round(med, 1),
            "runs": [round(r, 1) for r in runs],
        }
        print(
            f"{rate:g} Hz: {med:.1f} µs of CPU per wake-up (median of 5), "
            f"{med * rate / 1e4:.2f} % of a core"
        )
    out = Path(__file__).parent / "results" / "wake_cost.json"
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
