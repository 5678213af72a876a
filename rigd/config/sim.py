"""``[sim]``: the simulated stand, its sensor, its device's timing.

The defaults are the ideal device the suite grew up on: the seed's beam, a
sensor whose attitude is the truth plus white noise, frames sampled on a perfect
clock and delivered at once. ``device = "imu"`` makes the attitude the way a
device does (an MPU6050 at a pose on the beam, through a 6-axis fusion), and
``[sim.timing]`` gives the device a soft-timed loop and USB-CDC's delivery.
``rigd sim --stand random:SEED`` draws all of it from a population of stands
(rigd.sim.population).
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from rigd.config._section import _Section


class PlantConfig(_Section):
    """The simulated beam (defaults: the seed's script values)."""

    j_kgm2: float = Field(2036.662e-6 + 0.181 * 0.13882**2, gt=0.0, le=100.0)
    mass_kg: float = Field(0.181, gt=0.0, le=100.0)
    l_m_m: float = Field(0.13882, gt=0.0, le=10.0)
    l_t_m: float = Field(0.254, gt=0.0, le=10.0)
    f_max_n: float = Field(10.0, gt=0.0, le=10_000.0)
    k_v: float = Field(1.850e-4, ge=0.0, le=10.0)
    k_a: float = Field(1.058e-4, ge=0.0, le=10.0)
    motor_tau_s: float = Field(0.03, ge=0.0, le=5.0)
    # PX4's THR_MDL_FAC: thrust = F_max·((1 − k)·u + k·u²); 0 is a linear propeller,
    # a real one is nearer ArduPilot's MOT_THST_EXPO default, 0.65 (rigd.core.beam)
    thrust_k: float = Field(0.0, ge=0.0, lt=1.0, description="the propeller's thrust curve")
    g_m_s2: float = Field(9.81, gt=0.0, le=100.0)
    stop_deg: float = Field(175.0, gt=0.0, le=180.0, description="mechanical end stop")

    def torques(self) -> tuple[float, float, float, float, float, float]:
        """(J, m·g·l_m, F_max·l_T, k_v, k_a, τ): the beam as its torques (N·m) and J."""
        mgl_nm, thrust_nm = self.mass_kg * self.g_m_s2 * self.l_m_m, self.f_max_n * self.l_t_m
        return self.j_kgm2, mgl_nm, thrust_nm, self.k_v, self.k_a, self.motor_tau_s


class ImuConfig(_Section):
    """The sensor of ``device = "imu"``: an MPU6050 on the beam (its datasheet's
    figures), read at the device's 1 kHz tick."""

    # Where it sits: the seed's sensor is beside the motor at the beam's end. The
    # position is at radius_m from the bearing, offset_deg off the line from the
    # bearing to the centre of mass (the seed's φ), in the plane of the swing.
    radius_m: float = Field(0.24, ge=0.0, le=5.0, description="bearing to sensor")
    offset_deg: float = Field(0.0, ge=-180.0, le=180.0, description="off the line to the CoM")
    accel_range_g: Literal[2, 4, 8, 16] = Field(4, description="full scale, saturates beyond")
    gyro_range_dps: Literal[250, 500, 1000, 2000] = Field(500, description="full scale")
    dlpf_hz: float = Field(44.0, ge=5.0, le=260.0, description="digital low-pass (DLPF_CFG 3)")
    gyro_noise_dps_rthz: float = Field(0.005, ge=0.0, le=1.0, description="rate noise density")
    accel_noise_ug_rthz: float = Field(400.0, ge=0.0, le=10_000.0, description="noise density")
    gyro_bias_dps: float = Field(0.5, ge=0.0, le=50.0, description="σ of each axis' bias at boot")
    gyro_bias_walk_dps_rts: float = Field(
        0.005, ge=0.0, le=10.0, description="the bias' random walk, °/s/√s"
    )
    # The propeller's imbalance shakes the beam at its rotation rate; the force grows
    # with the square of the speed, i.e. with thrust.
    vibration_g: float = Field(0.3, ge=0.0, le=20.0, description="amplitude at full thrust")
    vibration_dps: float = Field(2.0, ge=0.0, le=500.0, description="the gyro's, at full thrust")
    prop_hz: float = Field(150.0, ge=1.0, le=1000.0, description="rotation rate at full thrust")
    # The device's fusion (Mahony): the accelerometer pulls "up" back with kp rad/s
    # per rad of error, and only while it reads within accel_gate_g of 1 g (0: always).
    fusion_kp: float = Field(1.0, ge=0.0, le=100.0)
    fusion_ki: float = Field(0.0, ge=0.0, le=10.0)
    accel_gate_g: float = Field(0.1, ge=0.0, le=10.0)
    # The device knows where its sensor is and takes the beam's own acceleration
    # there, α × r + ω × (ω × r), out of the accelerometer before the fusion (the
    # reference firmware's sensor_pos_m; PX4's EKF2_IMU_POS)
    lever_arm: bool = False


class TimingConfig(_Section):
    """When the device samples and how its bytes reach the host."""

    # A soft-timed MCU loop samples late by |N(0, σ)|; a collector-like pause now
    # and then stops it (the frames due in a pause are sampled after it, at once).
    sample_jitter_us: float = Field(0.0, ge=0.0, le=20_000.0, description="σ of the lateness")
    pause_every_s: float = Field(0.0, ge=0.0, le=3600.0, description="mean interval; 0: none")
    pause_ms: float = Field(0.0, ge=0.0, le=500.0, description="how long a pause lasts")
    # "usb": USB-CDC full speed, bytes cross in the 1 ms frames the host schedules,
    # then wait for the host's driver and scheduler (log-normal around its median).
    transport: Literal["direct", "usb"] = "direct"
    host_latency_us: float = Field(120.0, ge=0.0, le=100_000.0, description="median, usb")
    host_latency_spread: float = Field(0.5, ge=0.0, le=3.0, description="σ of its log, usb")


class SimConfig(_Section):
    plant: PlantConfig = Field(default_factory=PlantConfig)
    # "ideal": the true attitude plus white noise; "imu": an MPU6050 at a pose on the
    # beam through a 6-axis fusion ([sim.imu])
    device: Literal["ideal", "imu"] = "ideal"
    imu: ImuConfig = Field(default_factory=ImuConfig)
    timing: TimingConfig = Field(default_factory=TimingConfig)
    frame_rate_hz: float = Field(200.0, ge=1.0, le=5000.0)
    status_rate_hz: float = Field(20.0, ge=10.0, le=1000.0)
    noise: float = Field(0.002, ge=0.0, le=0.2, description="σ per matrix element (ideal)")
    heading_drift_deg_s: float = Field(0.2, ge=-90.0, le=90.0, description="ideal")
    heading_deg: float = Field(30.0, ge=-360.0, le=360.0, description="bearing axis azimuth")
    mounting_seed: int | None = Field(7, description="random sensor mounting; none = aligned")
    seed: int = Field(1, ge=0)
    watchdog_ms: float = Field(100.0, ge=10.0, le=10_000.0)
    # each orientation frame carries the gyro's rate (types 0x11, 0x12; docs/protocol.md)
    send_rate: bool = False
    clock_ppm: float = Field(
        0.0, ge=-10_000.0, le=10_000.0, description="the MCU's crystal against the host's clock"
    )
