"""Experiments run under the ordinary safety machine, and replay re-executes them."""

from __future__ import annotations

import math
from pathlib import Path

from rigd.config import RigConfig
from rigd.experiments import FreeSwing, StepFromRest
from rigd.mcaplog import McapSink, run_metadata
from rigd.protocol import PC_TO_MCU, Command, Decoder
from rigd.replay.verify import verify
from rigd.sim.virtual import run_virtual
from rigd.sink import MemorySink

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
    assert runner.state.value == "DONE" and runner.cycle.fault is None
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
    assert runner.state.value == "DONE" and runner.cycle.fault is None
    result = verify(path)
    assert result.exact, result.first_divergence
