"""A run split into files ([log] split_s, split_mib): each part a complete MCAP
that the reference implementation (@mcap/core, tests/ts) validates on its own,
named so that the parts sort after the first file, and read by every reader as
one run, equal to the same run unsplit."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest
from logkit import logged_run

from conftest import ROOT, mcap_core
from rigd.cli import main
from rigd.config import RigConfig
from rigd.recording.parts import Split, following_parts, part_of, part_path
from rigd.replay.mcapscan import McapScan

WALL0 = 1_765_500_000 * 10**9
DURATION_S = 12.0
PROFILE = [{"t_s": 0.0, "setpoint_deg": 90.0}, {"t_s": 7.0, "setpoint_deg": 60.0}]
TS = ROOT / "tests" / "ts"


def flown(path: Path, split: Split, process: bool = False) -> Path:
    """The same run of the daemon's runner against the simulated rig, logged whole
    or split, by the writer thread or by the daemon's writer process."""
    cfg = RigConfig.model_validate({"log": {"raw": True}, "control": {"profile": PROFILE}})
    return logged_run(path, cfg, DURATION_S, split=split, process=process)


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("split")
    (tmp / "whole").mkdir()
    (tmp / "split").mkdir()
    (tmp / "sized").mkdir()
    return {
        "whole": flown(tmp / "whole" / "rigd-run.mcap", Split()),
        "split": flown(tmp / "split" / "rigd-run.mcap", Split(s=4.0)),
        "sized": flown(tmp / "sized" / "rigd-run.mcap", Split(mib=0.1), process=True),
    }


def replay_json(capsys: pytest.CaptureFixture[str], log: Path) -> dict[str, Any]:
    assert main(["replay", "--json", str(log)]) == 0
    out: dict[str, Any] = json.loads(capsys.readouterr().out)
    return out


def test_the_parts_sort_and_each_says_which_it_is(runs: dict[str, Path]) -> None:
    first = runs["split"]
    names = sorted(p.name for p in first.parent.iterdir())
    assert names == ["rigd-run.mcap", "rigd-run_0001.mcap", "rigd-run_0002.mcap"], names
    for n, name in enumerate(names):
        scan = McapScan(first.parent / name, topics=())
        for _ in scan:
            pass
        rigd = scan.report.metadata["rigd"]
        assert (rigd["part"], rigd["first_file"]) == (str(n), "rigd-run.mcap")
        assert "config" in scan.report.metadata and scan.report.clean
        assert part_of(first.parent / name) == (first, n) and part_path(first, n).name == name
    # whole runs keep their metadata as before: nothing says "part"
    scan = McapScan(runs["whole"], topics=())
    for _ in scan:
        pass
    assert "part" not in scan.report.metadata["rigd"]


@pytest.fixture(scope="module")
def node_validator() -> Path:
    """@mcap/core, installed by .ci/run under tests/ts (npm ci)."""
    return mcap_core() / "validate_mcap.mjs"


def test_each_part_validates_on_its_own_in_mcap_core(
    runs: dict[str, Path], node_validator: Path, tmp_path: Path
) -> None:
    parts = sorted(runs["split"].parent.glob("*.mcap")) + sorted(
        runs["sized"].parent.glob("*.mcap")
    )
    assert len(parts) >= 5
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(parts[0].read_bytes()[:40_000])  # the check can fail: a cut file
    node = shutil.which("node")
    assert node
    r = subprocess.run(
        [node, str(node_validator), *map(str, parts), str(cut)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    results = [json.loads(line) for line in r.stdout.splitlines()]
    assert [x["ok"] for x in results] == [True] * len(parts) + [False], results
    assert r.returncode == 1
    assert all(
        x["metadata"] == ["rigd", "config", "rigd.summary"] and x["messages"] > 1000
        for x in results[:-1]
    )


def _without_files(d: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in d.items() if k != "file"}


@pytest.mark.parametrize("which", ["split", "sized"])
def test_replay_of_the_split_run_equals_replay_of_the_whole_run(
    capsys: pytest.CaptureFixture[str], runs: dict[str, Path], which: str
) -> None:
    whole = replay_json(capsys, runs["whole"])
    for given in (runs[which], runs[which].parent):  # the first file, or the directory
        split = replay_json(capsys, given)
        assert _without_files(split) == _without_files(whole)
        assert split["file"]["files"] >= 3 and split["file"]["clean"]
        # each part closes its last preview window: a window cut by a part boundary
        # is two records, one in each part
        extra = split["file"]["messages"] - whole["file"]["messages"]
        assert 0 <= extra <= split["file"]["files"] - 1
    assert main(["replay", str(runs[which])]) == 0
    assert f"{split['file']['files']} files" in capsys.readouterr().out


def test_verify_export_and_the_page_read_the_split_run_as_one(
    capsys: pytest.CaptureFixture[str], runs: dict[str, Path], tmp_path: Path
) -> None:
    assert main(["replay", "--verify", str(runs["split"])]) == 0
    out = capsys.readouterr().out
    cycles = int(DURATION_S * 200)
    assert out.startswith(f"reproduced {cycles} cycles exactly"), out
    for name in ("whole", "split"):
        assert main(["export", str(runs[name]), "--to", str(tmp_path / f"{name}.parquet")]) == 0
    capsys.readouterr()
    whole, split = (pq.read_table(tmp_path / f"{n}.parquet") for n in ("whole", "split"))
    assert split.num_rows == cycles and split.equals(whole)
    assert main(["replay", "--json", str(runs["split"]), "--html", str(tmp_path / "r.html")]) == 0
    capsys.readouterr()
    assert "FAULT" not in (tmp_path / "r.html").read_text()[:2000]
    assert f"{cycles} cycles" in (tmp_path / "r.html").read_text()  # the page's summary


def test_a_split_run_is_read_a_part_at_a_time_as_it_is_read_whole(runs: dict[str, Path]) -> None:
    """dataframes(): one frame per part, together the whole run's; and the page's
    series, decimated in one pass part after part, draw what the whole run's draw."""
    import numpy as np
    import pandas as pd

    from rigd.replay import dataframe, dataframes
    from rigd.replay.envelope import PageSeries
    from rigd.replay.summary import summarize_run

    parts = list(dataframes(runs["split"], columns=["t", "theta", "u"]))
    whole = dataframe(runs["whole"], columns=["t", "theta", "u"])
    assert len(parts) == 3 and all(len(df) > 500 for df in parts)
    assert list(whole.columns) == ["log_time", "t", "theta", "u"]
    assert pd.concat(parts, ignore_index=True).equals(whole)
    assert sum(len(e) for e in dataframes(runs["split"], "events")) == len(
        dataframe(runs["whole"], "events")
    )
    with pytest.raises(ValueError, match="no cycle column 'angle'"):
        dataframe(runs["whole"], columns=["angle"])
    drawn = {}
    for name in ("whole", "split"):
        series = PageSeries(raw_max=300, bins=40)  # 2400 cycles: decimated
        summarize_run(following_parts(runs[name]), tap=series)
        drawn[name] = series.result()
    (t, cols), (t_split, cols_split) = drawn["whole"], drawn["split"]
    assert 40 <= len(t) <= 80 and np.array_equal(t, t_split)
    assert all(np.array_equal(cols[n], cols_split[n], equal_nan=True) for n in cols)
    theta = np.degrees(whole["theta"].to_numpy())
    assert np.nanmax(cols["theta"]) == np.nanmax(theta)  # the highest cycle keeps its height


def test_a_directory_of_several_runs_is_refused_in_one_line(
    capsys: pytest.CaptureFixture[str], runs: dict[str, Path], tmp_path: Path
) -> None:
    for name in ("whole", "split"):
        shutil.copy(runs[name], tmp_path / f"rigd-{name}.mcap")
    assert main(["replay", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "2 runs in the directory" in err and len(err.strip().splitlines()) == 1


def _messages(part: Path) -> dict[str, list[dict[str, Any]]]:
    out: dict[str, list[dict[str, Any]]] = {}
    for topic, _, data in McapScan(part):
        out.setdefault(topic, []).append(json.loads(data))
    return out


def test_each_part_holds_whole_cycles_with_their_bytes_and_previews(runs: dict[str, Path]) -> None:
    """The runner hands a cycle's bytes over before its record: a part begins with
    a cycle's bytes, never with a record whose bytes are in the part before; and
    each part's preview windows count exactly that part's cycles."""
    first_cycle = 0
    parts = sorted(runs["split"].parent.glob("*.mcap"))
    for part in parts:
        msgs = _messages(part)
        n = len(msgs["/rigd/cycle"])
        used = {m["cycle"] for m in msgs["/rigd/rx"] + msgs["/rigd/tx"]}
        assert used and min(used) >= first_cycle and max(used) <= first_cycle + n - 1, part
        assert sum(p["cycles"] for p in msgs["/rigd/preview"]) == n, part
        first_cycle += n
    assert first_cycle == int(DURATION_S * 200)


def test_parts_are_found_by_their_metadata_not_by_name_alone(
    capsys: pytest.CaptureFixture[str], runs: dict[str, Path], tmp_path: Path
) -> None:
    whole = replay_json(capsys, runs["whole"])
    # an unsplit run beside a file that only looks like its part: not read
    (tmp_path / "lone").mkdir()
    lone = tmp_path / "lone" / "rigd-run.mcap"
    shutil.copy(runs["whole"], lone)
    shutil.copy(runs["split"].with_name("rigd-run_0001.mcap"), lone.with_name("rigd-run_0001.mcap"))
    assert replay_json(capsys, lone) == whole
    # a gap: the parts end where one is missing
    (tmp_path / "gap").mkdir()
    for name in ("rigd-run.mcap", "rigd-run_0002.mcap"):
        shutil.copy(runs["split"].with_name(name), tmp_path / "gap" / name)
    assert replay_json(capsys, tmp_path / "gap" / "rigd-run.mcap")["file"]["files"] == 1
    # the oldest part deleted (log rotation): the directory is read from what is left
    (tmp_path / "rotated").mkdir()
    for name in ("rigd-run_0001.mcap", "rigd-run_0002.mcap"):
        shutil.copy(runs["split"].with_name(name), tmp_path / "rotated" / name)
    rotated = replay_json(capsys, tmp_path / "rotated")
    assert rotated["file"]["files"] == 2 and rotated["loop"]["cycles"] < whole["loop"]["cycles"]


def test_a_cut_part_makes_the_run_cut(
    capsys: pytest.CaptureFixture[str], runs: dict[str, Path], tmp_path: Path
) -> None:
    for name in ("rigd-run.mcap", "rigd-run_0001.mcap", "rigd-run_0002.mcap"):
        shutil.copy(runs["split"].with_name(name), tmp_path / name)
    middle = tmp_path / "rigd-run_0001.mcap"
    middle.write_bytes(middle.read_bytes()[: middle.stat().st_size - 100])  # its footer gone
    d = replay_json(capsys, tmp_path / "rigd-run.mcap")
    assert not d["file"]["clean"] and d["file"]["end"].startswith("part 1: ")
