"""The safety state machine's transition table, walked entry by entry."""

from __future__ import annotations

import itertools

import pytest

from rigd.core.safety import TRANSITIONS, Event, Fault, FaultCode, State, step

ALL_PAIRS = list(itertools.product(State, Event))


@pytest.mark.parametrize(
    ("state", "event", "expected"), [(s, e, n) for (s, e), n in TRANSITIONS.items()]
)
def test_every_table_entry(state: State, event: Event, expected: State) -> None:
    """Each listed transition goes where the table says."""
    assert step(state, event) is expected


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
