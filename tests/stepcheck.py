"""The tuned step against `rigd tune`'s prediction: the range the prediction gives
for a set of frame delays, and which of a measured step's metrics fall outside it.
Shared by the step on the simulated clock and the step over a pty."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import replace
from typing import Any

from rigd.cli.tune import loop_of, plant_of
from rigd.config import RigConfig
from rigd.tune.tuner import PARAMS, step_metrics

PERIOD_S = 0.005
WINDOW_S = 0.8  # the step's rise, overshoot and settling
KEYS = ("rise_time_s", "settling_time_s", "overshoot_pct")


def predicted_range(
    cfg: RigConfig, config_path: str, delays_frames: Iterable[int]
) -> tuple[dict[str, float], dict[str, float], float]:
    """(low, high, first entry into the 2 % band) of the predicted 0→90° step over
    constant frame delays of ``delays_frames`` periods, each with its runs through
    the sensor's noise and quantisation (the daemon sees one such run). The tune's
    own claim, on the expected step at 0 and 1 period, is asserted here too."""
    gains = {p: getattr(cfg.control, p) for p in PARAMS}
    plant, loop = plant_of(cfg, True, config_path), loop_of(cfg)
    preds = [step_metrics(gains, plant, replace(loop, delay_frames=d)) for d in delays_frames]
    lo = {k: min(min(p[k], p["noise"][k][0]) for p in preds) for k in KEYS}
    hi = {k: max(max(p[k], p["noise"][k][1]) for p in preds) for k in KEYS}
    # The tune's claim is on the expected step; one noisy run may exceed 2 % as the
    # prediction's own noisy runs do (up to 2.2 % with ORIENT16, 2.6 % with ORIENT8).
    assert max(p["overshoot_pct"] for p in preds[:2]) <= 2.0, preds
    first_entry = min(_first_band_entry_s(p["trace"], 90.0) for p in preds)
    return lo, hi, first_entry


def _first_band_entry_s(trace: tuple[Any, Any, Any], target_deg: float) -> float:
    """The first time a predicted 0→target step comes within 2 % of the target."""
    t, theta_rad, _ = trace
    inside = [abs(math.degrees(th) - target_deg) <= 0.02 * target_deg for th in theta_rad]
    return float(t[inside.index(True)])


def misses(
    step: dict[str, Any], lo: dict[str, float], hi: dict[str, float], first_entry_s: float
) -> list[str]:
    """Which of the step's metrics (replay's) fall outside the range (empty: none)."""
    missed = []
    if abs(step["from_deg"]) >= 0.5:
        missed.append(f"started at {step['from_deg']}°, not from rest")
    # Measured within 2 periods either side of the prediction; the samples' own times
    # jitter by microseconds, so the bound is 3 periods.
    if (
        not lo["rise_time_s"] - 3 * PERIOD_S
        <= step["rise_time_s"]
        <= hi["rise_time_s"] + 3 * PERIOD_S
    ):
        missed.append(f"rise {step['rise_time_s']}")
    # Settling no later than predicted. Earlier is not a fault, and not bounded by
    # periods: the predicted step dips after its peak to 1.06 to 1.86° inside the 2 %
    # band's edge and re-enters it rising at 40°/s, so one ORIENT8 step (0.45°) moves
    # that time by 11 ms, and a dip a little shallower never leaves the band, which
    # settles the step at its first entry (a CI run measured 0.535 s against 0.550 s).
    # Nothing can settle before that first entry.
    settle = step["settling_time_s"]
    if not first_entry_s - 3 * PERIOD_S <= settle <= hi["settling_time_s"] + 3 * PERIOD_S:
        missed.append(f"settling {settle} (first entry {first_entry_s})")
    # Overshoot within one ORIENT8 step (0.5 % of 90°), the finest the sensor resolves.
    if not lo["overshoot_pct"] - 0.5 <= step["overshoot_pct"] <= hi["overshoot_pct"] + 0.5:
        missed.append(f"overshoot {step['overshoot_pct']}")
    return missed
