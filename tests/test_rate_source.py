"""The cycle flies on the device's gyro where its frames carry one (control.rate_source).

Judged on the simulated rig's true angle and rate, on the simulated clock: the fit's
and the gyro's estimates side by side, each in its own run of the same stand.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from rigd.config import RigConfig
from rigd.core.fusion import MAX_GAP_S, AngleFusion
from rigd.core.safety import FaultCode, RefusalCode, State
from rigd.core.sink import MemorySink
from rigd.recording.mcapfile import McapSink, run_metadata
from rigd.replay.verify import verify
from rigd.sim.device import SimDevice
from rigd.sim.faults import FaultPlan
from rigd.sim.virtual import run_virtual

WALL0 = 1_766_100_000 * 10**9
PERIOD_S = 0.005


def test_the_fusion_integrates_the_rate_between_frames() -> None:
    """A steady turn whose matrices agree: the fused angle is the integral (each
    frame's rate, the interval's, times the interval), and nothing for the
    matrices to correct."""
    f = AngleFusion(0.5)
    assert f.update(0, 0.1, 2.0) == 0.1  # the first frame: the matrices' angle
    for k in range(1, 101):
        theta = f.update(k * 5000, 0.1 + 2.0 * k * 0.005, 2.0)
    assert theta == pytest.approx(0.1 + 2.0 * 0.5, abs=1e-12)
    assert f.innovation_rad == pytest.approx(0.0, abs=1e-12)


def test_the_matrices_pull_a_biased_gyro_back_within_its_time_constant() -> None:
    """A gyro that reads 0.01 rad/s on a still beam: the fused angle settles at
    bias × τ off (a first-order loop's ramp error), not drifting away."""
    f = AngleFusion(0.5)
    for k in range(2000):  # 10 s at 200 Hz
        theta = f.update(k * 5000, 0.3, 0.01)
    assert theta - 0.3 == pytest.approx(0.01 * 0.5, rel=0.02)


def test_a_gap_or_a_wrapped_clock_is_not_integrated_across() -> None:
    f = AngleFusion(0.5)
    f.update(0, 0.0, 0.0)
    gap_us = round(MAX_GAP_S * 1e6) + 5000
    assert f.update(gap_us, 1.0, 50.0) == 1.0  # restarted from the matrices
    # the uint32 clock wraps: 5 ms, not −71 minutes
    f.update(2**32 - 2500, 1.0, 0.0)
    assert f.update(2500, 1.0, 2.0) == pytest.approx(1.0 + 2.0 * 0.005, abs=2e-4)


def _flight(source: str, frame_type: str = "orient8", seconds: float = 9.0, **sim: object):
    """The seed's default flight (climb to 90°, hold, land) with the rate in the
    frames: the cycle records, and the true angle and rate at each cycle."""
    cfg = RigConfig.model_validate(
        {
            "serial": {"frame_type": frame_type},
            "sim": {"send_rate": True, **sim},
            "control": {"rate_source": source},
        }
    )
    sink = MemorySink()
    truth: list[tuple[float, float, float]] = []
    run_virtual(
        cfg,
        seconds,
        None,
        sink,
        each_cycle=lambda d: truth.append((d.plant.s.theta, d.plant.s.omega, d.device_ns / 1e3)),
    )
    return sink, np.array(truth)


def _column(cycles: list[dict], key: str) -> np.ndarray:
    return np.array([np.nan if c.get(key) is None else c[key] for c in cycles])


def _lag_periods(t_us: np.ndarray, seen: np.ndarray, truth: np.ndarray) -> float:
    """The delay (in loop periods, to a tenth) that best lines ``seen``, each the
    estimate as of its frame's sample (``t_us``, the device's clock), up with the
    true rate (``truth``: rows of θ, ω, device µs): where the shifted truth's
    squared difference is least. The frame's own age when the cycle reads it
    (transport, the cycle's phase) is the same for either source, and not counted."""
    lags = np.arange(0.0, 4.01, 0.1)
    err = [
        np.mean((seen - np.interp(t_us - lag * PERIOD_S * 1e6, truth[:, 2], truth[:, 1])) ** 2)
        for lag in lags
    ]
    return float(lags[int(np.argmin(err))])


@pytest.fixture(scope="module")
def flights() -> dict[str, tuple[MemorySink, np.ndarray]]:
    return {source: _flight(source) for source in ("fit", "gyro")}


def test_at_rest_on_orient8_the_gyros_rate_and_fused_angle_are_quiet(
    flights: dict[str, tuple[MemorySink, np.ndarray]],
) -> None:
    """Holding 90° on ORIENT8 (its last 2 s): the rate the D term gets, less the
    beam's true rate, ≤ 0.01 rad/s rms with the gyro (the fit's is tens of times
    that); the fused angle less the true one ≤ 0.1° rms."""
    noise = {}
    for source, (sink, truth) in flights.items():
        run = [k for k, c in enumerate(sink.cycles) if c["state"] == "RUN"]
        hold = np.array(run[-400:])
        cycles = [sink.cycles[k] for k in hold]
        rate_err = _column(cycles, "omega") - truth[hold, 1]
        angle_err = _column(cycles, "theta") - truth[hold, 0]
        noise[source] = (float(np.std(rate_err)), math.degrees(float(np.std(angle_err))))
    assert noise["gyro"][0] <= 0.01, noise
    assert noise["fit"][0] >= 10 * noise["gyro"][0], noise
    assert noise["gyro"][1] <= 0.1, noise


def test_the_gyros_rate_lags_the_beam_by_less_than_a_period_in_the_climb(
    flights: dict[str, tuple[MemorySink, np.ndarray]],
) -> None:
    """Through the climb to 90° (the first second of RUN): the cycle's rate against
    the beam's true rate, from the sample of the frame it came with. The fit's is
    late by its window's 1.5 periods; the gyro's by half a frame (the mean over the
    interval before the sample, docs/protocol.md). Measured: 1.4 and 0.5."""
    lag = {}
    for source, (sink, truth) in flights.items():
        run = [sink.cycles[k] for k, c in enumerate(sink.cycles) if c["state"] == "RUN"][:200]
        lag[source] = _lag_periods(_column(run, "frame_us"), _column(run, "omega"), truth)
    assert lag["gyro"] <= 1.0, lag
    assert lag["fit"] >= lag["gyro"] + 0.5, lag


def test_a_gyro_run_logs_both_estimates() -> None:
    """With the gyro flown, each cycle also logs the matrix's own angle and the fit's
    rate; a device without a rate logs neither, and says once that it fits."""
    sink, _ = _flight("auto", seconds=6.0)
    flown = [c for c in sink.cycles if c["state"] == "RUN"]
    assert flown and all("theta_matrix" in c and "omega_fit" in c for c in flown)
    notices = [e["message"] for e in sink.events if e["kind"] == "notice"]
    assert notices == [
        "device sends its rate: the cycle flies on the gyro's, and the angle fused with it"
    ]
    sink, _ = _flight("auto", seconds=6.0, send_rate=False)
    assert not any("theta_matrix" in c for c in sink.cycles)
    notices = [e["message"] for e in sink.events if e["kind"] == "notice"]
    assert notices == ["device sends no rate: the cycle flies on the fit's"]


def test_rate_source_gyro_refuses_a_device_without_a_rate() -> None:
    cfg = RigConfig.model_validate({"control": {"rate_source": "gyro"}})
    sink = MemorySink()
    run_virtual(cfg, 3.0, None, sink)
    assert State.ARMING.value not in {c["state"] for c in sink.cycles}
    refusals = [e for e in sink.events if e["kind"] == "prearm" and e["code"]]
    assert refusals and refusals[0]["code"] == RefusalCode.NO_RATE


def test_a_run_that_flew_the_gyro_re_executes_exactly(tmp_path: Path) -> None:
    """The gyro's rate, the fused angle and both logged estimates replay to the digit."""
    cfg = RigConfig.model_validate(
        {"log": {"raw": True}, "sim": {"send_rate": True}, "serial": {"frame_type": "orient8"}}
    )
    path = tmp_path / "gyro.mcap"
    sink = McapSink(path, run_metadata(cfg, "virtual", WALL0, 6.0), WALL0, raw=True)
    run_virtual(cfg, 6.0, None, sink)
    result = verify(path)
    assert result.exact and result.cycles == 6 * 200, result.first_divergence


def test_the_device_changing_to_frames_without_a_rate_falls_back_to_the_fit() -> None:
    """A device that stops sending its rate mid-flight: the cycle flies on the fit's
    from that frame, says so once, and keeps flying (the fit is a working rate)."""
    cfg = RigConfig.model_validate({"sim": {"send_rate": True}})
    sink = MemorySink()
    dropped: list[int] = []
    cycles = [0]

    def drop_rate(dev: SimDevice) -> None:
        cycles[0] += 1
        if cycles[0] == 1000:  # 5 s in: holding 90°
            dev.cfg = dev.cfg.model_copy(update={"send_rate": False})
            dropped.append(cycles[0])

    runner, _ = run_virtual(cfg, 9.0, None, sink, each_cycle=drop_rate)
    notices = [e["message"] for e in sink.events if e["kind"] == "notice"]
    assert notices[-1] == "device stopped sending its rate: the cycle flies on the fit's"
    assert dropped and runner.cycle.snapshot.fault is None
    last = sink.cycles[-1]
    assert "theta_matrix" not in last


@pytest.mark.parametrize("scale", [-1.0, 0.5])
def test_a_gyro_of_the_wrong_sign_or_scale_faults_rate_mismatch(scale: float) -> None:
    """A device whose rate is of the wrong sign (or half its scale), flown anyway: the
    fused angle parts from the matrices' own, and past 5° the rig faults with both
    angles; the motor is off in the same cycle."""
    cfg = RigConfig.model_validate({"sim": {"send_rate": True}})
    sink = MemorySink()
    run_virtual(cfg, 8.0, FaultPlan(rate_scale=scale), sink)
    faults = [e for e in sink.events if e["kind"] == "fault"]
    assert [f["code"] for f in faults] == [FaultCode.RATE_MISMATCH], faults
    values = faults[0]["values"]
    assert abs(values["fused_deg"] - values["matrix_deg"]) > 5.0
    at = faults[0]["cycle"]
    assert sink.cycles[at]["u"] == 0.0 and not sink.cycles[at]["arm"]


@pytest.mark.parametrize("plan", [FaultPlan(freeze_at_s=5.0), FaultPlan(stick_at_s=5.0)])
def test_a_frozen_or_stuck_gyro_device_faults_frozen_and_keeps_its_rate(plan: FaultPlan) -> None:
    """A sensor that freezes (or sticks) repeats its whole reading, the gyro's rate
    too: the frames keep their rate (no fallback to the fit, no notice of it), and
    the rig faults `frozen_sensor` as a device without a rate does."""
    cfg = RigConfig.model_validate({"sim": {"send_rate": True}})
    sink = MemorySink()
    run_virtual(cfg, 12.0, plan, sink)
    assert [e["code"] for e in sink.events if e["kind"] == "fault"] == [FaultCode.FROZEN]
    notices = [e["message"] for e in sink.events if e["kind"] == "notice"]
    assert not any("stopped" in m for m in notices), notices
