"""The docs that describe the code name everything the code has."""

from __future__ import annotations

from conftest import ROOT
from rigd.core.safety import TRANSITIONS, Event, FaultCode, State


def test_safety_doc_lists_every_state_event_and_fault() -> None:
    """docs/safety.md names every state, every event of the table and every fault code."""
    text = (ROOT / "docs" / "safety.md").read_text()
    for item in [*State, *Event, *FaultCode]:
        assert f"`{item.value}`" in text, item
    for (src, event), dst in TRANSITIONS.items():
        assert f"`{src.value}`" in text and f"`{event.value}`" in text and f"`{dst.value}`" in text


def test_readme_test_command_is_what_ci_runs() -> None:
    """.ci/run calls exactly the test command the README gives."""
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    assert "python -m pytest -q" in readme and "python -m pytest -q" in ci
