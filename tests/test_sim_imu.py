"""The simulated device's IMU and fusion (rigd/sim/imu.py, fusion.py,
attitude.py): the physics a sensor on the moving beam reads, and a device that
makes its attitude from it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rigd.config import ImuConfig, RigConfig
from rigd.core.orientation import rot
from rigd.core.safety import State
from rigd.sim.fusion import Mahony, matrix_of, quat_of
from rigd.sim.imu import G_M_S2, Imu, rows_of
from rigd.sim.virtual import VirtualRig

AXIS = (math.cos(0.5), math.sin(0.5), 0.0)
QUIET = ImuConfig(
    gyro_noise_dps_rthz=0.0,
    accel_noise_ug_rthz=0.0,
    gyro_bias_dps=0.0,
    gyro_bias_walk_dps_rts=0.0,
    vibration_g=0.0,
    vibration_dps=0.0,
    dlpf_hz=260.0,
    accel_range_g=16,
    gyro_range_dps=2000,
)
IDENTITY = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


def _imu(cfg: ImuConfig, mount: np.ndarray | None = None) -> Imu:  # type: ignore[type-arg]
    rows = IDENTITY if mount is None else rows_of(mount)
    return Imu(cfg, AXIS, rows, 0.001, np.random.default_rng(3))


def _settled(imu: Imu, *state: float) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[type-arg]
    """The readings once the low-pass has settled on a held state."""
    for _ in range(200):
        accel, gyro = imu.sample((0.0, 0.0, 1.0), *state)
    return np.array(accel), np.array(gyro)


@pytest.mark.parametrize("theta_deg", [0.0, 40.0, 90.0, 150.0])
def test_a_still_sensor_reads_one_g_up_in_its_own_axes(theta_deg: float) -> None:
    """Held still at θ, the accelerometer reads the world's up (1 g) seen from the
    sensor, mounted at any angle, and the gyro nothing."""
    mount = rot(np.array([0.3, -0.8, 0.5]) / np.linalg.norm([0.3, -0.8, 0.5]), 1.1)
    theta = math.radians(theta_deg)
    accel, gyro = _settled(_imu(QUIET.model_copy(update={"radius_m": 0.24}), mount), theta, 0, 0, 0)
    sensor_to_stand = rot(np.array(AXIS), theta) @ mount
    assert np.allclose(accel, sensor_to_stand.T @ [0.0, 0.0, 1.0], atol=1e-3)
    assert np.allclose(gyro, 0.0, atol=1e-3)


def test_the_beams_own_motion_adds_alpha_cross_r_and_the_centripetal_pull() -> None:
    """At the seed's full-thrust acceleration (460 rad/s²) 0.24 m out, the sensor
    reads 11.3 g along the swing's tangent on top of gravity; spinning at 10 rad/s,
    2.45 g toward the bearing. The gyro reads the rate about the axis."""
    imu = _imu(QUIET.model_copy(update={"radius_m": 0.24}))
    accel, _ = _settled(imu, 0.0, 0.0, 460.0, 0.0)  # at rest, hanging: tangent horizontal
    extra = accel - [0.0, 0.0, 1.0]
    assert np.linalg.norm(extra) == pytest.approx(460.0 * 0.24 / G_M_S2, rel=1e-3)
    assert abs(float(np.dot(extra, AXIS))) < 1e-3  # in the swing's plane (to an LSB)
    imu = _imu(QUIET.model_copy(update={"radius_m": 0.24}))
    accel, gyro = _settled(imu, math.pi / 2, 10.0, 0.0, 0.0)  # level, the sensor out along the beam
    beam = rot(np.array(AXIS), math.pi / 2)  # sensor → stand, the mounting aligned
    r = beam @ [0.0, 0.0, -0.24]
    assert np.allclose(beam @ accel - [0.0, 0.0, 1.0], -100.0 * r / G_M_S2, atol=2e-3)
    assert np.allclose(gyro, 10.0 * np.array(AXIS), atol=2e-3)


def test_the_ranges_saturate_and_the_readings_come_in_lsbs() -> None:
    """±4 g and ±500 °/s: an 11 g reading stops at 4 g on its axis, a 15.7 rad/s
    swing at 8.73 rad/s; every value is a whole number of the range's 16-bit steps."""
    cfg = QUIET.model_copy(update={"radius_m": 0.24, "accel_range_g": 4, "gyro_range_dps": 500})
    accel, gyro = _settled(_imu(cfg), 0.0, 15.7, 460.0, 0.0)
    assert np.max(np.abs(accel)) == pytest.approx(4.0, abs=1e-3)
    assert np.max(np.abs(gyro)) == pytest.approx(math.radians(500.0), abs=1e-3)
    lsb_a, lsb_g = 4.0 / 32768, math.radians(500.0) / 32768
    assert np.allclose(accel / lsb_a, np.round(accel / lsb_a), atol=1e-6)
    assert np.allclose(gyro / lsb_g, np.round(gyro / lsb_g), atol=1e-6)


def test_vibration_grows_with_thrust() -> None:
    """The propeller's shake: none with the motor off, its configured amplitude (in
    the readings' spread) at full thrust, a quarter of it at a quarter."""
    cfg = QUIET.model_copy(update={"vibration_g": 0.5, "dlpf_hz": 260.0})

    def spread(thrust: float) -> float:
        imu = _imu(cfg)
        xs = [imu.sample((0.0, 0.0, 1.0), 0.0, 0.0, 0.0, thrust)[0][0] for _ in range(2000)]
        return float(np.std(xs[500:]))

    off, full, quarter = spread(0.0), spread(1.0), spread(0.25)
    assert off < 1e-3 and 0.15 < full < 0.5 and quarter == pytest.approx(full / 4, rel=0.25)


def test_the_fusion_integrates_the_gyro_and_the_gate_keeps_a_swing_out() -> None:
    """Mahony from the true attitude: a rotation at a steady rate, integrated from
    the gyro alone, lands where the truth does; a wrong accelerometer inside the
    gate pulls "up" toward it, one 10 g reading outside it does nothing."""
    start = rot(np.array(AXIS), 0.3)
    f = Mahony(quat_of(rows_of(start)), 1.0, 0.0, 0.1)
    rate = 2.0 * np.array(AXIS)
    up_sensor = start.T @ [0.0, 0.0, 1.0]
    for k in range(500):  # 0.5 s at 2 rad/s about the axis, the accelerometer true
        body_up = (rot(np.array(AXIS), 0.3 + 2.0 * k * 1e-3)).T @ [0.0, 0.0, 1.0]
        f.update(tuple(start.T @ rate), tuple(body_up), 1e-3)
    truth = rot(np.array(AXIS), 1.3)
    assert np.allclose(np.array(matrix_of(f.q)), truth, atol=1e-4)
    f2 = Mahony(quat_of(rows_of(start)), 1.0, 0.0, 0.1)
    f2.update((0.0, 0.0, 0.0), tuple(10.0 * up_sensor + [3.0, 0.0, 0.0]), 1e-3)
    assert np.allclose(np.array(matrix_of(f2.q)), start, atol=1e-12) and f2.rejected == 1


def _hold_error_deg(radius_m: float, lever_arm: bool = False, **sim: object) -> float:
    """A virtual run of a hold at 90° then a step to 120°, device = "imu": the worst
    angle between the device's "up" (its matrix's third row) and the true one, in
    RUN, after the lift."""
    prof = [{"t_s": 0.0, "setpoint_deg": 90.0}, {"t_s": 4.0, "setpoint_deg": 120.0}]
    cfg = RigConfig.model_validate(
        {
            "control": {"profile": prof},
            "sim": {"device": "imu", "imu": {"radius_m": radius_m, "lever_arm": lever_arm}, **sim},
        }
    )
    rig = VirtualRig(cfg, 9.0)
    worst = 0.0
    dev = rig.device
    assert dev.imu is not None
    while not rig.runner.finished:
        rig.step()
        if rig.runner.state is State.RUN:
            truth = rot(dev.axis_world, dev.plant.s.theta) @ dev.mount
            cos = float(np.clip(np.dot(dev.imu.matrix()[2], truth[2]), -1.0, 1.0))
            worst = max(worst, math.degrees(math.acos(cos)))
    return worst


def test_the_device_makes_its_attitude_from_the_sensor_and_it_is_not_the_truth() -> None:
    """Flown by the daemon on the simulated clock, a device with its sensor 0.05 m
    out keeps its "up" within 1.5° of the truth through a hold and a step; 0.24 m
    out, beside the motor where the seed puts it, its own motion pulls it further off."""
    near, far = _hold_error_deg(0.05), _hold_error_deg(0.24)
    assert near < 1.5 and far > near


def test_a_device_that_knows_its_sensors_position_takes_the_beams_motion_out() -> None:
    """[sim.imu] lever_arm: the device takes α × r + ω × (ω × r) out of its
    accelerometer before the fusion. 0.24 m out, its "up" keeps within 0.45° of
    the truth through the same hold and step (1.25° without), as close as on the
    bearing's neighbour at 0.05 m (0.72° without, 0.45° with)."""
    far, compensated = _hold_error_deg(0.24), _hold_error_deg(0.24, lever_arm=True)
    assert compensated < 0.6 < far, (compensated, far)


def _fusion_lag_s(dlpf_hz: float) -> float:
    """The attitude of an IMU on the bearing with nothing but its low-pass, fed a
    sine swing tick by tick (1 kHz): its error fitted as lag·θ̇."""
    from rigd.sim.attitude import ImuAttitude

    cfg = QUIET.model_copy(update={"radius_m": 0.0, "dlpf_hz": dlpf_hz})
    axis = (1.0, 0.0, 0.0)
    att = ImuAttitude(cfg, axis, np.eye(3), np.eye(3), 0.001, np.random.default_rng(1))
    t = np.arange(3000) * 0.001
    theta, omega = 0.5 * np.sin(8.0 * t), 4.0 * np.cos(8.0 * t)
    seen = np.empty_like(t)
    for k in range(t.size):
        att.tick(IDENTITY, float(theta[k]), float(omega[k]), float(-32.0 * theta[k]), 0.0)
        w, x = att.fusion.q[0], att.fusion.q[1]
        seen[k] = 2.0 * math.atan2(x, w)
    lag, _ = np.linalg.lstsq(np.c_[-omega, np.ones_like(t)], seen - theta, rcond=None)[0]
    return float(lag)


def test_the_fusion_lags_the_beam_by_its_low_pass() -> None:
    """The DLPF's first-order lag, 1/(2π·f), is what separates the device's
    settings: at 20 Hz 1/(2π·20) − 1/(2π·260) = 7.35 ms more than at 260 Hz,
    within 10 % (7.0 ms). Each is about 1 ms less than 1/(2π·f) (a sample at the
    end of each 1 ms tick, the gyro integrated over the tick before it): 6.7 ms at
    20 Hz, where the MPU6050's datasheet, what [model] sensor_lag_s knows, says
    8.3 (docs/stands.md, "The sensor on the bearing")."""
    extra = _fusion_lag_s(20.0) - _fusion_lag_s(260.0)
    expected = 1.0 / (2.0 * math.pi * 20.0) - 1.0 / (2.0 * math.pi * 260.0)
    assert extra == pytest.approx(expected, rel=0.10), extra
