"""The safety state machine's properties, over every state, event and fault.

What each transition is, is docs/safety.md's table, checked against the machine
row by row in tests/test_docs.py."""

from __future__ import annotations

import itertools

import pytest

from rigd.core.safety import TRANSITIONS, Event, Fault, FaultCode, State, step

ALL_PAIRS = list(itertools.product(State, Event))


@pytest.mark.parametrize(("state", "event"), [p for p in ALL_PAIRS if p not in TRANSITIONS])
def test_pairs_not_in_the_table_change_nothing(state: State, event: Event) -> None:
    """An event with no entry for the current state is ignored."""
    assert step(state, event) is state


@pytest.mark.parametrize(("state", "code"), list(itertools.product(State, FaultCode)))
def test_every_fault_leads_to_fault_from_every_state(state: State, code: FaultCode) -> None:
    """A fault of any kind ends in FAULT, whatever the state."""
    assert step(state, Fault(code, "x")) is State.FAULT


@pytest.mark.parametrize("event", list(Event))
def test_fault_is_latched(event: Event) -> None:
    """No event leaves FAULT; only a restart does."""
    assert step(State.FAULT, event) is State.FAULT


def test_nothing_arms_without_going_through_arming() -> None:
    """Every way into an armed state after a disarmed one passes through ARMING."""
    for (src, _), dst in TRANSITIONS.items():
        if dst.armed and not src.armed:
            assert dst is State.ARMING, (src, dst)


def test_no_transition_leaves_done_or_fault() -> None:
    """DONE and FAULT are terminal: a finished or faulted run never re-arms."""
    assert not [k for k in TRANSITIONS if k[0] in (State.DONE, State.FAULT)]
