"""What the sensor path costs the tuned steps: the seed's beam, its tuned gains
(config/sim-tuned.toml, config/sim-trajectory.toml), flown 0→90° from rest on
the simulated clock through devices from ideal to the seed's own.

Plain command, not a test: `python bench/sensor_pose.py` (about five minutes);
`python bench/sensor_pose.py --parts` (about eight) takes the 0.24 m sensor apart.
Devices: "ideal" (the true attitude plus white noise), and `device = "imu"`
(an MPU6050 at a pose on the beam, through the device's 6-axis fusion,
[sim.imu]'s defaults: ±4 g, ±500 °/s, 44 Hz DLPF, Mahony kp 1.0, the
accelerometer trusted within 0.1 g of 1 g) with the sensor 0.05 m from the
bearing and 0.24 m (beside the motor, where the seed puts it), each with and
without a realistic device's timing (bench/locked_loop.py's REALISTIC), each
from five seeds of the simulator's noise. Each step is judged on the
simulator's true angle, against the trajectory mode's
goals (settling ≤ 0.45 s, overshoot ≤ 1 %) and the pid mode's (≤ 2 %). Writes
bench/results/sensor_pose.json.

With ``--parts``, what each part of the path costs: the sensor at 0.24 m with
one thing changed at a time (full-scale ranges wide enough for the stand, the
DLPF wide open, no vibration, no gyro bias, no noise, the gyro alone, the
accelerometer never gated, the sensor on the bearing), and with all of them
changed at once, the direct transport. Writes bench/results/sensor_pose_parts.json.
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
sys.path.insert(0, str(HERE))

from locked_loop import REALISTIC  # noqa: E402
from population_chain import fly_step  # noqa: E402

from rigd.config.write import update_config  # noqa: E402

CONFIGS = {"pid": "sim-tuned.toml", "trajectory": "sim-trajectory.toml"}
DEVICES: dict[str, dict[str, dict[str, Any]]] = {  # name: the config's sections
    "ideal": {"sim": {"device": "ideal"}},
    "imu 0.05 m": {"sim": {"device": "imu"}, "sim.imu": {"radius_m": 0.05}},
    "imu 0.24 m": {"sim": {"device": "imu"}, "sim.imu": {"radius_m": 0.24}},
}


PARTS: dict[str, dict[str, Any]] = {  # the 0.24 m sensor's [sim.imu], one thing changed
    "imu 0.24 m": {},
    "ranges ±16 g, ±2000 °/s": {"accel_range_g": 16, "gyro_range_dps": 2000},
    "DLPF 260 Hz": {"dlpf_hz": 260.0},
    "no vibration": {"vibration_g": 0.0, "vibration_dps": 0.0},
    "no gyro bias": {"gyro_bias_dps": 0.0, "gyro_bias_walk_dps_rts": 0.0},
    "no noise": {"gyro_noise_dps_rthz": 0.0, "accel_noise_ug_rthz": 0.0},
    "gyro alone (kp 0)": {"fusion_kp": 0.0},
    "accelerometer never gated": {"accel_gate_g": 0.0},
    "on the bearing (0 m)": {"radius_m": 0.0},
}
# every change at once but the fusion's own two (its gain, its gate)
PARTS["all of these but the gate"] = {
    k: v
    for name, imu in PARTS.items()
    if name not in ("gyro alone (kp 0)", "accelerometer never gated")
    for k, v in imu.items()
}
for _name, _imu in PARTS.items():
    DEVICES[_name] = {"sim": {"device": "imu"}, "sim.imu": {"radius_m": 0.24, **_imu}}

SEEDS = (1, 2, 3, 4, 5)  # the simulator's noise draws: each configuration flown five times


def _config(toml: Path, mode: str, device: str, timing: bool, seed: int) -> None:
    toml.write_text((HERE.parent / "config" / CONFIGS[mode]).read_text())
    sections = {k: dict(v) for k, v in DEVICES[device].items()}
    sections["sim"]["seed"] = seed
    if timing:  # REALISTIC is written for a TOML file: its strings are quoted
        sections["sim.timing"] = {
            k: v.strip('"') if isinstance(v, str) else v for k, v in REALISTIC.items()
        }
    update_config(toml, sections, "bench/sensor_pose.py")


def _spread(flights: list[dict[str, Any]], key: str) -> dict[str, float | None]:
    values = [f["flown"][key] for f in flights if f["flown"] and f["flown"][key] is not None]
    if len(values) < len(flights):
        return {"median": None, "min": None, "max": None}
    return {"median": statistics.median(values), "min": min(values), "max": max(values)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--parts", action="store_true", help="the 0.24 m sensor taken apart")
    parts = ap.parse_args().parts
    devices = list(PARTS) if parts else ["ideal", "imu 0.05 m", "imu 0.24 m"]
    timings = (False,) if parts else (False, True)
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        toml = Path(tmp) / "rig.toml"
        for mode in CONFIGS:
            for device in devices:
                for timing in timings:
                    flights = []
                    for seed in SEEDS:
                        _config(toml, mode, device, timing, seed)
                        flights.append(fly_step(toml))
                    row = {
                        "mode": mode,
                        "device": device,
                        "imu": DEVICES[device].get("sim.imu", {}),
                        "timing": timing,
                        "faults": [f for x in flights for f in x["faults"]],
                        "settling_time_s": _spread(flights, "settling_time_s"),
                        "overshoot_pct": _spread(flights, "overshoot_pct"),
                        "flights": flights,
                    }
                    rows.append(row)
                    print(json.dumps({k: v for k, v in row.items() if k != "flights"}), flush=True)
    doc = {
        "machine": platform.platform(),
        "seeds": SEEDS,
        "goals": {
            "trajectory": {"settling_s": 0.45, "overshoot_pct": 1.0},
            "pid": {"overshoot_pct": 2.0},
        },
        "steps": rows,
    }
    out = HERE / "results" / ("sensor_pose_parts.json" if parts else "sensor_pose.json")
    out.write_text(json.dumps(doc, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
