"""The golden logs (tests/golden/, recorded by tests/golden/record.py against
`rigd sim` over a pty, raw bytes included, before issue 16's restructuring; the
trajectory mode's before issue 27's):
`rigd replay --verify` re-executes each from its bytes and logged inputs and must
reproduce every command, state and record exactly. This is what "behaviour
unchanged" means for a refactor."""

from __future__ import annotations

from pathlib import Path

import pytest

from rigd.cli import main

GOLDEN = Path(__file__).parent / "golden"
# what each run went through, so that a log cannot quietly stop covering it
RUNS = {
    "profile": "clean stop (end of the bounded run)",
    "tip_over": "FAULT axis_tilt",
    "corrupted_link": "CRC errors",
    "steered": "clean stop (ctl stop)",
    "trajectory": "clean stop (end of the bounded run)",  # the trajectory mode's reference
}


@pytest.mark.parametrize("name", sorted(RUNS))
def test_a_golden_log_re_executes_exactly(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    path = GOLDEN / f"{name}.mcap"
    assert main(["replay", str(path)]) == 0
    assert RUNS[name] in capsys.readouterr().out
    assert main(["replay", str(path), "--verify"]) == 0
    out = capsys.readouterr().out
    assert "exactly" in out and "cycles" in out, out[-2000:]
