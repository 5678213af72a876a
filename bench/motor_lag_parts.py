"""Which part of an IMU device's sensor path biases the motor lag `rigd identify`
finds, on the simulated clock.

Plain command, not a test (about 40 s a flight, 7 flights a stand):

    python bench/motor_lag_parts.py --stands 1 12 14

For each drawn stand (rigd.sim.population), the steps experiment of
bench/population_chain.py flown with [model] the stand's truth (so nothing but
the sensor path is wrong) and sensor_lag_s the datasheet's DLPF delay, on the
stand's own device and with one part of its sensor path changed at a time. Per
flight: the motor lag found (with steps up and steps down fitted apart), and
the angle the host measured against the beam's true one, fitted over the
flight as error = lead·θ̇ + offset (a lead < 0 is a lag: the ideal device's
is the frame's age at the cycle; the simulated DLPF adds 1/(2π·f) less about
1 ms of sampling and integrating at 1 kHz: 6.7, 2.5 and 0.6 ms at 20, 44 and
98 Hz, where the datasheet says 8.3, 4.8 and 2.8). An uncompensated
accelerometer at radius r reads the beam's own acceleration as a tilt,

    atan2(α·r·cos φ − θ̇²·r·sin φ, g + α·r·sin φ + θ̇²·r·cos φ),

φ the sensor's angle from hanging, which the fusion follows at its kp (low on
the swing the tangential term is nearly across gravity: a gate on the
reading's magnitude lets it through, and the vibration changes little).
Where the tangential term wins, low on the swing, the angle leads the beam's
acceleration; where the centripetal one does, near horizontal, it reads low
whichever way the beam moves, so steps up and steps down see different lags.
Writes bench/results/motor_lag_parts.json and prints a table.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

from population_chain import DLPF_DELAY_S, EXPERIMENTS, experiment, new_stand  # noqa: E402

from rigd.config import ModelConfig, load  # noqa: E402
from rigd.config.write import update_config  # noqa: E402
from rigd.core.sink import MemorySink  # noqa: E402
from rigd.identify import motorlag  # noqa: E402
from rigd.sim import population  # noqa: E402
from rigd.sim.virtual import VirtualRig  # noqa: E402

# one change to the stand's sim at a time ("own": none)
PARTS: dict[str, dict[str, Any]] = {
    "own": {},
    "on the bearing (radius 0)": {"imu": {"radius_m": 0.0}},
    "no vibration": {"imu": {"vibration_g": 0.0, "vibration_dps": 0.0}},
    "accelerometer never gated": {"imu": {"accel_gate_g": 0.0}},
    "the gyro alone (fusion kp 0)": {"imu": {"fusion_kp": 0.0}},
    "no timing flaws": {"timing": {"pause_ms": 0.0, "sample_jitter_us": 0.0}},
    "ideal device": {"device": "ideal"},
}
FITTED = ("j_kgm2", "k_v", "k_a", "f_max_n", "thrust_k", "motor_tau_s")
STEPS_ARGS = next(extra for kind, extra, _ in EXPERIMENTS if kind == "steps")


def fly_steps(toml: Path, log: Path) -> tuple[np.ndarray, np.ndarray]:
    """The steps experiment, as bench/population_chain.py flies it, logged to
    ``log``; per cycle in RUN, the measured-minus-true angle and the true rate."""
    err: list[float] = []
    rate: list[float] = []

    def watch(rig: VirtualRig, memory: MemorySink) -> None:
        if memory.cycles:  # a cycle ran in this step: its angle beside the truth's
            if rig.runner.state.name == "RUN":
                s = rig.device.plant.s
                err.append(memory.cycles[-1]["theta"] - s.theta)
                rate.append(s.omega)
            memory.cycles.clear()

    experiment(toml, "steps", log, STEPS_ARGS, watch)
    return np.asarray(err), np.asarray(rate)


def flight(seed: int, part: str) -> dict[str, Any]:
    """Stand ``seed``'s steps with ``part`` changed, and what identify finds."""
    with tempfile.TemporaryDirectory() as tmp:
        toml = Path(tmp) / "rig.toml"
        cfg = new_stand(toml, population.draw(seed).toml())
        truth = ModelConfig.of_plant(cfg.sim.plant).model_dump()
        update_config(toml, {"model": {k: truth[k] for k in FITTED}}, "the truth")
        if PARTS[part]:  # the part's keys only: the rest of the stand's [sim.imu] stays
            update_config(toml, {"sim": PARTS[part]}, "bench")
        if load(toml).sim.device != "imu":  # no filter: no lag to know
            update_config(toml, {"model": {"sensor_lag_s": 0.0}}, "bench")
        err, rate = fly_steps(toml, Path(tmp) / "steps.mcap")
        m = load(toml).model
        assert m is not None
        windows, _ = motorlag.step_windows(Path(tmp) / "steps.mcap")
        found = motorlag.identify(motorlag.known_beam(m), windows, m.sensor_lag_s)
        # error = lead·θ̇ + offset over the flight (the offset: mounting, axis)
        lead, _ = np.linalg.lstsq(np.c_[rate, np.ones_like(rate)], err, rcond=None)[0]
        return {
            "part": part,
            "motor_tau_s": found["motor_tau_s"],
            "motor_tau_sigma": found["motor_tau_sigma"],
            "motor_tau_up_s": found.get("motor_tau_up_s"),
            "motor_tau_down_s": found.get("motor_tau_down_s"),
            "lead_fitted_s": float(lead),
            "sensor_lag_s": m.sensor_lag_s,
        }


def stand(seed: int) -> dict[str, Any]:
    cfg = population.draw(seed)
    imu = load_stand(cfg.toml())
    rows = [flight(seed, part) for part in PARTS]
    for r in rows:
        print(seed, json.dumps(r), flush=True)
    return {"seed": seed, "imu": imu, "flights": rows}


def load_stand(stand_toml: str) -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as tmp:
        toml = Path(tmp) / "rig.toml"
        cfg = new_stand(toml, stand_toml)
    imu = cfg.sim.imu
    return {
        "motor_tau_s": cfg.sim.plant.motor_tau_s,
        "radius_m": imu.radius_m,
        "fusion_kp": imu.fusion_kp,
        "accel_gate_g": imu.accel_gate_g,
        "vibration_g": imu.vibration_g,
        "dlpf_hz": imu.dlpf_hz,
        "datasheet_lag_s": DLPF_DELAY_S.get(imu.dlpf_hz),
    }


def table(stands: list[dict[str, Any]]) -> str:
    head = f"{'stand':>5} {'part':<30}{'τ ms (true)':>14}{'up':>7}{'down':>7}"
    rows = [head + f"{'lead ms':>9}"]
    for s in stands:
        true = s["imu"]["motor_tau_s"] * 1e3
        for f in s["flights"]:
            up, down = f["motor_tau_up_s"] or math.nan, f["motor_tau_down_s"] or math.nan
            tau = f"{f['motor_tau_s'] * 1e3:.1f} ({true:.1f})"
            rows.append(
                f"{s['seed']:>5} {f['part']:<30}{tau:>14}{up * 1e3:>7.1f}{down * 1e3:>7.1f}"
                f"{f['lead_fitted_s'] * 1e3:>9.1f}"
            )
    return "\n".join(rows)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--stands", type=int, nargs="+", default=[1, 12, 14])
    ap.add_argument("--parts", nargs="+", choices=list(PARTS), default=list(PARTS))
    ap.add_argument("--out", type=Path, default=HERE / "results" / "motor_lag_parts.json")
    args = ap.parse_args()
    for part in set(PARTS) - set(args.parts):
        del PARTS[part]
    stands = [stand(seed) for seed in args.stands]
    doc = {"machine": platform.platform(), "parts": PARTS, "stands": stands}
    args.out.write_text(json.dumps(doc, indent=1))
    print(table(stands))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
