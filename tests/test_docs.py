"""The docs that describe the code say what the code does."""

from __future__ import annotations

import re

from conftest import ROOT
from rigd.core.safety import Event, Fault, FaultCode, RefusalCode, State, step

SAFETY = (ROOT / "docs" / "safety.md").read_text()


def _states(cell: str) -> list[State]:
    """`A`, `B`; "any"; "any but `A`, `B`"."""
    named = [State(v) for v in re.findall(r"`([A-Z_]+)`", cell)]
    if cell.startswith("any but"):
        return [s for s in State if s not in named]
    return list(State) if cell == "any" else named


def _events(cell: str) -> list[Event]:
    """The backticked events before any explanation in parentheses."""
    head = cell.split("(", 1)[0]
    return [Event(v) for v in re.findall(r"`([a-z_]+)`", head)]


def documented_transitions() -> dict[tuple[State, Event], State]:
    """docs/safety.md's transition table, rows expanded ("any but …", "`stop`, `kill`")."""
    table = SAFETY.split("| from | event | to |", 1)[1].split("\n\n", 1)[0]
    rows = [line.strip("|").split("|") for line in table.strip().splitlines()[1:]]
    out: dict[tuple[State, Event], State] = {}
    for src, event, dst in ([c.strip() for c in row] for row in rows):
        if event == "any fault":
            continue  # the fault rows: checked below for every state and code
        (target,) = re.findall(r"`([A-Z_]+)`", dst)
        for s in _states(src):
            for e in _events(event):
                out[(s, e)] = State(target)
    return out


def test_the_documented_transition_table_is_the_machine_s() -> None:
    """Every row of docs/safety.md's table is what the state machine does, and the
    machine does nothing the table leaves out (an event it does not list for a
    state changes nothing)."""
    doc = documented_transitions()
    for (state, event), target in doc.items():
        assert step(state, event) is target, (state, event)
    for state in State:
        for event in Event:
            if (state, event) not in doc:
                assert step(state, event) is state, (state, event, "undocumented")


def test_every_fault_code_is_documented_and_latches() -> None:
    """docs/safety.md's fault table lists every code, and each one ends in FAULT
    from every state ("any | any fault | FAULT")."""
    codes = set(re.findall(r"^\| `([a-z_]+)` \|", SAFETY, re.M)) & {c.value for c in FaultCode}
    assert codes == {c.value for c in FaultCode}
    for state in State:
        for code in FaultCode:
            assert step(state, Fault(code, "x")) is State.FAULT


def test_readme_test_command_is_what_ci_runs() -> None:
    """.ci/run calls exactly the test command the README gives."""
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    assert "python -m pytest -q" in readme and "python -m pytest -q" in ci


def test_every_pre_arm_reason_is_documented() -> None:
    """docs/safety.md's pre-arm table lists every reason of its own a refusal has."""
    table = SAFETY.split("## Pre-arm checks", 1)[1]
    codes = set(re.findall(r"^\| `([a-z_]+)` \|", table, re.M))
    assert codes == {c.value for c in RefusalCode}
