"""The whole chain on the seed's beam with a real propeller's thrust curve, and
on the linear one: identify's k and F_max, and the tuned step of both modes.

Plain command, not a test: `python bench/thrust_curve_chain.py` (about 15
minutes on 2 cores). For k = 0 and k = 0.65 (ArduPilot's default
`MOT_THST_EXPO`; thrust = F_max·((1 − k)·u + k·u²)) on the seed's beam, the
ideal device, ORIENT8: the chain of bench/population_chain.py (the builder's
scale, tape measure and a datasheet's F_max 30 % off; free swing, the gentle
staircase to 90°, steps, each identified before the next flies), then per mode
(pid, trajectory) `rigd tune` at its own budget and the tuned 0→90° step from
rest, judged on the simulator's true angle. Writes
bench/results/thrust_curve_chain.json: what was identified against the truth,
and per mode the prediction and the flight, with the goals:

- identify: k within 0.05 of the truth, F_max within 3 %;
- the pid mode: overshoot ≤ 2 %, settling inside the tune's predicted range;
- the trajectory mode: settling ≤ 0.45 s, overshoot ≤ 1 % (docs/trajectory.md).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from population_chain import add_budget, chain_on, judged, write_doc  # noqa: E402

CURVES = (0.0, 0.65)
GOALS = {  # per mode: (settling ≤ s, overshoot ≤ %); None: the tune's predicted range
    "pid": (None, 2.0),
    "trajectory": (0.45, 1.0),
}


def judge(r: dict[str, Any]) -> dict[str, Any]:
    found, truth = r.get("identified", {}), r["truth"]
    out: dict[str, Any] = {}
    if found:
        out["k_error"] = found["thrust_k"]["value"] - truth["thrust_k"]
        out["f_max_error"] = found["f_max_n"]["value"] / truth["f_max_n"] - 1.0
        out["k_within_0_05"] = abs(out["k_error"]) <= 0.05
        out["f_max_within_3pct"] = abs(out["f_max_error"]) <= 0.03
    for mode, (settle_s, over_pct) in GOALS.items():
        part = r if mode == "pid" else r.get(mode, {})
        flown = (part.get("step") or {}).get("flown")
        if not flown or flown["settling_time_s"] is None:
            out[mode] = {"flown": False}
            continue
        if settle_s is None:
            lo, hi = part["tune"]["predicted_range"]["settling_time_s"]
            settled = lo - 0.05 <= flown["settling_time_s"] <= hi + 0.05
        else:
            settled = flown["settling_time_s"] <= settle_s
        out[mode] = {
            "settling_goal": settled,
            "overshoot_goal": flown["overshoot_pct"] <= over_pct,
            "faults": part["step"]["faults"],
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--curves", type=float, nargs="+", default=list(CURVES))
    add_budget(ap)
    ap.add_argument("--out", type=Path, default=HERE / "results" / "thrust_curve_chain.json")
    args = ap.parse_args()

    def one(k: float) -> dict[str, Any]:
        stand = f"# the seed's beam, thrust_k {k}\n[sim.plant]\nthrust_k = {k}\n"
        return chain_on(stand, args.restarts, args.maxiter, modes=tuple(GOALS), out={"thrust_k": k})

    stands = [judged(one, k, judge) for k in args.curves]
    write_doc(args.out, args, stands, goals=GOALS)


if __name__ == "__main__":
    main()
