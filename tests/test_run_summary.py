"""The run's summary in its own log file (rigd/recording/digest.py), read back in
a few seeks (rigd/replay/stored.py): what it says against what ``rigd replay``
computes from the whole log, on whole, split, faulted and cut runs."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import pytest
from logkit import logged_run

from rigd.config import RigConfig
from rigd.recording.parts import NO_SPLIT, Split, following_parts, part_path
from rigd.replay.report import to_dict
from rigd.replay.stored import file_summary, run_summary
from rigd.replay.summary import summarize_run
from rigd.sim.faults import FaultPlan

WALL0 = 1_765_500_000 * 10**9
PROFILE = [{"t_s": 0.0, "setpoint_deg": 90.0}, {"t_s": 7.0, "setpoint_deg": 60.0}]


def flown(
    path: Path,
    duration_s: float = 12.0,
    faults: FaultPlan | None = None,
    split: Split = NO_SPLIT,
    process: bool = False,
) -> Path:
    cfg = RigConfig.model_validate({"control": {"profile": PROFILE}})
    return logged_run(path, cfg, duration_s, faults, split, process, rig="alpha")


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("summary")
    for name in ("whole", "split", "tipped", "process"):
        (tmp / name).mkdir()
    return {
        "whole": flown(tmp / "whole" / "rigd-run.mcap"),
        "split": flown(tmp / "split" / "rigd-run.mcap", split=Split(s=4.0)),
        "tipped": flown(tmp / "tipped" / "rigd-run.mcap", 14.0, FaultPlan(tip_at_s=10.0)),
        "process": flown(tmp / "process" / "rigd-run.mcap", split=Split(s=5.0), process=True),
    }


@pytest.mark.parametrize("name", ["whole", "split", "tipped", "process"])
def test_the_stored_summary_says_what_replay_computes_from_the_whole_log(
    runs: dict[str, Path], name: str
) -> None:
    """Steps (every metric, exactly), faults, how it ended, cycles, duration and
    the frames: the stored summary's against replay's, run by run."""
    stored = run_summary(runs[name])
    assert stored is not None and not stored["cut"] and stored["complete"]
    replay = to_dict(summarize_run(following_parts(runs[name])))  # as `rigd replay` reads it
    assert stored["steps"] == replay["control"]["steps"] and len(stored["steps"]) >= 2
    assert [f["code"] for f in stored["faults"]] == [f["code"] for f in replay["faults"]]
    assert stored["faulted"] == bool(replay["faults"]) == (name == "tipped")
    assert stored["ended"] == replay["header"]["ended"]
    assert stored["cycles"] == replay["loop"]["cycles"]
    assert stored["duration_s"] == replay["header"]["duration_s"]
    assert stored["frames"]["valid"] == replay["frames"]["valid"]
    assert stored["loop"]["missed_deadlines"] == replay["loop"]["missed_deadlines"]
    assert stored["loop"]["lateness_p99_s"] == replay["loop"]["lateness_s"]["p99"]
    assert stored["rig"] == "alpha" and stored["mode"] == "pid"
    assert stored["gains"]["kp"] == RigConfig().control.kp
    assert len(stored["config_sha256"]) == 64


def test_each_part_carries_the_run_so_far(runs: dict[str, Path]) -> None:
    """A split run's parts each hold the summary of the run up to their end; the
    last is the whole run's, and names every part."""
    first = runs["split"]
    parts = [part_path(first, n) for n in range(4) if part_path(first, n).is_file()]
    assert len(parts) >= 3
    summaries = [file_summary(p) for p in parts]
    assert all(s is not None for s in summaries)
    cycles = [s["cycles"] for s in summaries if s is not None]
    assert cycles == sorted(cycles) and len(set(cycles)) == len(cycles)
    last = summaries[-1]
    assert last is not None and last["files"] == [p.name for p in parts] and last["complete"]
    assert not any(s["complete"] for s in summaries[:-1] if s is not None)


def test_a_run_cut_after_a_part_reads_as_that_part_and_cut(
    runs: dict[str, Path], tmp_path: Path
) -> None:
    """The last part cut short (a crash of the whole service): the summary is the
    part before's, and the run is marked cut."""
    src = runs["split"].parent
    dst = tmp_path / "cut"
    shutil.copytree(src, dst)
    parts = sorted(dst.glob("*.mcap"))
    last = parts[-1]
    last.write_bytes(last.read_bytes()[: last.stat().st_size // 2])
    assert file_summary(last) is None
    stored = run_summary(dst / "rigd-run.mcap")
    assert stored is not None and stored["cut"]
    assert stored == {**file_summary(parts[-2]), "cut": True, "parts_found": len(parts)}  # type: ignore[dict-item]


def test_a_run_cut_in_its_only_part_has_no_summary(runs: dict[str, Path], tmp_path: Path) -> None:
    cut = tmp_path / "rigd-cut.mcap"
    data = runs["whole"].read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    assert run_summary(cut) is None


def test_reading_the_summary_reads_no_chunk(
    runs: dict[str, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The footer, the summary offsets, the metadata index and the record: a few
    kilobytes of a file of hundreds."""
    reads: list[int] = []
    real_open = open

    class Counting:
        def __init__(self, f: Any) -> None:
            self.f = f

        def __enter__(self) -> Counting:
            return self

        def __exit__(self, *exc: object) -> None:
            self.f.close()

        def seek(self, *a: Any) -> int:
            return int(self.f.seek(*a))

        def read(self, n: int) -> bytes:
            data: bytes = self.f.read(n)
            reads.append(len(data))
            return data

    import rigd.replay.stored as stored

    path = runs["whole"]
    monkeypatch.setattr(stored, "open", lambda p, mode: Counting(real_open(p, mode)), raising=False)
    assert stored.file_summary(path) is not None
    # measured: 2.2 KB of a 160 KB file; the summary alone is most of it
    assert sum(reads) < 4096 < path.stat().st_size / 10, (sum(reads), path.stat().st_size)


def test_a_salvaged_run_gets_the_summary_of_what_it_holds(
    runs: dict[str, Path], tmp_path: Path
) -> None:
    """`rigd replay --salvage` of a run cut in its only part: the whole file it
    writes carries the summary of the cycles that survived, marked incomplete, and
    replay's steps of that file are the summary's."""
    from rigd.replay.salvage import salvage

    cut, whole = tmp_path / "rigd-cut.mcap", tmp_path / "rigd-whole.mcap"
    data = runs["tipped"].read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    salvage(cut, whole)
    stored = run_summary(whole)
    assert stored is not None and stored["cut"] and not stored["complete"]
    assert stored["ended"].startswith("log cut after t = ")
    replay = to_dict(summarize_run(whole))
    assert stored["steps"] == replay["control"]["steps"] and stored["steps"]
    assert stored["cycles"] == replay["loop"]["cycles"] > 0


def test_a_record_the_digest_cannot_read_is_counted_not_raised() -> None:
    """The summary must not cost the log: a cycle record without its fields (not
    one the runner writes) is counted in the summary, and the rest still adds up."""
    from rigd.recording.digest import RunDigest

    digest = RunDigest({})
    digest.add("/rigd/cycle", b'{"t": 0.0}')
    digest.add("/rigd/event", b'{"t": 0.1, "kind": "end", "fault": null, "stop_reason": "x"}')
    summary = digest.summary(["run.mcap"])
    assert summary["unreadable_records"] == 1 and summary["complete"]
    assert summary["ended"].startswith("clean stop (x)")
