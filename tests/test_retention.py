"""Retention (`[log] keep_days`, `keep_gib`; rigd/recording/retention.py): a
service run that writes past its bound keeps the directory under it by
removing whole runs, oldest first, never its own; a removal cut by a crash
is never listed half-done and is finished by the next."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from logkit import WALL0, logged_run

from rigd.cli import main
from rigd.config import RigConfig
from rigd.recording.mcapfile import log_path
from rigd.recording.parts import Split, following_parts
from rigd.recording.retention import GIB, MARK, RunFiles, enforce, keep_of, plan, runs_in
from rigd.replay.stored import run_summary
from rigd.replay.tables import read_run

PROFILE = [{"t_s": 0.0, "setpoint_deg": 90.0}]


def _old_runs(log_dir: Path, n: int) -> list[list[Path]]:
    """``n`` runs a minute apart, the third split in parts: each run's files."""
    cfg = RigConfig.model_validate({"control": {"profile": PROFILE}})
    runs = []
    for k in range(n):
        wall0 = WALL0 + k * 60 * 10**9
        split = Split(mib=0.02) if k == 2 else Split()
        first = logged_run(log_path(log_dir, wall0 / 1e9), cfg, 6.0, split=split, wall0=wall0)
        runs.append(following_parts(first))
    return runs


def _bytes(log_dir: Path) -> int:
    return sum(p.stat().st_size for p in log_dir.iterdir())


@pytest.mark.parametrize("process", [False, True], ids=["thread", "writer process"])
def test_a_service_run_past_keep_gib_removes_whole_runs_oldest_first(
    tmp_path: Path, process: bool
) -> None:
    """The daemon's writer process (the bounds through its header) and the thread."""
    log_dir = tmp_path / "logs"
    old = _old_runs(log_dir, 6)
    before = _bytes(log_dir)
    assert len(old[2]) >= 3  # a split run: its parts go together
    # The service run: split by size; the bound holds it and about half the old runs.
    bound_bytes = before * 0.55
    cfg = RigConfig.model_validate(
        {
            "control": {"profile": PROFILE},
            "log": {"split_mib": 0.02, "chunk_kib": 16, "keep_gib": bound_bytes / GIB},
        }
    )
    wall0 = WALL0 + 3600 * 10**9
    mine = log_path(log_dir, wall0 / 1e9)
    keep = keep_of(cfg.log)
    logged_run(mine, cfg, 7.0, split=Split(mib=0.02), process=process, wall0=wall0, keep=keep)
    after = _bytes(log_dir)
    assert after <= bound_bytes, (after, bound_bytes)
    gone = [all(not p.exists() for p in run) for run in old]
    kept = [all(p.exists() for p in run) for run in old]
    assert all(g or k for g, k in zip(gone, kept, strict=True))  # whole runs, nothing half
    n_gone = sum(gone)
    assert 1 <= n_gone < 6 and gone == [True] * n_gone + [False] * (6 - n_gone)  # oldest first
    parts = following_parts(mine)
    assert len(parts) >= 4 and all(p.exists() for p in parts)  # never the current run
    assert sum(p.stat().st_size for p in parts) < 0.7 * bound_bytes  # it did not need to
    summary = run_summary(mine)
    assert summary is not None and summary["complete"] and not summary["cut"]
    # every removal is in the run's own log, with what it removed
    events = read_run(mine).events.to_pylist()
    removed = [f for e in events if e["kind"] == "retention" for f in json.loads(e["removed"])]
    assert sorted(removed) == sorted(
        p.name for run, g in zip(old, gone, strict=True) if g for p in run
    )


def test_runs_lists_only_whole_runs_and_the_next_removal_finishes_a_cut_one(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A crash inside a removal: the split run's first file already a marker, its
    later parts still there. `rigd runs` does not list them; the next part's
    retention removes them."""
    log_dir = tmp_path / "logs"
    old = _old_runs(log_dir, 4)
    split_run = old[2]
    split_run[0].rename(split_run[0].with_name(split_run[0].name + MARK))
    assert main(["runs", str(log_dir), "--json"]) == 0
    listed = [Path(json.loads(x)["path"]) for x in capsys.readouterr().out.splitlines()]
    assert sorted(listed) == sorted(run[0] for k, run in enumerate(old) if k != 2)
    removal = enforce(log_dir, old[3][0], 0.0, keep_of(RigConfig().log))
    assert not removal.removed and not any(p.exists() for p in split_run[1:])
    assert not list(log_dir.glob(f"*{MARK}"))


def test_keep_days_removes_what_began_too_long_ago() -> None:
    day = 86400.0
    runs = [
        RunFiles(Path(f"rigd-{k}.mcap"), k * day, [(Path(f"rigd-{k}.mcap"), 100)]) for k in range(5)
    ]
    removal = plan(
        runs, runs[-1].first, now_s=4.5 * day, keep_days=2.0, keep_gib=0.0, reserve_bytes=0
    )
    assert [r.first.name for r in removal.removed] == ["rigd-0.mcap", "rigd-1.mcap", "rigd-2.mcap"]
    assert removal.reason == "older than keep_days" and removal.left_bytes == 200
    # never the current run, however old
    removal = plan(
        runs, runs[0].first, now_s=100 * day, keep_days=1.0, keep_gib=0.0, reserve_bytes=0
    )
    assert runs[0] not in removal.removed and len(removal.removed) == 4


def test_the_current_run_alone_over_the_bound_is_said_not_removed() -> None:
    runs = [RunFiles(Path("rigd-a.mcap"), 0.0, [(Path("rigd-a.mcap"), 3 * GIB)])]
    removal = plan(runs, runs[0].first, 0.0, 0.0, keep_gib=1.0, reserve_bytes=0)
    assert not removal.removed and removal.still_over


def test_runs_in_groups_parts(tmp_path: Path) -> None:
    log_dir = tmp_path / "logs"
    old = _old_runs(log_dir, 3)
    found = runs_in(log_dir)
    assert [r.first for r in found] == [run[0] for run in old]
    assert [len(r.parts) for r in found] == [len(run) for run in old]
