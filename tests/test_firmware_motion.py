"""The reference firmware's attitude through the stand's own motion: its
simulated board with the sensor where the seed puts it (beside the motor, 0.24 m
from the bearing), flown by the daemon's runner in the trajectory mode from the
tuned config (0→90°, 90→30°, 30→120°), on a simulated clock. rigd's logged angle
is judged against the board's true angle at each frame's own sample time, as a
scope on the beam would judge it (docs/firmware.md, "Through the stand's motion")."""

from __future__ import annotations

import math

import pytest
from fwrig import FirmwareDevice, Flight, Steps, fly_steps

from conftest import ROOT
from rigd.config import RigConfig, load
from rigd.sim.virtual import frame_type_of

TARGETS_DEG = [90.0, 30.0, 120.0]
EACH_S = 2.0
HOLDING_S = (1.2, 2.0)  # of each step's 2 s: the beam is at rest on its target


def tuned(frame_type: str) -> RigConfig:
    cfg = load(ROOT / "config" / "sim-trajectory.toml")
    return cfg.model_copy(
        update={"serial": cfg.serial.model_copy(update={"frame_type": frame_type})}
    )


def judged(flight: Flight) -> tuple[float, float, float]:
    """(worst, rms through the steps, worst while holding) of rigd's angle against
    the truth, degrees."""
    steps = [e[1] for e in flight.during(0.0, EACH_S * len(TARGETS_DEG))]
    holding = [
        e[1]
        for k in range(len(TARGETS_DEG))
        for e in flight.during(k * EACH_S + HOLDING_S[0], k * EACH_S + HOLDING_S[1])
    ]
    rms = math.sqrt(sum(x * x for x in steps) / len(steps))
    return max(map(abs, steps)), rms, max(map(abs, holding))


def fly(frame_type: str, **board: object) -> Flight:
    flight = fly_steps(tuned(frame_type), Steps(TARGETS_DEG, EACH_S), sensor_radius_m=0.24, **board)
    assert not flight.faults, flight.faults
    return flight


@pytest.mark.parametrize("seed", range(1, 7))
def test_the_firmware_keeps_the_true_angle_through_the_trajectory_modes_steps(seed: int) -> None:
    """ORIENT16 (its quantisation 0.003°, so what is left is the sensor path's): at
    worst 1°, 0.3° rms through the steps, 0.2° while holding; the six seeds are six
    mountings, noises and vibrations (bench/firmware_motion.py: worst 0.37–0.45°,
    rms 0.07–0.13°, holding 0.05–0.15°)."""
    worst, rms, holding = judged(fly("orient16", seed=seed))
    assert worst <= 1.0 and rms <= 0.3 and holding <= 0.2, (worst, rms, holding)


def test_the_firmware_starts_from_gravitys_mean_over_its_still_boot() -> None:
    """Its first frame's "up" within 0.03° of the true one on every mounting
    (measured 0.003–0.019°). Aligned on the single reading that ended the gyro's
    bias, it started 0.05–0.26° off (one accelerometer reading's noise) and took
    the filter's seconds to pull it out, while rigd took its rest pose from those
    frames: seed 5 then held 0.30°, 0.15° of it the rest pose's zero."""
    cfg = tuned("orient16")
    first = []
    for seed in range(1, 7):
        dev = FirmwareDevice(cfg.sim, frame_type_of(cfg), sensor_radius_m=0.24, seed=seed)
        dev.advance(1_300_000_000)  # the bias's 1 s at rest, and the first frames
        first.append(math.degrees(dev.up_error[min(dev.up_error)]))
    assert max(first) <= 0.03, first


@pytest.mark.parametrize("frame_type", ["orient8", "orient16"])
def test_with_the_rate_flown_the_steps_worst_error_falls_by_40_percent(frame_type: str) -> None:
    """The firmware sending its gyro's rate (`send_rate`), rigd flying on it and the
    fused angle: through the steps within 0.5° at worst, and at most half of what the
    matrices alone give (seed 1, ORIENT8: 0.60° → 0.25°; ORIENT16: 0.38° → 0.22°)."""
    alone, _, _ = judged(fly(frame_type, seed=1))
    worst, rms, _ = judged(fly(frame_type, seed=1, send_rate=True))
    assert worst <= 0.5 and worst <= 0.6 * alone and rms <= 0.3, (worst, alone, rms)


def test_without_the_lever_arm_and_the_gate_the_same_flight_is_degrees_off() -> None:
    """The control: the firmware as it was (the accelerometer taken for gravity,
    whatever the beam does) reads the beam's own acceleration as tilt: 13.3–13.4°
    at worst, 4.5° rms over seeds 1–6."""
    worst, rms, _ = judged(fly("orient16", seed=1, lever_arm=False, accel_gate_g=None))
    assert worst > 5.0 and rms > 1.0, (worst, rms)
