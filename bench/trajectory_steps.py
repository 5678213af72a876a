"""The PID and the trajectory mode, flown by the daemon over a pty against the
simulated rig (seed's beam, 30 ms motor lag, 200 Hz, ORIENT8, noise on), as a
user flies them: `rigd experiment step-from-rest` (0→90°) and `rigd experiment
steps --angles-deg 90,30` (90→30°, then back), each measured by `rigd replay
--json`, over several noise seeds. Writes bench/results/trajectory_steps.json.

    python bench/trajectory_steps.py [--seeds 1 2 3] [--modes pid trajectory]

Real time: about 40 s per run (the lift, the descent to rest, the step, the
landing). The PID flies config/sim-tuned.toml's gains (`rigd tune`'s); the
trajectory mode flies [control.trajectory]'s defaults (`rigd tune`'s on the seed's beam).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
MODEL = """
[model]
mass_kg = 0.181
l_m_m = 0.13882
l_t_m = 0.254
f_max_n = 10.0
j_kgm2 = 0.0055247
k_v = 1.85e-4
k_a = 1.058e-4
motor_tau_s = 0.03
"""
PID = """
[control]
kp = 0.35439
ki = 0.70659
kd = 0.05615
d_filter_hz = 52.74728
setpoint_rate_deg_s = 494.49993
i_band_deg = 3.84373
ks = 0.09704
"""
TRAJECTORY = """
[control]
mode = "trajectory"
[control.trajectory]
"""
STEPS = {
    "0->90 from rest": (["step-from-rest", "--target-deg", "90"], 0.0, 90.0),
    "90->30": (["steps", "--angles-deg", "90,30", "--dwell-s", "3"], 90.0, 30.0),
}


def _config(mode: str, seed: int, log_dir: Path, extra: str) -> str:
    control = PID if mode == "pid" else TRAJECTORY + extra
    return (
        f'[serial]\nport = "sim"\n[log]\ndir = "{log_dir}"\n[sim]\nseed = {seed}\n{control}{MODEL}'
    )


Trace = list[tuple[float, float, float | None]]  # t (s), θ (°), θ_ref or setpoint (°)


def _trace(log: Path) -> Trace:
    import math

    import orjson

    from rigd.replay.mcapscan import McapScan

    out: Trace = []
    for _, _, data in McapScan(log, ["/rigd/cycle"]):
        c = orjson.loads(data)
        if c["state"] == "RUN" and c["theta"] is not None:
            sp = None if c["setpoint"] is None else math.degrees(c["setpoint"])
            out.append((c["t"], math.degrees(c["theta"]), sp))
    return out


def _fly(mode: str, seed: int, args: list[str], extra: str) -> tuple[list[dict[str, Any]], Trace]:
    with tempfile.TemporaryDirectory() as tmp:
        cfg = Path(tmp) / "rig.toml"
        cfg.write_text(_config(mode, seed, Path(tmp) / "logs", extra))
        cmd = [sys.executable, "-m", "rigd", "experiment", *args, "--config", str(cfg)]
        subprocess.run(cmd, check=True, capture_output=True, timeout=600)
        (log,) = (Path(tmp) / "logs").glob("*.mcap")
        out = subprocess.run(
            [sys.executable, "-m", "rigd", "replay", str(log), "--json"],
            check=True,
            capture_output=True,
            text=True,
        )
        steps: list[dict[str, Any]] = json.loads(out.stdout)["control"]["steps"]
        return steps, _trace(log)


def _pick(steps: list[dict[str, Any]], start: float, target: float) -> dict[str, Any]:
    for s in steps:
        if abs(s["target_deg"] - target) < 0.5 and abs(s["from_deg"] - start) < 3.0:
            return s
    raise LookupError(f"no step {start}→{target} in {steps}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--modes", nargs="+", default=["pid", "trajectory"])
    ap.add_argument("--trajectory", default="", help="extra [control.trajectory] lines")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "trajectory_steps.json"))
    ap.add_argument("--plot", default=str(ROOT / "docs" / "trajectory_steps.png"))
    a = ap.parse_args()
    runs: dict[str, dict[str, list[dict[str, float]]]] = {}
    shown: dict[tuple[str, str], tuple[float, Trace]] = {}
    for mode in a.modes:
        for name, (args, start, target) in STEPS.items():
            for seed in a.seeds:
                steps, trace = _fly(mode, seed, args, a.trajectory.replace(";", "\n"))
                s = _pick(steps, start, target)
                if seed == a.seeds[0]:
                    shown[(mode, name)] = (s["t_start"], trace)
                row = {
                    "seed": seed,
                    "settle_s": s["settling_time_s"],
                    "overshoot_pct": s["overshoot_pct"],
                    "rise_s": s["rise_time_s"],
                }
                runs.setdefault(mode, {}).setdefault(name, []).append(row)
                print(mode, name, row, flush=True)
    summary = {
        mode: {
            name: {
                key: {
                    "median": statistics.median(r[key] for r in rows),
                    "min": min(r[key] for r in rows),
                    "max": max(r[key] for r in rows),
                }
                for key in ("settle_s", "overshoot_pct", "rise_s")
            }
            for name, rows in steps.items()
        }
        for mode, steps in runs.items()
    }
    result = {
        "what": __doc__.split("\n\n")[0],
        "trajectory_extra": a.trajectory,
        "runs": runs,
        "summary": summary,
    }
    Path(a.out).write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(summary, indent=2))
    if a.plot:
        _plot(shown, summary, Path(a.plot))


def _plot(
    shown: dict[tuple[str, str], tuple[float, Trace]],
    summary: dict[str, Any],
    out: Path,
) -> None:
    """Each step as the daemon flew it (the first seed's run), both modes in one
    panel, the 2 % band shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(STEPS), figsize=(12, 4.2), layout="constrained")
    for ax, (name, (_, start, target)) in zip(axes, STEPS.items(), strict=True):
        band = 0.02 * abs(target - start)
        ax.axhspan(target - band, target + band, color="#e3f5dd")
        for mode, colour in (("pid", "#1f77b4"), ("trajectory", "#d62728")):
            if (mode, name) not in shown:
                continue
            t0, trace = shown[(mode, name)]
            part = [(t - t0, th, sp) for t, th, sp in trace if -0.1 <= t - t0 <= 1.2]
            m = summary[mode][name]
            label = (
                f"{mode}: settle {m['settle_s']['median']:.3f} s "
                f"({m['settle_s']['min']:.3f}–{m['settle_s']['max']:.3f}), "
                f"overshoot {m['overshoot_pct']['median']:.1f} %"
            )
            ax.plot([p[0] for p in part], [p[1] for p in part], color=colour, label=label)
            if mode == "trajectory":
                ref = [(p[0], p[2]) for p in part if p[2] is not None]
                ax.plot(*zip(*ref, strict=True), color=colour, ls=":", lw=1, label="θ_ref")
        ax.set_title(name, loc="left", fontsize=10)
        ax.set_xlabel("time since the step (s)")
        ax.set_ylabel("angle (°)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(
        "the daemon over a pty, simulated rig (ORIENT8, noise on, 200 Hz); "
        "medians and ranges over the seeds",
        fontsize=9,
    )
    fig.savefig(out, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
