"""The run's inputs that are not bytes have one definition, and the log carries all of it.

Replay can only re-execute what was logged. A cycle input that is neither bytes,
time nor a field of :class:`RunInputs` would be lost; a field of it that the
log's encoding changed would replay as something else. Either fails here.
"""

from __future__ import annotations

import types
import typing
from typing import Any

import orjson
from hypothesis import given
from hypothesis import strategies as st

from rigd.config import RigConfig
from rigd.core.inputs import STOP_KILL, STOP_NONE, CycleInput, RunInputs
from rigd.core.runner import Runner
from rigd.core.sink import MemorySink
from rigd.recording.mcapfile import McapFile


def _strategy(hint: Any) -> st.SearchStrategy[Any]:
    """Values for one field, from its type. A new type needs a line here: on
    purpose, since it also needs a look at how JSON carries it."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        return st.one_of(*(_strategy(h) for h in typing.get_args(hint)))
    by_type: dict[Any, st.SearchStrategy[Any]] = {
        type(None): st.none(),
        bool: st.booleans(),
        int: st.integers(STOP_NONE, STOP_KILL),
        float: st.floats(allow_nan=False, allow_infinity=False),
        str: st.text(),
    }
    assert hint in by_type, f"RunInputs has a field of type {hint}: give it a strategy"
    return by_type[hint]


_HINTS = typing.get_type_hints(RunInputs)
ANY_INPUTS = st.fixed_dictionaries({name: _strategy(_HINTS[name]) for name in RunInputs._fields})


def test_a_cycle_input_is_its_time_its_bytes_and_the_run_inputs() -> None:
    """Replay rebuilds the time, lateness and bytes from their own channels and
    everything else from the ``input`` events: a fifth field would be neither."""
    assert list(CycleInput._fields) == ["t_ns", "late_ns", "rx", "run"]


@given(ANY_INPUTS)
def test_every_run_input_comes_back_from_the_logged_event(values: dict[str, Any]) -> None:
    inputs = RunInputs(**values)
    event = {"t": 1.0, "kind": "input", "cycle": 7} | inputs.event_fields()
    logged = orjson.loads(McapFile.encode("/rigd/event", event))
    assert RunInputs.from_event(logged) == inputs


def test_an_older_log_without_a_field_replays_its_default() -> None:
    full = RunInputs(stop=STOP_KILL, rest=True).event_fields()
    del full["rest"]
    assert RunInputs.from_event(full) == RunInputs(stop=STOP_KILL)


def test_the_runner_logs_its_inputs_whole_when_they_change() -> None:
    """The Runner's own ``input`` events carry every field by name, and only
    when something changed: the latch at start, the link going down."""
    sink = MemorySink()
    runner = Runner(RigConfig(), sink, locked="an earlier run ended in FAULT")
    period = runner.period_ns
    for k in range(3):
        runner.tick(k * period, 0, [], link_up=True)
    runner.tick(3 * period, 0, [], link_up=False, link_error="gone")
    logged = [e for e in sink.events if e["kind"] == "input"]
    assert [e["cycle"] for e in logged] == [0, 3]
    names = set(RunInputs._fields)
    assert all(set(e) == names | {"t", "kind", "cycle"} for e in logged)
    assert RunInputs.from_event(logged[0]) == RunInputs(locked="an earlier run ended in FAULT")
    assert RunInputs.from_event(logged[1]) == RunInputs(
        locked="an earlier run ended in FAULT", link_up=False, link_error="gone"
    )
