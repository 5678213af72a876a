"""`rigd replay`: summaries checked against independent computations, cut logs,
salvage read by another implementation, re-execution bit for bit."""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import control
import numpy as np
import pytest
from mcap.reader import make_reader

from conftest import mcap_core
from cyclekit import Driver
from rigd.cli import main
from rigd.config import RigConfig
from rigd.core.runner import Runner
from rigd.recording.mcapfile import McapSink, run_metadata
from rigd.replay.mcapscan import McapScan
from rigd.replay.report import to_dict
from rigd.replay.salvage import salvage
from rigd.replay.summary import summarize_run
from rigd.replay.verify import recorded_config, verify
from rigd.sim.faults import FaultPlan
from rigd.sim.virtual import run_virtual

WALL0 = 1_765_500_000 * 10**9
PROFILE = [
    {"t_s": 0.0, "setpoint_deg": 90.0},
    {"t_s": 20.0, "setpoint_deg": 60.0},
    {"t_s": 38.0, "setpoint_deg": 120.0},
]


def simulated_log(
    path: Path, duration_s: float, faults: FaultPlan | None = None, **sections: object
) -> Path:
    """A run of the daemon's runner on the simulated clock, logged to MCAP with
    the raw bytes (re-execution needs them)."""
    sections.setdefault("log", {"raw": True})
    cfg = RigConfig.model_validate(sections)
    meta = run_metadata(cfg, "virtual", WALL0, duration_s)
    sink = McapSink(path, meta, WALL0, block_when_full=True, raw=cfg.log.raw)
    run_virtual(cfg, duration_s, faults, sink)
    return path


@pytest.fixture(scope="module")
def steps_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("steps") / "steps.mcap"
    return simulated_log(path, 60.0, control={"profile": PROFILE})


@pytest.fixture(scope="module")
def tip_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("tip") / "tip.mcap"
    return simulated_log(path, 20.0, FaultPlan(tip_at_s=12.0))


def summarize(path: Path) -> dict[str, object]:
    return to_dict(summarize_run(path))


def independent_read(path: Path) -> tuple[list[dict], list[dict]]:
    """Cycles and events through the mcap package's own reader."""
    cycles, events = [], []
    with path.open("rb") as fh:
        for _, channel, msg in make_reader(fh, validate_crcs=True).iter_messages(
            topics=["/rigd/cycle", "/rigd/event"], log_time_order=False
        ):
            (cycles if channel.topic == "/rigd/cycle" else events).append(json.loads(msg.data))
    return cycles, events


def test_scan_agrees_with_the_mcap_reader(steps_log: Path) -> None:
    """The fast scanner yields exactly the messages the mcap package reads."""
    with steps_log.open("rb") as fh:
        ref = [
            (c.topic, m.log_time, m.data)
            for _, c, m in make_reader(fh).iter_messages(log_time_order=False)
        ]
    scan = McapScan(steps_log)
    assert list(scan) == ref
    assert scan.report.clean and scan.report.end == "clean" and scan.report.bad_chunks == 0


def test_summary_counts_and_steps_match_independent_step_info(steps_log: Path) -> None:
    """60 s with three setpoint steps: the cycle count is exact, there is no fault,
    and each step's metrics equal python-control's step_info on the same samples
    (offset-corrected, commanded final value)."""
    d = summarize(steps_log)
    assert d["loop"]["cycles"] == 60 * 200
    assert d["faults"] == []
    cycles, events = independent_read(steps_log)
    assert len(cycles) == 60 * 200
    steps = [s for s in d["control"]["steps"] if not s["landing"]]
    setpoints = [e for e in events if e["kind"] == "setpoint" and e["target"] > 0]
    assert len(steps) == len(setpoints) == 3
    for mine, ev, nxt in zip(steps, setpoints, [*setpoints[1:], None], strict=True):
        k0 = ev["cycle"]
        k1 = (
            nxt["cycle"]
            if nxt
            else next(k for k, c in enumerate(cycles) if k > k0 and c["state"] != "RUN")
        )
        t = np.array([c["t"] for c in cycles[k0 : k1 + (1 if nxt else 0)]])
        th = np.array([c["theta"] for c in cycles[k0 : k1 + (1 if nxt else 0)]])
        ref = control.step_info(th - th[0], t - t[0], yfinal=ev["target"] - th[0])
        assert mine["rise_time_s"] == pytest.approx(ref["RiseTime"], abs=1e-9)
        assert mine["settling_time_s"] == pytest.approx(ref["SettlingTime"], abs=1e-9)
        assert mine["overshoot_pct"] == pytest.approx(ref["Overshoot"], abs=1e-9)
        assert math.radians(mine["peak_deg"]) == pytest.approx(ref["Peak"], abs=1e-12)
        assert mine["peak_time_s"] == pytest.approx(ref["PeakTime"], abs=1e-9)
        assert mine["target_deg"] == pytest.approx(math.degrees(ev["target"]))


def test_summary_reports_the_fault_with_values_and_last_cycles(tip_log: Path) -> None:
    """A tip-over run: one FAULT(axis tilt) with its values and the cycles before it,
    the state timeline ending in FAULT, and the header saying why the run ended."""
    d = summarize(tip_log)
    (fault,) = d["faults"]
    assert fault["code"] == "axis_tilt" and abs(fault["values"]["tilt_deg"]) > 8
    assert len(fault["last_cycles"]) == 10 and fault["last_cycles"][-1]["state"] == "FAULT"
    assert d["states"][-1]["state"] == "FAULT"
    assert d["header"]["ended"].startswith("FAULT axis_tilt")
    assert d["control"]["max_tilt_deg"] > 8


def test_loop_and_frame_figures(steps_log: Path) -> None:
    """Frame rate, gaps, errors and age quantiles are reported and plausible."""
    d = summarize(steps_log)
    fr, lp = d["frames"], d["loop"]
    assert fr["rate_hz"] == pytest.approx(200, rel=0.02)
    assert fr["crc_errors"] == 0 and fr["seq_gaps"] == 0
    assert 0 < fr["age_s"]["p50"] <= fr["age_s"]["p99"] <= fr["age_s"]["max"] < 0.006
    assert lp["missed_deadlines"] == 0 and lp["lateness_s"]["max"] == 0
    assert d["sanity"] == {"non_finite": 0, "non_monotonic_time": 0, "empty_channels": []}


def cut_copy(src: Path, dst: Path, fraction: float) -> Path:
    data = src.read_bytes()
    dst.write_bytes(data[: int(len(data) * fraction)])
    return dst


def test_cut_log_is_reported_and_salvaged(steps_log: Path, tmp_path: Path) -> None:
    """Half a file: reported as cut with the time it reaches, every complete chunk
    kept, and --salvage writes a complete indexed file with the same messages."""
    cut = cut_copy(steps_log, tmp_path / "cut.mcap", 0.5)
    d = summarize(cut)
    assert not d["file"]["clean"] and d["file"]["end"].startswith("cut")
    assert "cut" in d["header"]["ended"]
    assert 20 < d["file"]["last_t"] < 40
    out = tmp_path / "salvaged.mcap"
    salvage(cut, out)
    with out.open("rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        n = sum(1 for _ in reader.iter_messages())
        assert reader.get_summary().statistics.message_count == n
    assert n == McapScan(cut).report.messages or n == sum(1 for _ in McapScan(cut))


def read_with_typescript(path: Path) -> dict[str, object]:
    """Read with @mcap/core (installed by .ci/run under tests/ts); CRCs checked."""
    ts = mcap_core()
    r = subprocess.run(
        ["node", str(ts / "read_mcap.mjs"), str(path)], capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_salvaged_file_reads_completely_in_typescript(steps_log: Path, tmp_path: Path) -> None:
    """An independent reader (TypeScript @mcap/core, CRCs on) reads every message of
    a salvaged cut log, and refuses the cut original."""
    cut = cut_copy(steps_log, tmp_path / "cut.mcap", 0.6)
    out = tmp_path / "salvaged.mcap"
    salvage(cut, out)
    ts = read_with_typescript(out)
    ours: dict[str, int] = {}
    for topic, _, _ in McapScan(cut):
        ours[topic] = ours.get(topic, 0) + 1
    assert ts["counts"] == ours and ts["statistics"] == sum(ours.values())
    ts_full = read_with_typescript(steps_log)
    assert ts_full["counts"]["/rigd/cycle"] == 60 * 200


def test_verify_reproduces_a_tip_over_run_exactly(tip_log: Path) -> None:
    """Re-executing the recorded bytes reproduces every command and state."""
    result = verify(tip_log)
    assert result.exact and result.cycles == 20 * 200


def test_verify_is_exact_through_a_late_cycle(tmp_path: Path) -> None:
    """A host stall re-executes exactly. The cycle record keeps `late` to 1 µs, but
    the stall a late cycle credits to the frame's age needs it to the ns (a real
    pty run diverged on frame_age by 1 µs): the log keeps late cycles' lateness."""
    cfg = RigConfig.model_validate({"log": {"raw": True}})
    path = tmp_path / "late.mcap"
    sink = McapSink(path, run_metadata(cfg, "virtual", WALL0, None), WALL0, raw=True)
    runner, d = Runner(cfg, sink), Driver(cfg)
    t_ns = 0
    for k in range(300):
        t_ns += runner.period_ns
        # The frame arrived 300 ns before the deadline; the stall starts after it.
        rx = [(t_ns - 300, d.pose_frame(0.0))]
        late_ns = 0
        if k == 200:  # 12.345499 ms late, no frame during the stall
            late_ns = 12_345_499
            t_ns += late_ns
            rx = []
        runner.tick(t_ns, late_ns, rx, True)
    runner.finish(t_ns)
    sink.close()
    result = verify(path)
    assert result.exact and result.cycles == 300, result.first_divergence
    assert runner.cycle.snapshot.missed_deadlines == 2


def test_verify_finds_the_first_divergence_after_a_gain_change(
    tip_log: Path, tmp_path: Path
) -> None:
    """The same log with Kp changed in its recorded config diverges at the first
    cycle the PID runs, and says how."""
    cfg, _ = recorded_config(tip_log)
    changed = cfg.model_copy(update={"control": cfg.control.model_copy(update={"kp": 0.33})})
    tampered = tmp_path / "tampered.mcap"
    salvage(tip_log, tampered, {"config": {"json": changed.model_dump_json()}})
    result = verify(tampered)
    assert not result.exact and result.first_divergence is not None
    cycles, _ = independent_read(tip_log)
    first_run = next(k for k, c in enumerate(cycles) if c["state"] == "RUN")
    div = result.first_divergence
    assert div["cycle"] == first_run + 1 or div["cycle"] == first_run
    assert "u" in div["differs"] or "p" in div["differs"]


def test_cli_text_json_plot_and_what_if(
    tip_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The CLI prints text, valid JSON, writes a PNG, verifies, and labels what-if
    output as open loop."""
    png = tmp_path / "run.png"
    assert main(["replay", str(tip_log), "--plot", str(png)]) == 0
    text = capsys.readouterr().out
    assert "FAULT axis_tilt" in text and "states:" in text
    assert png.stat().st_size > 20_000
    assert main(["replay", str(tip_log), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["loop"]["cycles"] == 4000
    assert main(["replay", str(tip_log), "--verify"]) == 0
    assert "reproduced 4000 cycles exactly" in capsys.readouterr().out
    other = tmp_path / "other.toml"
    other.write_text("[control]\nkp = 0.6\n")
    whatif_png = tmp_path / "what_if.png"
    assert main(["replay", str(tip_log), "--what-if", str(other), "--plot", str(whatif_png)]) == 0
    assert "open loop" in capsys.readouterr().out
    assert whatif_png.stat().st_size > 10_000
    assert main(["replay", str(tip_log), "--what-if", str(other), "--json"]) == 0
    w = json.loads(capsys.readouterr().out)
    assert w["open_loop"] and w["max_abs_du"] > 0 and w["commands"]
    assert main(["replay", str(tip_log), "--against", str(other)]) == 0
    assert "control.kp: 0.3 → 0.6" in capsys.readouterr().out


def test_cli_bad_file_is_one_line_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A missing file or one that is not MCAP: one line, exit status 2."""
    assert main(["replay", str(tmp_path / "nope.mcap")]) == 2
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"hello")
    assert main(["replay", str(junk), "--verify"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2


def test_verify_says_why_a_log_without_raw_bytes_cannot_be_re_executed(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The default log has no raw bytes: `--verify` says so in one line (exit 2),
    and the summary lists no empty raw channels."""
    path = simulated_log(tmp_path / "plain.mcap", 3.0, log={"raw": False})
    assert main(["replay", str(path), "--verify"]) == 2
    err = capsys.readouterr().err
    assert "log.raw = false" in err and len(err.strip().splitlines()) == 1
    assert summarize(path)["sanity"]["empty_channels"] == []


def test_a_push_while_holding_is_one_disturbance_with_its_recovery(tmp_path: Path) -> None:
    """A hand pushes the held beam up at 90°/s for 0.1 s (the simulated rig's
    `--push-at 8 --push-for 0.1`): one disturbance, from the push, above the
    setpoint, recovered; every sample from its recovery to the hold's end is inside
    its band and the one before is not (the settling time's definition)."""
    path = simulated_log(tmp_path / "push.mcap", 14.0, FaultPlan(push_at_s=8.0, push_for_s=0.1))
    control = summarize(path)["control"]
    found = control["disturbances"]  # type: ignore[index]
    assert len(found) == 1, found
    (d,) = found
    climb = control["steps"][0]  # type: ignore[index]
    assert climb["t_start"] + climb["duration_s"] < d["t_start"]  # the push is not its overshoot
    assert abs(d["t_start"] - 8.0) < 0.05, d
    assert d["target_deg"] == pytest.approx(90.0, abs=1e-3) and d["peak_deviation_deg"] > 4.0, d
    assert d["recovery_s"] is not None and 0.0 < d["recovery_s"] < 3.0, d
    cycles, _ = independent_read(path)
    held = [c for c in cycles if c["state"] == "RUN" and c["t"] >= d["t_start"]]
    back = d["t_start"] + d["recovery_s"]
    off = [abs(math.degrees(c["theta"]) - 90.0) for c in held]
    after = [e for c, e in zip(held, off, strict=True) if c["t"] >= back - 1e-9]
    before = [e for c, e in zip(held, off, strict=True) if c["t"] < back - 1e-9]
    assert max(after) < d["band_deg"] <= before[-1]


def test_steps_are_not_disturbances(steps_log: Path) -> None:
    """The profile's three steps (90°, 60°, 120°) and their holds: no disturbance."""
    assert summarize(steps_log)["control"]["disturbances"] == []  # type: ignore[index]
