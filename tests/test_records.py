"""The log's records are what their types say, and the MCAP file's schemas say it too.

The schemas are generated from the types (rigd/core/records.py); these tests
hold the records a run writes against both, with an independent validator
(jsonschema) reading the schemas out of the written file as a viewer would.
"""

from __future__ import annotations

import json
import typing
from pathlib import Path
from typing import Any

import jsonschema
import orjson
import pytest
from mcap.reader import make_reader
from pydantic import TypeAdapter

from rigd.config import RigConfig
from rigd.core.inputs import RunInputs
from rigd.core.records import EVENT_KINDS, CycleRecord, StatsRecord
from rigd.core.requests import REQUEST_MODELS, LandRequest, SetpointRequest, StatusRequest
from rigd.core.runner import Runner
from rigd.core.sink import MemorySink
from rigd.recording.mcapfile import McapFile, McapSink, run_metadata
from rigd.recording.schemas import channels
from rigd.runtime.timing import LoopTiming
from rigd.service.ctl_requests import apply
from rigd.sim.faults import FaultPlan
from rigd.sim.virtual import run_virtual

WALL0 = 1_700_000_000_000_000_000
# A run that goes through every state a flight has, a setpoint profile, a tip-over
# fault and its end, with the raw bytes: the kinds a simulated run can write.
CFG = RigConfig.model_validate(
    {"log": {"raw": True}, "control": {"profile": [{"t_s": 2.0, "setpoint_deg": 60.0}]}}
)
TIP = FaultPlan(tip_at_s=6.0)


def _kind_of(td: Any) -> str:
    (kind,) = typing.get_args(typing.get_type_hints(td)["kind"])
    return str(kind)


KEYS = {_kind_of(td): set(typing.get_type_hints(td)) for td in EVENT_KINDS}
KEYS["input"] |= set(RunInputs._fields)  # the header, then the inputs
CTL_HEADER = set(KEYS["ctl"])
KEYS["ctl"] |= {name for model in REQUEST_MODELS for name in model.model_fields}


@pytest.fixture(scope="module")
def logged(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("records") / "run.mcap"
    meta = run_metadata(CFG, "virtual", WALL0, None)
    sink = McapSink(path, meta, WALL0, raw=True, block_when_full=True)
    run_virtual(CFG, 12.0, TIP, sink)
    return path


def test_a_run_s_log_validates_against_the_schemas_it_carries(logged: Path) -> None:
    seen: dict[str, int] = {}
    kinds: set[str] = set()
    validators: dict[int, jsonschema.Draft202012Validator] = {}
    with logged.open("rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            assert schema is not None and schema.encoding == "jsonschema"
            if schema.id not in validators:
                doc = json.loads(schema.data)
                jsonschema.Draft202012Validator.check_schema(doc)
                validators[schema.id] = jsonschema.Draft202012Validator(doc)
            msg = orjson.loads(message.data)
            validators[schema.id].validate(msg)
            seen[channel.topic] = seen.get(channel.topic, 0) + 1
            if channel.topic == "/rigd/event":
                kinds.add(msg["kind"])
    assert set(seen) == {
        "/rigd/cycle",
        "/rigd/preview",
        "/rigd/event",
        "/rigd/stats",
        "/rigd/rx",
        "/rigd/tx",
    }
    assert {"state", "fault", "setpoint", "input", "end"} <= kinds, kinds


def test_each_record_has_exactly_the_fields_of_its_type() -> None:
    sink = MemorySink()
    run_virtual(CFG, 12.0, TIP, sink)
    # omega_ref is the trajectory mode's, theta_matrix and omega_fit a gyro's,
    # log_dropped the MCAP sinks' own (pydantic reads NotRequired; under PEP 563
    # the class's own __required_keys__ cannot)
    cycle_keys = set(TypeAdapter(CycleRecord).json_schema()["required"])
    gyro_keys = {"theta_matrix", "omega_fit"}
    assert set(typing.get_type_hints(CycleRecord)) - cycle_keys == {"omega_ref", *gyro_keys}
    assert all(set(c) == cycle_keys for c in sink.cycles)
    required = set(TypeAdapter(StatsRecord).json_schema()["required"])
    assert all(set(s) == required for s in sink.stats_records)
    for event in sink.events:
        assert set(event) == KEYS[event["kind"]], event


def test_a_gyro_runs_cycles_carry_both_estimates_and_validate() -> None:
    """Flying on the device's gyro, each calibrated cycle adds the matrix's angle and
    the fit's rate, and the record still meets the channel's schema."""
    cfg = RigConfig.model_validate({"sim": {"send_rate": True}})
    sink = MemorySink()
    run_virtual(cfg, 6.0, None, sink)
    cycle_keys = set(TypeAdapter(CycleRecord).json_schema()["required"])
    flown = [c for c in sink.cycles if c["state"] == "RUN"]
    assert flown and all(set(c) == cycle_keys | {"theta_matrix", "omega_fit"} for c in flown)
    schema = channels()["/rigd/cycle"]
    jsonschema.validate(orjson.loads(McapFile.encode("/rigd/cycle", flown[-1])), schema)


def test_a_record_with_a_field_its_type_lacks_fails_the_schema() -> None:
    """The check above can fail: an untyped field is refused, not carried along."""
    sink = MemorySink()
    run_virtual(CFG, 1.0, None, sink)
    record = orjson.loads(McapFile.encode("/rigd/cycle", sink.cycles[-1])) | {"spin_rpm": 1200.0}
    with pytest.raises(jsonschema.ValidationError, match="spin_rpm"):
        jsonschema.validate(record, channels()["/rigd/cycle"])
    event = {"t": 0.0, "kind": "notice", "cycle": 0, "message": "x", "colour": "red"}
    with pytest.raises(jsonschema.ValidationError, match="colour"):
        jsonschema.validate(event, channels()["/rigd/event"])


def test_the_events_only_the_daemon_writes_validate_too() -> None:
    """ctl requests and the loop's timing summary, from their own code."""
    sink = MemorySink()
    runner = Runner(CFG, sink)
    runner.tick(0, 0, [], link_up=True)
    for request in (SetpointRequest(cmd="setpoint", deg=45.0), LandRequest(cmd="land")):
        apply(runner, request, runner.period_ns)
    apply(runner, StatusRequest(cmd="status"), runner.period_ns)  # logs nothing
    ctl = [e for e in sink.events if e["kind"] == "ctl"]
    assert [e["cmd"] for e in ctl] == ["setpoint", "land"]  # type: ignore[typeddict-item]
    timing = LoopTiming()
    timing(0, 10_000, 40_000, 60_000, 5_000)
    events = [*ctl, {"t": 1.0, "kind": "timing", **timing.summary()}]
    schema = channels()["/rigd/event"]
    for event in events:
        jsonschema.validate(orjson.loads(McapFile.encode("/rigd/event", event)), schema)
    assert set(events[-1]) == KEYS["timing"]
    assert all(CTL_HEADER <= set(e) <= KEYS["ctl"] for e in ctl)
