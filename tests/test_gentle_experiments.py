"""`rigd experiment` on a stand nobody has tuned for: once a free swing has given
the inertia, the staircase and the steps fly gentle gains made from [model]
(rigd/cli/experiment.py, `gentle`), not the config's, which were tuned on
another beam."""

from __future__ import annotations

import math
from typing import Any

import pytest

from rigd.cli.experiment import GENTLE_MIN_RAD_S, build_parser, flown, gentle, gentle_rad_s
from rigd.config import ModelConfig, RigConfig
from rigd.core.sink import MemorySink
from rigd.sim import population
from rigd.sim.virtual import VirtualRig

NEW_STAND = 0  # a real propeller (k = 0.64), a motor twice as weak as the seed's
QUIET_STAND = 14  # an IMU device on ORIENT8 whose bytes hold still for 2.7 s on a plateau


def _builders_model(cfg: RigConfig) -> dict[str, Any]:
    """[model] after a free swing, as a builder has it: the scale's mass, the tape's
    lengths, a datasheet's F_max 30 % low, and J, k_v, k_a (here the truth's)."""
    p = cfg.sim.plant
    return {
        "mass_kg": p.mass_kg,
        "l_m_m": p.l_m_m,
        "l_t_m": p.l_t_m,
        "f_max_n": round(0.7 * p.f_max_n, 3),
        "j_kgm2": p.j_kgm2,
        "k_v": p.k_v,
        "k_a": p.k_a,
    }


def _staircase(gains: str, seed: int = NEW_STAND, **safety: float) -> tuple[list[str], float]:
    """The default staircase of ``gains`` on a drawn stand: its faults, its true peak."""
    stand = population.draw(seed).apply(RigConfig())
    cfg = stand.model_validate(
        {
            **stand.model_dump(),
            "model": _builders_model(stand),
            "safety": {**stand.safety.model_dump(), **safety},
        }
    )
    cfg, _, duration = flown(build_parser().parse_args(["staircase", "--gains", gains]), cfg)
    sink = MemorySink()
    rig = VirtualRig(cfg, duration, sink=sink)
    peak = 0.0
    while not rig.runner.finished:
        rig.step()
        peak = max(peak, math.degrees(rig.device.plant.s.theta))
    return [e["code"] for e in sink.events if e.get("kind") == "fault"], peak


def test_the_gentle_gains_give_every_beam_the_same_loop() -> None:
    """kp, kd scale with J/(F_max·l_T) and the loop's ω is the beam's pendulum
    frequency √(m·g·l_m/J), never under 4 rad/s, critically damped; nothing without
    an inertia, nothing for a free swing or a check of tuned gains."""
    seed = ModelConfig.of_plant(RigConfig().sim.plant)
    j = seed.j_kgm2 or 0.0
    for inertia in (j / 4, j, 4 * j, 40 * j):
        m = seed.model_copy(update={"j_kgm2": inertia})
        per_torque = inertia / (m.f_max_n * m.l_t_m)
        omega0 = math.sqrt(m.mass_kg * m.g_m_s2 * m.l_m_m / inertia)
        omega = max(GENTLE_MIN_RAD_S, omega0)
        g = gentle("steps", m)
        assert gentle_rad_s(m) == pytest.approx(omega)
        assert math.sqrt(g["kp"] / per_torque) == pytest.approx(omega, rel=1e-3)
        assert g["kd"] / per_torque == pytest.approx(2 * omega, rel=1e-3)  # ζ = 1
    heavy = seed.model_copy(update={"j_kgm2": 40 * j})
    assert gentle_rad_s(heavy) == GENTLE_MIN_RAD_S  # the floor holds
    assert gentle("staircase", seed.model_copy(update={"j_kgm2": None})) == {}
    assert gentle("free-swing", seed) == gentle("step-from-rest", seed) == {}


def test_a_new_stands_staircase_flies_gently_where_the_configs_gains_fault() -> None:
    """On the drawn stand, its [model] as a builder has it after a free swing: the
    config's gains (the seed's) fly their staircase (to 150°) into the end stop,
    FAULT over_angle; the gentle ones fly theirs (to 90°) to the end, never more
    than 10° past a step."""
    faults, peak = _staircase("config")
    assert "over_angle" in faults, (faults, peak)
    faults, peak = _staircase("gentle")
    assert faults == [] and peak < 100.0, (faults, peak)


@pytest.mark.parametrize("du", [0.0, 0.05])
def test_a_quiet_device_on_a_plateau_is_not_a_frozen_sensor(du: float) -> None:
    """A quiet ORIENT8 device (one count is 0.45°) on a beam the gentle loop holds
    still sends the same bytes for seconds. While the throttle holds too, nothing
    says the sensor is stuck (tests/test_closed_loop.py has the stuck one), and the
    staircase flies to the end; the check that judged the bytes alone
    (frozen_content_du = 0) latched FAULT frozen_sensor on a plateau."""
    faults, _ = _staircase("gentle", QUIET_STAND, frozen_content_du=du)
    assert faults == (["frozen_sensor"] if du == 0.0 else []), faults
