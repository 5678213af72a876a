"""The device's attitude lags the beam by its sensor's low-pass ([model] sensor_lag_s):
identify and the tune take it as known, and the plateaus' angle error is in the
staircase's ± (issue 27)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_population_chain import _bench

from rigd.config import ModelConfig, RigConfig, load
from rigd.core.beam import throttle_for
from rigd.recording.mcapfile import McapSink, run_metadata
from rigd.sim.virtual import run_virtual

WALL0 = 1_765_500_000 * 10**9
CONFIG = Path(__file__).resolve().parent.parent / "config"
DLPF_HZ = 20.0
LAG_S = 1.0 / (2.0 * math.pi * DLPF_HZ)  # the simulated sensor's first-order filter
# the IMU on the bearing with nothing but its low-pass: no lever arm, no vibration,
# no bias, no noise
FILTER_ONLY = {
    "radius_m": 0.0,
    "dlpf_hz": DLPF_HZ,
    "vibration_g": 0.0,
    "vibration_dps": 0.0,
    "gyro_bias_dps": 0.0,
    "gyro_bias_walk_dps_rts": 0.0,
    "gyro_noise_dps_rthz": 0.0,
    "accel_noise_ug_rthz": 0.0,
}


@pytest.mark.long(15)
def test_a_known_sensor_lag_is_not_taken_for_the_motors(tmp_path: Path) -> None:
    """Steps through an IMU whose only flaw is a 20 Hz low-pass (8 ms): fitted as if
    the attitude were the beam's, the motor lag reads the filter's share long
    (36.8 ms for 30); with the lag known, within 10 % (28.8 ms)."""
    from rigd.cli.experiment import build_parser, plan
    from rigd.identify import motorlag

    args = build_parser().parse_args(["steps", "--angles-deg", "30,60,90,120", "--dwell-s", "2.5"])
    control, _, duration = plan(args)
    sim = {"device": "imu", "imu": FILTER_ONLY}
    cfg = RigConfig.model_validate({"control": control, "sim": sim})
    path = tmp_path / "steps.mcap"
    meta = run_metadata(cfg, "virtual", WALL0, duration, "steps")
    run_virtual(cfg, duration, None, McapSink(path, meta, WALL0, block_when_full=True))
    plant = motorlag.known_beam(ModelConfig.of_plant(cfg.sim.plant))
    windows, _ = motorlag.step_windows(path)
    true_tau = cfg.sim.plant.motor_tau_s
    unaware = motorlag.identify(plant, windows)["motor_tau_s"]
    known = motorlag.identify(plant, windows, LAG_S)["motor_tau_s"]
    assert unaware > true_tau + 0.5 * LAG_S, unaware
    assert known == pytest.approx(true_tau, rel=0.10)


def _flown_true_and_predicted(lag_s: float) -> tuple[float, float, float]:
    """config/sim-tuned.toml's 0→90° from rest (frame-synchronised, ORIENT16) through
    the filter-only IMU, flown as bench/population_chain.py flies a tuned step:
    the overshoot on the simulator's true angle, and the tune's
    prediction with [model] sensor_lag_s = ``lag_s`` and with none."""
    from rigd.cli.tune import loop_of, plant_of
    from rigd.tune.tuner import PARAMS, step_metrics

    data: dict[str, Any] = load(CONFIG / "sim-tuned.toml").model_dump()
    data["sim"] = {**data["sim"], "device": "imu", "imu": FILTER_ONLY}
    data["serial"] = {**data["serial"], "frame_type": "orient16"}
    data["loop"] = {**data["loop"], "mode": "frame"}
    plant = RigConfig.model_validate(data).sim.plant
    data["model"] = {**ModelConfig.of_plant(plant).model_dump(), "sensor_lag_s": lag_s}
    cfg = RigConfig.model_validate(data)
    flown = _bench().fly_config(cfg)["flown"]  # measured on the true angle
    gains = {p: float(getattr(cfg.control, p)) for p in PARAMS}
    loop = loop_of(cfg)
    assert loop.sensor_lag_s == lag_s
    aware = step_metrics(gains, plant_of(cfg, False, "model"), loop)["overshoot_pct"]
    unaware_loop = dataclasses.replace(loop, sensor_lag_s=0.0)
    unaware = step_metrics(gains, plant_of(cfg, False, "model"), unaware_loop)["overshoot_pct"]
    return flown["overshoot_pct"], aware, unaware


def test_the_tunes_batch_flies_the_sensors_lag() -> None:
    """Gains tuned for an ideal attitude, flown through an 8 ms low-pass, overshoot
    by about 10 % on the true angle; the batch without the lag predicts under 1 %,
    with it about 6.5 %: most of the way (the rest is the device's, its filter
    discrete at 1 kHz and its fusion's)."""
    flown, aware, unaware = _flown_true_and_predicted(LAG_S)
    assert flown > 3.0 * unaware, (flown, unaware)
    assert abs(flown - aware) < 0.5 * abs(flown - unaware), (flown, aware, unaware)


def test_the_staircase_owns_up_to_the_angles_error() -> None:
    """Six exact plateaus of a k = 0.5 propeller, their angles read off by a bias
    that grows with the throttle to 0.08° (a fusion's gate under vibration does
    this): the residuals alone give K and k errors far too small to cover it; with
    each plateau's angle taken as off by the device's 0.1°, both are within 2σ.
    On ORIENT8 the frame's resolution adds to it."""
    from rigd.identify import staircase

    share_true, k_true = 0.3, 0.5
    theta = np.radians([20.0, 35.0, 50.0, 65.0, 80.0, 90.0])
    u = throttle_for(k_true, share_true * np.sin(theta), np.sqrt)
    seen = theta + np.radians(0.08) * u / u.max()
    points = [(float(s), float(x), 300) for s, x in zip(np.sin(seen), u, strict=True)]

    def z(angle_sigma: float) -> tuple[float, float]:
        res = staircase.identify(points, angle_sigma)
        return (
            (res["hover_share"] - share_true) / res["hover_share_sigma"],
            (res["curve_k"] - k_true) / res["curve_k_sigma"],
        )

    assert max(abs(x) for x in z(1e-9)) > 2.0
    assert max(abs(x) for x in z(math.radians(staircase.ATTITUDE_SIGMA_DEG))) <= 2.0
    resolution_deg = math.degrees(staircase.ORIENT8_SIGMA_RAD)  # (1/127 rad)/√12
    assert resolution_deg == pytest.approx(0.130, abs=0.001)
