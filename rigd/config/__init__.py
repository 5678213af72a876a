"""``rig.toml``: read with tomllib, validated by pydantic, every number bounded.

Unknown keys are rejected, so a typo is an error rather than a silently ignored
setting. Units are in the key names (``_deg``, ``_s``, ``_hz``, ``_kg``...).
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import (
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from rigd.config._section import _Section
from rigd.config.sim import ImuConfig, PlantConfig, SimConfig, TimingConfig
from rigd.errors import ConfigError
from rigd.units import NS

__all__ = [
    "SIM_PORT",
    "CalibrationConfig",
    "ControlConfig",
    "CtlConfig",
    "ImuConfig",
    "LandingConfig",
    "LogConfig",
    "LoopConfig",
    "ModelConfig",
    "PlantConfig",
    "RigConfig",
    "SafetyConfig",
    "SerialConfig",
    "ServiceConfig",
    "SimConfig",
    "StepConfig",
    "TimingConfig",
    "TrajectoryConfig",
    "in_time_order",
    "load",
    "validate",
]

SIM_PORT = "sim"  # serial.port value that starts the built-in simulated rig on a pty


class SerialConfig(_Section):
    port: str = Field("/dev/ttyACM0", min_length=1, description="tty path, or 'sim'")
    baudrate: int = Field(115200, ge=1200, le=12_000_000, description="ignored by USB-CDC")
    frame_type: Literal["orient8", "orient16"] = "orient8"


class LoopConfig(_Section):
    rate_hz: float = Field(200.0, ge=10.0, le=2000.0)
    pacer: Literal["auto", "timerfd", "call_at"] = Field(
        "auto", description="how the loop wakes: auto is timerfd on Linux"
    )
    mode: Literal["fixed", "frame", "locked"] = Field(
        "locked",
        description="locked: the deadlines follow the device's frames (a DLL); "
        "frame: a cycle per orientation frame, the deadline as watchdog",
    )
    lock_bandwidth_hz: float = Field(0.5, gt=0.0, le=20.0, description="the DLL's bandwidth")
    lock_margin_us: float = Field(
        200.0, ge=0.0, le=100_000.0, description="least time after a frame's expected arrival"
    )
    # Optional real-time settings for the control thread, each applied when permitted.
    rt_priority: int = Field(0, ge=0, le=99, description="SCHED_FIFO priority; 0 = off")
    lock_memory: bool = Field(False, description="mlockall: no page faults on the loop")
    cpus: list[int] = Field(default_factory=list, description="CPU affinity of the loop")

    @property
    def period_ns(self) -> int:
        """The cycle's period, to the nanosecond: the one rounding of ``rate_hz``."""
        return round(NS / self.rate_hz)


class LogConfig(_Section):
    dir: str = Field("logs", min_length=1)
    # A lab lists the runs of all its stands together (rigd runs --rig NAME).
    rig: str = Field(
        "",
        pattern=r"^[A-Za-z0-9_]{0,64}$",
        description="the stand's name in its logs (empty: the config file's name, as rigd@NAME)",
    )
    chunk_kib: int = Field(128, ge=16, le=4096, description="MCAP chunk size")
    flush_s: float = Field(1.0, gt=0.0, le=10.0, description="bounds the log lost in a crash")
    # 15 rather than zstd's default 3: 1 s chunks are small (13 B/cycle less at
    # 500 Hz). rigd caps the level's search depth at 2² candidates: ≤ 0.25 B/cycle
    # more, a third less compression time (docs/performance.md).
    zstd_level: int = Field(15, ge=1, le=22, description="compression of the MCAP chunks")
    # Below the loop, never starved: SCHED_IDLE got no CPU at all beside a busy
    # process, so a start waited on it and a stop took a minute (docs/performance.md).
    writer_nice: int = Field(
        10, ge=0, le=19, description="nice steps the log writer runs below the daemon"
    )
    # Off by default: the bytes cost ≈ 75 B/cycle on disk, more than everything else.
    raw: bool = Field(False, description="record the raw bytes received and sent")
    # A service flies for days: a file's index stays in memory until it closes, and a
    # crash loses the summary of an unbounded file. Each part is a complete MCAP.
    split_s: float = Field(
        3600.0, ge=0.0, description="go on in a new file after this long (0: never)"
    )
    split_mib: float = Field(0.0, ge=0.0, description="go on in a new file at this size (0: never)")
    # A service flies for months: as each part opens, the oldest whole runs go.
    keep_days: float = Field(
        0.0, ge=0.0, description="remove runs that began longer ago than this (0: keep)"
    )
    keep_gib: float = Field(
        0.0,
        ge=0.0,
        description="remove the oldest runs to keep the log dir under this (0: no bound)",
    )


class CalibrationConfig(_Section):
    mode: Literal["motor", "hand"] = "motor"
    still_window_s: float = Field(0.5, ge=0.05, le=10.0)
    still_tol_deg: float = Field(0.8, gt=0.0, le=10.0)
    still_timeout_s: float = Field(
        3.0, gt=0.0, le=600.0, description="calibrating this long without a rest pose: say why"
    )
    swing_max_deg: float = Field(
        6.0, ge=0.0, le=20.0, description="a swing up to this is a rest pose; 0: still only"
    )
    swing_window_s: float = Field(4.0, ge=0.5, le=60.0, description="longest swing looked at")
    swing_off_axis_deg: float = Field(
        0.6, gt=0.0, le=10.0, description="rms motion off one axis that is not a swing"
    )
    swing_axis_tol_deg: float = Field(5.0, gt=0.0, le=45.0, description="lift's axis vs swing's")
    min_lift_deg: float = Field(25.0, ge=5.0, le=120.0)
    lift_frames: int = Field(5, ge=1, le=100, description="frames averaged into M2")
    lift_ramp_per_s: float = Field(0.15, gt=0.0, le=2.0, description="throttle per second")
    lift_cap: float = Field(0.35, gt=0.0, le=1.0, description="throttle the lift never exceeds")
    lift_timeout_s: float = Field(8.0, gt=0.0, le=120.0)
    axis_tol_deg: float = Field(8.0, gt=0.0, le=45.0, description="axis vs horizontal")


class SafetyConfig(_Section):
    tilt_tol_deg: float = Field(8.0, gt=0.0, le=45.0)
    tilt_debounce_frames: int = Field(3, ge=1, le=49, description="median over this many")
    max_angle_deg: float = Field(170.0, gt=0.0, le=179.0)
    rate_mismatch_deg: float = Field(
        5.0, gt=0.0, le=90.0, description="with the gyro: fused angle vs the matrices'"
    )
    stale_ms: float = Field(100.0, ge=5.0, le=5000.0)
    frozen_frames: int = Field(20, ge=2, le=10_000, description="MCU clock not advancing")
    frozen_content_s: float = Field(2.0, ge=0.0, le=60.0, description="identical bytes; 0 = off")
    # ...while the throttle moved at least this much: a still beam on a quiet device
    # sends identical ORIENT8 frames for seconds (0.45° steps), a stuck sensor under a
    # throttle that moves cannot
    frozen_content_du: float = Field(0.05, ge=0.0, le=1.0, description="throttle moved, 0…1")
    invalid_streak: int = Field(10, ge=1, le=10_000)
    rotation_tol: float = Field(0.06, gt=0.0, le=0.5, description="max |MᵀM − I| element")
    late_streak: int = Field(5, ge=1, le=10_000, description="consecutive overrun cycles")
    arm_timeout_s: float = Field(1.0, gt=0.0, le=30.0)


class StepConfig(_Section):
    t_s: float = Field(ge=0.0, le=86_400.0)
    setpoint_deg: float = Field(ge=0.0, le=179.0)


def in_time_order(steps: list[StepConfig]) -> list[StepConfig]:
    """A profile's steps, checked to be in time order (a config's, a `rigd ctl` one's)."""
    times = [s.t_s for s in steps]
    if times != sorted(times):
        raise ValueError("profile steps must be in time order")
    return steps


class TrajectoryConfig(_Section):
    """``control.mode = "trajectory"``: the reference the model can fly
    (:mod:`rigd.core.trajectory`) and the PID's gains on what is left of it. The
    defaults are ``rigd tune``'s on the seed's beam (as the pid mode's are the
    seed's gains): tune them on yours."""

    margin: float = Field(0.1, ge=0.0, le=0.5, description="the reference's throttle ≤ 1 − this")
    floor: float = Field(
        0.035, ge=0.0, le=0.5, description="...and ≥ this: upward it brakes with gravity against it"
    )
    descent_brake: float = Field(
        0.15, gt=0.0, le=1.0, description="a descent brakes with this share of the headroom"
    )
    capture_hz: float = Field(5.0, gt=0.0, le=50.0, description="the capture's triple pole")
    kp: float = Field(0.43, ge=0.0, le=100.0, description="per rad of θ − θ_ref")
    ki: float = Field(1.15, ge=0.0, le=100.0, description="per rad·s")
    kd: float = Field(0.068, ge=0.0, le=100.0, description="per rad/s of ω − ω_ref")
    d_filter_hz: float = Field(53.5, gt=0.0, le=1000.0)
    i_band_deg: float = Field(7.7, gt=0.0, le=180.0, description="beyond it, I bleeds to 0")


class ControlConfig(_Section):
    mode: Literal["pid", "trajectory"] = Field(
        "pid", description="pid: a ramped setpoint; trajectory: the model's reference + PID"
    )
    setpoint_deg: float = Field(90.0, ge=0.0, le=179.0)
    profile: list[StepConfig] = Field(default_factory=list, max_length=10_000)
    setpoint_rate_deg_s: float = Field(120.0, gt=0.0, le=3600.0)
    kp: float = Field(0.3, ge=0.0, le=100.0, description="per rad")
    ki: float = Field(0.5, ge=0.0, le=100.0, description="per rad·s")
    kd: float = Field(0.05, ge=0.0, le=100.0, description="per rad/s")
    ks: float = Field(0.09, ge=0.0, le=1.0, description="feed-forward gain on sin(setpoint)")
    d_filter_hz: float = Field(20.0, gt=0.0, le=1000.0)
    rate_window_frames: int = Field(4, ge=2, le=100, description="cycles in the rate fit")
    rate_source: Literal["auto", "fit", "gyro"] = Field(
        "auto",
        description="the rate and angle: auto, the device's gyro where its frames carry "
        "one, else the fit; fit: always the fit; gyro: refuse to arm without one",
    )
    fusion_tau_s: float = Field(
        0.5, gt=0.0, le=60.0, description="with the gyro: how slowly the matrices' angle corrects"
    )
    i_limit: float = Field(0.5, ge=0.0, le=1.0, description="|I term| bound, throttle units")
    i_band_deg: float = Field(180.0, gt=0.0, le=180.0, description="beyond it, I bleeds to 0")
    trajectory: TrajectoryConfig = Field(default_factory=TrajectoryConfig)

    _profile_sorted = field_validator("profile")(in_time_order)


class LandingConfig(_Section):
    rate_deg_s: float = Field(60.0, gt=0.0, le=3600.0)
    done_deg: float = Field(8.0, gt=0.0, le=90.0)
    timeout_s: float = Field(4.0, gt=0.0, le=120.0)


class ModelConfig(_Section):
    """The beam as identified; enables the model-based feed-forward."""

    mass_kg: float = Field(gt=0.0, le=100.0)
    l_m_m: float = Field(gt=0.0, le=10.0, description="axis to centre of mass")
    l_t_m: float = Field(gt=0.0, le=10.0, description="axis to propeller")
    f_max_n: float = Field(gt=0.0, le=10_000.0)
    g_m_s2: float = Field(9.81, gt=0.0, le=100.0)
    # The dynamics, as identified; `rigd tune` needs them.
    j_kgm2: float | None = Field(None, gt=0.0, le=100.0, description="inertia about the axis")
    k_v: float | None = Field(None, ge=0.0, le=10.0, description="viscous drag, N·m·s")
    k_a: float | None = Field(None, ge=0.0, le=10.0, description="air drag, N·m·s²")
    motor_tau_s: float | None = Field(None, ge=0.0, le=5.0, description="motor lag")
    # The propeller's thrust curve, as [sim.plant]'s (rigd.core.beam); the cycle
    # commands thrust and maps it through the curve's inverse, as PX4 does.
    thrust_k: float = Field(0.0, ge=0.0, lt=1.0, description="thrust = F_max·((1 − k)·u + k·u²)")
    # How far the device's attitude lags the beam, as one first-order lag: its
    # sensor's low-pass (an MPU6050's DLPF, whose datasheet gives the delay of
    # each setting: 44 Hz 4.8 ms, 20 Hz 8.3 ms). A step's data cannot tell it from
    # the motor's lag, so identify and the tune take it as known.
    sensor_lag_s: float = Field(0.0, ge=0.0, le=0.1, description="the attitude's lag (DLPF)")

    @property
    def curve_k(self) -> float | None:
        """The thrust curve's k, None for a linear propeller (no arithmetic at all)."""
        return self.thrust_k or None

    @classmethod
    def of_plant(cls, p: PlantConfig) -> ModelConfig:
        """A simulated beam as `rigd identify` would find it: exactly (for a run on
        the simulated rig with the truth as its model)."""
        return cls(
            mass_kg=p.mass_kg,
            l_m_m=p.l_m_m,
            l_t_m=p.l_t_m,
            f_max_n=p.f_max_n,
            g_m_s2=p.g_m_s2,
            j_kgm2=p.j_kgm2,
            k_v=p.k_v,
            k_a=p.k_a,
            motor_tau_s=p.motor_tau_s,
            thrust_k=p.thrust_k,
        )

    @property
    def hover_gain(self) -> float:
        """The share of full thrust that holds the beam level (90°): m·g·l_m / (F_max·l_T)
        (the throttle too, for a linear propeller).
        ``rigd tune``'s Plant computes the same from the same products."""
        return self.mass_kg * self.g_m_s2 * self.l_m_m / (self.f_max_n * self.l_t_m)


class ServiceConfig(_Section):
    state_dir: str = Field(
        "", description="fault latch directory; empty: $STATE_DIRECTORY if set, else no latch"
    )


class CtlConfig(_Section):
    socket: str = Field(
        "", description="control socket; empty: $RUNTIME_DIRECTORY/rigd.sock if set, else none"
    )
    setpoint_min_deg: float = Field(0.0, ge=0.0, le=179.0, description="lowest `rigd ctl` angle")
    setpoint_max_deg: float = Field(150.0, ge=0.0, le=179.0, description="highest one")
    max_clients: int = Field(8, ge=1, le=64)
    requests_per_s: float = Field(50.0, gt=0.0, le=10_000.0, description="per client")

    @model_validator(mode="after")
    def _bounds_ordered(self) -> CtlConfig:
        if self.setpoint_min_deg > self.setpoint_max_deg:
            raise ValueError("setpoint_min_deg must not exceed setpoint_max_deg")
        return self


class RigConfig(_Section):
    serial: SerialConfig = Field(default_factory=SerialConfig)
    loop: LoopConfig = Field(default_factory=LoopConfig)
    log: LogConfig = Field(default_factory=LogConfig)
    calibration: CalibrationConfig = Field(default_factory=CalibrationConfig)
    safety: SafetyConfig = Field(default_factory=SafetyConfig)
    control: ControlConfig = Field(default_factory=ControlConfig)
    landing: LandingConfig = Field(default_factory=LandingConfig)
    model: ModelConfig | None = None
    sim: SimConfig = Field(default_factory=SimConfig)
    service: ServiceConfig = Field(default_factory=ServiceConfig)
    ctl: CtlConfig = Field(default_factory=CtlConfig)


Overrides = dict[str, dict[str, Any]]


def _key(loc: tuple[int | str, ...]) -> str:
    parts: list[str] = []
    for p in loc:
        if isinstance(p, int):
            parts[-1] = f"{parts[-1]}[{p}]" if parts else f"[{p}]"
        else:
            parts.append(p)
    return ".".join(parts)


def validate(data: dict[str, Any], path: str) -> RigConfig:
    """Validate a parsed document; the first problem becomes one ConfigError."""
    try:
        cfg = RigConfig.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
        value = err.get("input")
        if err["type"] != "extra_forbidden" and not isinstance(value, dict | list):
            msg = f"{msg} (got {value!r})"
        raise ConfigError(path, _key(tuple(err["loc"])), msg) from None
    _check_mode(cfg, path)
    return cfg


def _check_mode(cfg: RigConfig, path: str) -> None:
    """The trajectory mode flies the identified model: without its dynamics there is
    nothing to fly (said at load, not at the first step)."""
    if cfg.control.mode != "trajectory":
        return
    m = cfg.model
    if m is None or None in (m.j_kgm2, m.k_v, m.k_a, m.motor_tau_s):
        raise ConfigError(
            path,
            "control.mode",
            "'trajectory' needs [model] with j_kgm2, k_v, k_a and motor_tau_s (rigd identify)",
        )


def load(path: str | Path, overrides: Overrides | None = None) -> RigConfig:
    """Read and validate ``path``; ``overrides`` (from CLI flags) win over the file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(str(p), "", "no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(str(p), "", f"cannot read: {exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(p), "", f"TOML syntax error: {exc}") from None
    for section, values in (overrides or {}).items():
        current = data.get(section)
        merged = dict(current) if isinstance(current, dict) else {}
        merged.update(values)
        data[section] = merged
    return validate(data, str(p))
