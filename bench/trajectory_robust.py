"""Both modes against a beam that is not its model: every model parameter ×0.8
and ×1.2 in the simulated rig ([sim.plant]) while [model] stays the seed's, the
daemon's runner on the simulated clock (noise on, ORIENT8, 200 Hz), measured by
replay's summary: the 0→90° step from rest (`rigd experiment step-from-rest`)
and a 90→30° step. The tune's goal for the trajectory mode: overshoot ≤ 3 % and
2 % settling ≤ 0.6 s on every such beam. Then a push while holding 90° (90°/s
for 0.1 s, `rigd sim --push-at 8 --push-for 0.1`) on the true beam, five noise
seeds, each mode on its shipped config. Writes bench/results/trajectory_robust.json.

    python bench/trajectory_robust.py
"""

from __future__ import annotations

import json
import statistics
import tempfile
from pathlib import Path
from typing import Any

from rigd.config import ModelConfig, RigConfig, load
from rigd.core.experiments import StepFromRest
from rigd.recording.mcapfile import McapSink, run_metadata
from rigd.replay.mcapscan import McapScan
from rigd.replay.report import to_dict
from rigd.replay.summary import Summarizer
from rigd.sim.virtual import run_virtual

ROOT = Path(__file__).resolve().parent.parent
WALL0 = 1_765_500_000 * 10**9
# the tune's perturbed quantities, as the simulated beam's fields
FIELDS = {
    "j_kgm2": "j_kgm2",
    "mgl_nm": "mass_kg",
    "thrust_nm": "f_max_n",
    "k_v": "k_v",
    "k_a": "k_a",
    "motor_tau_s": "motor_tau_s",
}


def _config(mode: str, field: str | None, factor: float) -> RigConfig:
    base = load(ROOT / "config" / ("sim-tuned.toml" if mode == "pid" else "sim-trajectory.toml"))
    data = base.model_dump()
    data["model"] = ModelConfig.of_plant(base.sim.plant).model_dump()
    if field is not None:
        data["sim"]["plant"][field] *= factor
    data["log"]["raw"] = False
    return RigConfig.model_validate(data)


def _steps(cfg: RigConfig, tmp: Path, name: str, down: bool) -> list[dict[str, Any]]:
    path = tmp / f"{name}.mcap"
    if down:
        profile = [{"t_s": 0.0, "setpoint_deg": 90.0}, {"t_s": 5.0, "setpoint_deg": 30.0}]
        data = cfg.model_dump()
        data["control"]["profile"] = profile
        cfg = RigConfig.model_validate(data)
        sink = McapSink(
            path, run_metadata(cfg, "virtual", WALL0, 16.0), WALL0, block_when_full=True
        )
        run_virtual(cfg, 16.0, None, sink)
    else:
        sink = McapSink(
            path, run_metadata(cfg, "virtual", WALL0, None), WALL0, block_when_full=True
        )
        run_virtual(cfg, None, None, sink, experiment=StepFromRest(90.0, hold_s=2.0))
    scan = McapScan(path, ["/rigd/cycle", "/rigd/event", "/rigd/stats"])
    steps: list[dict[str, Any]] = to_dict(Summarizer(scan.report).feed(scan))["control"]["steps"]
    return steps


def _pick(steps: list[dict[str, Any]], start: float, target: float) -> dict[str, float]:
    for s in steps:
        if abs(s["target_deg"] - target) < 0.5 and abs(s["from_deg"] - start) < 3.0:
            return {"settle_s": s["settling_time_s"], "overshoot_pct": s["overshoot_pct"]}
    raise LookupError(f"no step {start}→{target}")


def _push(mode: str, seed: int, tmp: Path) -> dict[str, float]:
    from rigd.sim.faults import FaultPlan

    data = _config(mode, None, 1.0).model_dump()
    data["sim"]["seed"] = seed
    cfg = RigConfig.model_validate(data)
    path = tmp / f"push-{mode}-{seed}.mcap"
    sink = McapSink(path, run_metadata(cfg, "virtual", WALL0, 14.0), WALL0, block_when_full=True)
    run_virtual(cfg, 14.0, FaultPlan(push_at_s=8.0, push_for_s=0.1), sink)
    scan = McapScan(path, ["/rigd/cycle", "/rigd/event", "/rigd/stats"])
    (d,) = to_dict(Summarizer(scan.report).feed(scan))["control"]["disturbances"]
    return {"peak_deg": d["peak_deviation_deg"], "recovery_s": d["recovery_s"]}


def main() -> None:
    variants: list[tuple[str | None, float]] = [(None, 1.0)]
    variants += [(f, x) for f in FIELDS for x in (0.8, 1.2)]
    rows: dict[str, dict[str, dict[str, dict[str, float]]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for mode in ("pid", "trajectory"):
            for name, factor in variants:
                label = "nominal" if name is None else f"{name}×{factor}"
                cfg = _config(mode, None if name is None else FIELDS[name], factor)
                up = _pick(_steps(cfg, Path(tmp), f"{mode}-{label}-up", False), 0.0, 90.0)
                down = _pick(_steps(cfg, Path(tmp), f"{mode}-{label}-down", True), 90.0, 30.0)
                rows.setdefault(mode, {})[label] = {"0->90": up, "90->30": down}
                print(mode, label, up, down, flush=True)
    worst = {
        mode: {
            step: {
                "overshoot_pct": max(r[step]["overshoot_pct"] for r in table.values()),
                "settle_s": max(
                    (r[step]["settle_s"] for r in table.values() if r[step]["settle_s"]),
                    default=None,
                ),
                "unsettled": [k for k, r in table.items() if r[step]["settle_s"] is None],
            }
            for step in ("0->90", "90->30")
        }
        for mode, table in rows.items()
    }
    print(json.dumps(worst, indent=2))
    with tempfile.TemporaryDirectory() as tmp:
        pushes = {m: [_push(m, seed, Path(tmp)) for seed in range(1, 6)] for m in rows}
    push = {
        m: {
            key: {"median": statistics.median(r[key] for r in runs), "runs": [r[key] for r in runs]}
            for key in ("peak_deg", "recovery_s")
        }
        for m, runs in pushes.items()
    }
    print(json.dumps(push, indent=2))
    result = {"what": __doc__.split("\n\n")[0], "worst": worst, "push": push, "rows": rows}
    out = ROOT / "bench" / "results" / "trajectory_robust.json"
    out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
