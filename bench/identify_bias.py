"""What the sensor path does to `rigd identify`, stand by stand, on the simulated clock.

Plain command, not a test:

    python bench/identify_bias.py --stands 20                 # about 35 min on 2 cores
    python bench/identify_bias.py --first 0 --stands 10 --out a.json   # in halves,
    python bench/identify_bias.py --first 10 --stands 10 --out b.json  # joined with
    python bench/identify_bias.py --merge a.json b.json                # --merge

For each drawn stand (rigd.sim.population) the experiments and identify of
bench/population_chain.py (free swing, staircase, steps, each identify feeding
the next experiment), twice: through the stand's own device (its IMU at its pose,
its fusion, its timing) and on its ideal-device twin (the same beam and timing,
the attitude the truth plus noise). Per parameter: the error and the error over
the reported standard error (z). Per stand, the motor lag fitted on each step
alone, steps up and steps down apart: one τ for both is what the model says, so
a gap between them is a misfit the sensor's path leaves, which no standard error
of a fit to these data can own up to (it is the same in every step of a
direction). Writes bench/results/identify_bias.json and prints a table.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import tempfile
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

from population_chain import identify_stand, new_stand, truth_of  # noqa: E402

from rigd.config import load  # noqa: E402
from rigd.identify import motorlag  # noqa: E402
from rigd.sim import population  # noqa: E402

PARAMS = ("j_kgm2", "f_max_n", "thrust_k", "motor_tau_s")


def per_step_tau(toml: Path) -> dict[str, list[float]]:
    """The motor lag of each step of the steps log fitted alone, by direction."""
    m = load(toml).model
    assert m is not None
    plant = motorlag.known_beam(m)
    windows, _ = motorlag.step_windows(toml.parent / "steps.mcap")
    out: dict[str, list[float]] = {"up": [], "down": []}
    for w in windows:
        tau = motorlag.identify(plant, [w], m.sensor_lag_s)["motor_tau_s"]
        out["up" if w.up else "down"].append(round(tau, 5))
    return out


def on_device(seed: int, device: str | None) -> dict[str, Any]:
    """Stand ``seed``'s experiments and identify, on its device or on ``device``."""
    stand = population.draw(seed)
    sim = dict(stand.sim) if device is None else {**stand.sim, "device": device}
    stand = population.Stand(stand.seed, stand.serial, sim, stand.drawn)
    with tempfile.TemporaryDirectory() as tmp:
        toml = Path(tmp) / "rig.toml"
        out: dict[str, Any] = {"truth": truth_of(new_stand(toml, stand.toml()))}
        if identify_stand(toml, out):
            out["tau_per_step"] = per_step_tau(toml)
    out["faults"] = sum(len(e["faults"]) for e in out["experiments"].values())
    found, truth = out.get("identified", {}), out["truth"]
    out["error"] = {}
    for key in PARAMS:
        if key in found:
            v, s, t = found[key]["value"], found[key]["sigma"], truth[key]
            rel = v - t if key == "thrust_k" else (v - t) / t
            out["error"][key] = {"rel": rel, "z": (v - t) / s if s > 0 else None}
    return out


def stand_of(seed: int) -> dict[str, Any]:
    stand = population.draw(seed)
    imu = stand.sim["imu"]
    return {
        "seed": seed,
        "sensor": {k: imu[k] for k in ("radius_m", "dlpf_hz", "fusion_kp", "accel_gate_g")},
        "own": on_device(seed, None),
        "ideal": on_device(seed, "ideal"),
    }


def summary(stands: list[dict[str, Any]]) -> dict[str, Any]:
    """Per device and parameter: how often |z| ≤ 2, the median |error|; and the
    motor lag's up/down gap over the truth, median."""
    out: dict[str, Any] = {}
    for dev in ("own", "ideal"):
        per: dict[str, Any] = {}
        for key in PARAMS:
            errs = [s[dev]["error"][key] for s in stands if key in s[dev]["error"]]
            z = [abs(e["z"]) for e in errs if e["z"] is not None]
            per[key] = {
                "covered_2sigma": f"{sum(x <= 2.0 for x in z)}/{len(errs)}",
                "median_abs_rel": statistics.median(abs(e["rel"]) for e in errs),
            }
        gaps = [
            (statistics.median(t["up"]) - statistics.median(t["down"]))
            / s[dev]["truth"]["motor_tau_s"]
            for s in stands
            if (t := s[dev].get("tau_per_step")) and t["up"] and t["down"]
        ]
        per["tau_up_minus_down_of_truth_median"] = statistics.median(gaps) if gaps else None
        out[dev] = per
    return out


def table(stands: list[dict[str, Any]]) -> str:
    rows = ["stand  device  DLPF  r m    τ err   τ z    τ up/down ms (truth)   F_max err  z"]
    for s in stands:
        for dev in ("own", "ideal"):
            r = s[dev]
            e, t = r["error"], r.get("tau_per_step") or {"up": [], "down": []}
            up = statistics.median(t["up"]) * 1e3 if t["up"] else float("nan")
            down = statistics.median(t["down"]) * 1e3 if t["down"] else float("nan")
            tau, fmax = e.get("motor_tau_s", {}), e.get("f_max_n", {})
            rows.append(
                f"{s['seed']:>5}  {dev:<6} {s['sensor']['dlpf_hz']:>5.0f} "
                f"{s['sensor']['radius_m']:.3f} {tau.get('rel', 0) * 100:+6.1f}% "
                f"{tau.get('z') or 0:+6.1f}  {up:5.1f} / {down:5.1f} "
                f"({r['truth']['motor_tau_s'] * 1e3:4.1f})   "
                f"{fmax.get('rel', 0) * 100:+5.2f}% {fmax.get('z') or 0:+5.1f}"
            )
    return "\n".join(rows)


def write(out: Path, stands: list[dict[str, Any]]) -> None:
    doc = {"machine": platform.platform(), "summary": summary(stands), "stands": stands}
    out.write_text(json.dumps(doc, indent=1))
    print(table(stands))
    print(json.dumps(doc["summary"], indent=1))
    print(f"wrote {out}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--first", type=int, default=0)
    ap.add_argument("--stands", type=int, default=20)
    ap.add_argument("--out", type=Path, default=HERE / "results" / "identify_bias.json")
    ap.add_argument("--merge", type=Path, nargs="+", help="only join these runs into --out")
    args = ap.parse_args()
    if args.merge:
        parts = [json.loads(f.read_text())["stands"] for f in args.merge]
        write(args.out, sorted((s for p in parts for s in p), key=lambda s: s["seed"]))
        return
    write(args.out, [stand_of(seed) for seed in range(args.first, args.first + args.stands)])


if __name__ == "__main__":
    main()
