"""The population of stands (rigd/sim/population.py, docs/stands.md): draws that are
the same everywhere, inside their documented ranges, that `rigd sim --stand`
serves and rig.toml reads back, and that the daemon flies."""

from __future__ import annotations

import math
import subprocess
import sys
import tomllib

import numpy as np
import pytest

from rigd.config import RigConfig, validate
from rigd.core.sink import MemorySink
from rigd.sim import population
from rigd.sim.virtual import VirtualRig

SUITE_STANDS = (0, 1, 2)  # the suite's fixed draws; the benches draw many more


def test_a_draw_is_the_same_every_time_and_differs_between_seeds() -> None:
    a, b = population.draw(5), population.draw(5)
    assert a == b and population.draw(6).sim != a.sim


def test_the_draws_stay_inside_the_documented_ranges() -> None:
    """200 stands: the ranges of docs/stands.md, and the mixes in their proportions
    (a fifth linear propellers, half the sensors beside the motor, seven in ten
    devices soft-timed, half with a collector's pauses)."""
    stands = [population.draw(s) for s in range(200)]
    cfgs = [s.apply(RigConfig()) for s in stands]
    share = np.array([s.drawn["hover_share"] for s in stands])
    assert share.min() >= 0.08 and share.max() <= 0.45
    for cfg in cfgs:
        p, imu, t = cfg.sim.plant, cfg.sim.imu, cfg.sim.timing
        hover = p.mass_kg * p.g_m_s2 * p.l_m_m / (p.f_max_n * p.l_t_m)
        assert 0.079 <= hover <= 0.451 and 0.15 <= p.l_t_m <= 0.40
        assert 0.020 <= p.motor_tau_s <= 0.060 and abs(cfg.sim.clock_ppm) <= 300.0
        assert 0.02 <= imu.radius_m <= p.l_t_m + 0.02 and cfg.sim.device == "imu"
        assert t.transport == "usb" and cfg.sim.frame_rate_hz in (100, 200, 250, 500)
        assert p.thrust_k == 0.0 or 0.3 <= p.thrust_k <= 0.8
    linear = np.mean([c.sim.plant.thrust_k == 0.0 for c in cfgs])
    beside = np.mean([s.drawn["beside_motor"] for s in stands])
    soft = np.mean([s.drawn["soft_timed"] for s in stands])
    assert 0.12 < linear < 0.28 and 0.4 < beside < 0.6 and 0.6 < soft < 0.8


def test_rigd_sim_prints_a_stand_that_rig_toml_reads_back() -> None:
    """`rigd sim --stand random:7 --print-stand`: sections that validate as a
    rig.toml and give the same [sim] and frame type as the draw."""
    out = subprocess.run(
        [sys.executable, "-m", "rigd", "sim", "--stand", "random:7", "--print-stand"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    cfg = validate(tomllib.loads(out), "printed")
    drawn = population.draw(7).apply(RigConfig())
    assert cfg.sim == drawn.sim and cfg.serial.frame_type == drawn.serial.frame_type
    bad = subprocess.run(
        [sys.executable, "-m", "rigd", "sim", "--stand", "7"], capture_output=True, text=True
    )
    assert bad.returncode == 2 and "random:SEED" in bad.stderr


@pytest.mark.parametrize("seed", SUITE_STANDS)
def test_the_daemon_holds_each_suite_stand_judged_on_its_true_angle(seed: int) -> None:
    """The default run (lift, calibrate, hold 90°) on the simulated clock, the
    seed's gains and no model: no fault, and the beam's true angle (the simulator's,
    as a scope on the beam would see it) within 3° of 90° over the last 2 s."""
    cfg = population.draw(seed).apply(RigConfig())
    sink = MemorySink()
    rig = VirtualRig(cfg, 12.0, sink=sink)
    true_deg: list[float] = []
    while not rig.runner.finished:
        rig.step()
        if rig.runner.state.name == "RUN":
            true_deg.append(math.degrees(rig.device.plant.s.theta))
    assert not [e for e in sink.events if e.get("kind") == "state" and e.get("to") == "FAULT"]
    last = true_deg[-round(2.0 * cfg.loop.rate_hz) :]
    assert max(abs(d - 90.0) for d in last) < 3.0, (min(last), max(last))
