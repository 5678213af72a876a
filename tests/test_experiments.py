"""Experiments run under the ordinary safety machine, and replay re-executes them."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from conftest import ROOT
from rigd.config import RigConfig, load
from rigd.core.experiments import FreeSwing, StepFromRest
from rigd.core.protocol import PC_TO_MCU, Command, Decoder
from rigd.core.sink import MemorySink
from rigd.recording.mcapfile import McapSink, run_metadata
from rigd.replay.verify import verify
from rigd.sim.device import SimDevice
from rigd.sim.virtual import run_virtual

WALL0 = 1_765_500_000 * 10**9


def test_free_swing_releases_once_and_never_rearms() -> None:
    """After the release every command has ARM clear and throttle 0; the run ends
    on its own once the swing is recorded."""
    cfg = RigConfig.model_validate({"control": {"setpoint_deg": 40.0}, "log": {"raw": True}})
    sink = MemorySink()
    runner, _ = run_virtual(cfg, None, None, sink, experiment=FreeSwing(40.0, 1.0, max_swing_s=5.0))
    (release,) = [e for e in sink.events if e.get("event") == "release"]
    dec = Decoder(PC_TO_MCU)
    cmds = [dec.feed(tx)[0] for _, tx, _ in sink.tx_frames]
    assert all(isinstance(c, Command) for c in cmds)
    after = cmds[release["cycle"] :]
    assert after and all(not c.arm and c.throttle == 0 for c in after)  # type: ignore[union-attr]
    assert runner.state.value == "DONE" and runner.cycle.snapshot.fault is None
    held = sink.cycles[release["cycle"] - 1]
    assert abs(math.degrees(held["theta"]) - 40.0) < 1.0


def test_step_from_rest_waits_for_rest_then_steps_and_lands(tmp_path: Path) -> None:
    """The step starts only once the beam is still near 0°, then the run lands and
    ends; its log, with the experiment's setpoints as inputs, re-executes exactly."""
    cfg = RigConfig.model_validate({"log": {"raw": True}})
    path = tmp_path / "step.mcap"
    sink = McapSink(path, run_metadata(cfg, "virtual", WALL0, None), WALL0, block_when_full=True)
    exp = StepFromRest(90.0, hold_s=3.0, max_wait_s=40.0)
    runner, _ = run_virtual(cfg, None, None, sink, experiment=exp)
    assert exp.stepped_at is not None
    assert runner.state.value == "DONE" and runner.cycle.snapshot.fault is None
    result = verify(path)
    assert result.exact, result.first_divergence


SECOND_BEAM = {"j_kgm2": 0.0072, "f_max_n": 8.0, "motor_tau_s": 0.045}  # slower, weaker motor


@pytest.mark.parametrize("beam", [{}, SECOND_BEAM], ids=["seed beam", "second beam"])
def test_step_from_rest_starts_from_true_rest(beam: dict[str, float]) -> None:
    """`rigd experiment step-from-rest` with ORIENT8 and the tuned gains, judged by
    the simulated beam's true state: the wait ends within 3 s of the beam coming to
    rest (its swing amplitude √(θ² + ω²/ω_n²) below 0.3° from then on), the step
    begins within 0.3° of rest, with the integrator cleared and the motor idle (but
    for the tail of a brake pulse)."""
    base = load(ROOT / "config" / "sim-tuned.toml").model_dump()
    base["sim"]["plant"].update(beam)
    cfg = RigConfig.model_validate(base)
    p = cfg.sim.plant
    wn2 = p.mass_kg * p.g_m_s2 * p.l_m_m / p.j_kgm2
    truth: list[tuple[float, float, float]] = []
    exp = StepFromRest(90.0, hold_s=1.0)

    def watch(device: SimDevice) -> None:
        s = device.plant.s
        amp = math.degrees(math.sqrt(s.theta**2 + s.omega**2 / wn2))
        truth.append((device.t_ns / 1e9, math.degrees(s.theta), amp))

    runner, _ = run_virtual(cfg, None, None, MemorySink(), experiment=exp, each_cycle=watch)
    assert exp.stepped_at is not None and exp.rest_at is not None
    before = [x for x in truth if x[0] <= exp.stepped_at]
    moving = [t for t, _, amp in before if amp >= 0.3]
    rest_since = moving[-1] if moving else before[0][0]
    theta_at_step = before[-1][1]
    assert exp.stepped_at - rest_since <= 3.0, (exp.rest_at, rest_since, exp.stepped_at)
    assert abs(theta_at_step) < 0.3, theta_at_step
    sink = runner.sink
    step = next(c for c in sink.cycles if c["t"] >= exp.stepped_at)  # type: ignore[attr-defined]
    assert step["i"] == 0.0 and step["u"] < 0.005  # idle, or the last of a brake pulse
    assert runner.state.value == "DONE" and runner.cycle.snapshot.fault is None


def test_step_from_rest_ends_its_wait_when_the_beam_never_settles_near_zero() -> None:
    """A beam that the control mode keeps swinging 3–5° about its 0° setpoint (the
    trajectory mode on stand 17's ideal twin) is never near 0° for half a second:
    the rest is asked at half of ``max_wait_s`` anyway and the step is made by all
    of it, so that a run without a duration ends (it flew on for ever)."""
    exp = StepFromRest(90.0, hold_s=1.0, max_wait_s=20.0)
    asked = stepped = None
    for k in range(200 * 30):  # 30 s at 200 Hz
        t = k / 200
        theta = math.radians(4.0 + math.sin(2 * math.pi * 1.3 * t))
        exp.observe({"t": t, "state": "RUN", "theta": theta, "setpoint": 0.0})  # type: ignore[typeddict-item]
        if asked is None and exp.rest:
            asked = t
        if exp.stepped_at is not None:
            stepped = exp.stepped_at
            break
    assert asked is not None and 10.0 <= asked <= 10.01
    assert stepped is not None and 20.0 <= stepped <= 20.01
