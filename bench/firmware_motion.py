"""What each part of the reference firmware's sensor path buys, through the
stand's own motion (docs/firmware.md, "Through the stand's motion").

Plain command, not a test: `python bench/firmware_motion.py` (about a minute).
The daemon's runner flies the firmware on its simulated board (the sensor at
0.24 m from the bearing, the propeller's vibration, the DLPF's delay,
saturation at the ranges) in the trajectory mode from config/sim-trajectory.toml:
0→90°, 90→30°, 30→120°, 2 s each, on a simulated clock, as
tests/test_firmware_motion.py does. For each variant of the firmware and six
board seeds (mountings, noise, vibration phase): rigd's logged angle against the
board's true angle at each frame's sample time, at worst and rms through the
steps and at worst while holding (the last 0.8 s of each step), and the angle
between the firmware's "up" and the true one. Writes
bench/results/firmware_motion.json.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "firmware"))
from test_firmware_motion import fly, judged  # noqa: E402

OUT = ROOT / "bench" / "results" / "firmware_motion.json"
SEEDS = range(1, 7)
# name → (frame type, the board's parameters for the firmware)
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "as it was: no compensation, no gate": ("orient16", {"lever_arm": False, "accel_gate_g": None}),
    "the gate alone": ("orient16", {"lever_arm": False}),
    "the compensation alone": ("orient16", {"accel_gate_g": None}),
    "both (the default)": ("orient16", {}),
    "both, ±500 °/s and ±4 g": ("orient16", {"gyro_fs": 1, "accel_fs": 1}),
    "both, on ORIENT8": ("orient8", {}),
    "both, the rate sent and flown": ("orient16", {"send_rate": True}),
    "both, on ORIENT8, the rate sent and flown": ("orient8", {"send_rate": True}),
}


def one(frame_type: str, board: dict[str, Any], seed: int) -> dict[str, float]:
    flight = fly(frame_type, seed=seed, **board)
    worst, rms, holding = judged(flight)
    up = [e[2] for e in flight.during(0.0, 6.0)]
    return {
        "worst_deg": round(worst, 3),
        "rms_deg": round(rms, 3),
        "holding_worst_deg": round(holding, 3),
        "up_worst_deg": round(max(up), 3),
        "up_rms_deg": round(math.sqrt(sum(u * u for u in up) / len(up)), 3),
        "accel_rejected": flight.stats["accel_rejected"],
        "gyro_clipped": flight.stats["gyro_clipped"],
    }


def main() -> None:
    out: dict[str, Any] = {}
    for name, (frame_type, board) in VARIANTS.items():
        runs = {str(s): one(frame_type, board, s) for s in SEEDS}
        span = {
            k: [min(r[k] for r in runs.values()), max(r[k] for r in runs.values())]
            for k in ("worst_deg", "rms_deg", "holding_worst_deg", "up_worst_deg", "up_rms_deg")
        }
        out[name] = {"frame_type": frame_type, "board": board, "span": span, "seeds": runs}
        print(name, span, flush=True)
    OUT.write_text(json.dumps({"what": __doc__.split("\n\n")[0], "variants": out}, indent=1) + "\n")


if __name__ == "__main__":
    main()
