"""A population of plausible stands: what `rigd sim --stand random:SEED` draws.

A result that holds on one beam is a hypothesis, so the suite and the benches
draw stands from a documented distribution (domain randomisation, as the
learning-control field judges on randomised dynamics and PX4 and ArduPilot run
SITL across airframes). Each draw is a beam, a propeller, a motor, a sensor at a
pose on the beam, and a device with its own timing. docs/stands.md gives the
distribution and why each range is what it is.

The ranges are drawn in the terms a builder chooses them in, not in the model's:
the thrust that holds the beam level as a share of full thrust (how strong the
motor is), the inertia as a multiple of the point mass's, the swing's damping
ratio. The model's parameters follow from them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from rigd.config import RigConfig

G_M_S2 = 9.81
RANDOM = "random:"


@dataclass(frozen=True)
class Stand:
    """One drawn stand: its config sections ([serial], [sim]) and how it was drawn."""

    seed: int
    serial: dict[str, Any]
    sim: dict[str, Any]
    drawn: dict[str, float]  # the builder's terms (hover share, damping ratio, …)

    def apply(self, cfg: RigConfig) -> RigConfig:
        """``cfg`` flying this stand: its [sim] replaced, its frame type the stand's."""
        data = cfg.model_dump()
        data["serial"] = {**data["serial"], **self.serial}
        data["sim"] = self.sim
        return RigConfig.model_validate(data)

    def toml(self) -> str:
        """The stand as rig.toml sections, to fly it again or to compare with."""
        lines = [f"# rigd sim --stand random:{self.seed}", "[serial]"]
        lines += [f"{k} = {_toml(v)}" for k, v in self.serial.items()]
        blocks: dict[str, dict[str, Any]] = {"sim": {}}
        for key, value in self.sim.items():
            if isinstance(value, dict):
                blocks[f"sim.{key}"] = value
            else:
                blocks["sim"][key] = value
        for name, values in blocks.items():
            lines += ["", f"[{name}]"] + [f"{k} = {_toml(v)}" for k, v in values.items()]
        return "\n".join(lines) + "\n"


def _toml(v: Any) -> str:
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(v)


def parse(spec: str) -> int:
    """The seed of ``random:SEED``; ValueError otherwise."""
    if not spec.startswith(RANDOM) or not spec[len(RANDOM) :].isdigit():
        raise ValueError(f"--stand takes random:SEED (a whole number), not {spec!r}")
    return int(spec[len(RANDOM) :])


def draw(seed: int) -> Stand:
    """The stand of ``seed``: the same every time, on every machine."""
    rng = np.random.default_rng([0x57A2D, seed])
    plant, drawn = _beam(rng)
    imu, sensor = _sensor(rng, plant["l_t_m"])
    timing, device = _timing(rng)
    drawn.update(sensor)
    drawn.update(device)
    frame_type = str(rng.choice(["orient8", "orient16"]))
    sim = {
        "plant": plant,
        "device": "imu",
        "imu": imu,
        "timing": timing,
        "frame_rate_hz": float(rng.choice([100.0, 200.0, 250.0, 500.0])),
        "heading_deg": round(float(rng.uniform(0.0, 360.0)), 1),
        "mounting_seed": int(rng.integers(1 << 30)),
        "clock_ppm": round(float(rng.uniform(-300.0, 300.0)), 1),
        "seed": seed,
    }
    return Stand(seed, {"frame_type": frame_type}, sim, drawn)


def _beam(rng: np.random.Generator) -> tuple[dict[str, Any], dict[str, float]]:
    """The beam, the propeller and the motor ([sim.plant]), and the terms drawn."""
    l_t = rng.uniform(0.15, 0.40)  # bearing to propeller, m
    mass = rng.uniform(0.08, 0.45)  # beam, motor, propeller, sensor, kg
    l_m = l_t * rng.uniform(0.35, 0.75)  # the motor's end is the heavy one
    gyration = rng.uniform(1.15, 2.0)  # J over the point mass's m·l_m² (seed: 1.58)
    j = mass * l_m * l_m * gyration
    hover_share = rng.uniform(0.08, 0.45)  # thrust to hold 90°, of full (seed: 0.097)
    f_max = mass * G_M_S2 * l_m / (hover_share * l_t)
    omega0 = math.sqrt(mass * G_M_S2 * l_m / j)
    zeta = math.exp(rng.uniform(math.log(0.0015), math.log(0.02)))  # bearing's damping
    k_v = 2.0 * zeta * j * omega0
    k_a = j * math.exp(rng.uniform(math.log(0.004), math.log(0.06)))  # seed: 0.019·J
    # A fifth of builders fly an ESC that linearises thrust already (k ≈ 0)
    thrust_k = 0.0 if rng.random() < 0.2 else rng.uniform(0.3, 0.8)
    tau = rng.uniform(0.020, 0.060)  # the motor's lag, s
    plant = {
        "j_kgm2": _sig(j),
        "mass_kg": _sig(mass),
        "l_m_m": _sig(l_m),
        "l_t_m": _sig(l_t),
        "f_max_n": _sig(f_max),
        "k_v": _sig(k_v),
        "k_a": _sig(k_a),
        "motor_tau_s": _sig(tau),
        "thrust_k": round(float(thrust_k), 3),
        "g_m_s2": G_M_S2,
    }
    drawn = {
        "hover_share": float(hover_share),
        "gyration": float(gyration),
        "zeta": float(zeta),
        "omega0_rad_s": omega0,
    }
    return plant, drawn


def _sensor(rng: np.random.Generator, l_t: float) -> tuple[dict[str, Any], dict[str, float]]:
    """The IMU's pose and settings ([sim.imu]). Half the builders put it beside the
    motor, as the seed does; the rest anywhere along the beam."""
    beside = rng.random() < 0.5
    radius = l_t + rng.uniform(-0.02, 0.02) if beside else rng.uniform(0.03, l_t)
    ranges = [(4, 500), (8, 1000), (16, 2000)]  # a well-set device; too-narrow ranges
    accel_g, gyro_dps = ranges[int(rng.integers(len(ranges)))]  # are issue 28's
    imu = {
        "radius_m": round(float(max(0.02, radius)), 3),
        "offset_deg": round(float(rng.uniform(-5.0, 5.0)), 2),
        "accel_range_g": accel_g,
        "gyro_range_dps": gyro_dps,
        "dlpf_hz": float(rng.choice([20.0, 44.0, 98.0])),
        "gyro_bias_dps": round(float(rng.uniform(0.2, 3.0)), 2),
        "vibration_g": round(float(rng.uniform(0.05, 0.8)), 3),
        "vibration_dps": round(float(rng.uniform(0.5, 5.0)), 2),
        "prop_hz": round(float(rng.uniform(80.0, 250.0)), 1),
        "fusion_kp": round(float(rng.uniform(0.5, 3.0)), 2),
        "accel_gate_g": float(rng.choice([0.1, 0.2])),
    }
    return imu, {"beside_motor": float(beside)}


def _timing(rng: np.random.Generator) -> tuple[dict[str, Any], dict[str, float]]:
    """The device's timing ([sim.timing]): a hardware timer or a soft loop, with or
    without a collector's pauses; USB-CDC always (the stands are USB devices)."""
    soft = rng.random() < 0.7
    collector = rng.random() < 0.5
    timing = {
        "sample_jitter_us": round(float(rng.uniform(50.0, 1500.0)), 1) if soft else 0.0,
        "pause_every_s": round(float(rng.uniform(0.5, 5.0)), 2) if collector else 0.0,
        "pause_ms": round(float(rng.uniform(2.0, 15.0)), 2) if collector else 0.0,
        "transport": "usb",
        "host_latency_us": round(float(rng.uniform(60.0, 250.0)), 1),
        "host_latency_spread": 0.5,
    }
    return timing, {"soft_timed": float(soft), "collector": float(collector)}


def _sig(x: float, digits: int = 5) -> float:
    """``x`` to ``digits`` significant digits: a stand as a builder would write it."""
    return float(f"{x:.{digits}g}")
