"""`rigd runs`: the runs of several rigs in their log directories, listed from
the summaries their logs carry, filtered, and cut runs marked."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import duckdb
import pytest
from logkit import logged_run

from browser import chromium, load_page
from conftest import ROOT
from rigd.cli import main
from rigd.config import RigConfig
from rigd.recording.mcapfile import log_path
from rigd.recording.parts import NO_SPLIT, Split, following_parts
from rigd.replay.report import to_dict
from rigd.replay.summary import summarize_run
from rigd.sim.faults import FaultPlan

WALL0 = 1_765_500_000 * 10**9
PROFILE = [{"t_s": 0.0, "setpoint_deg": 90.0}, {"t_s": 5.0, "setpoint_deg": 60.0}]
RIGS = ("alpha", "beta", "gamma")


def _flight(log_dir: Path, rig: str, k: int, tipped: bool, split: Split = NO_SPLIT) -> Path:
    cfg = RigConfig.model_validate({"control": {"profile": PROFILE}, "log": {"rig": rig}})
    wall0 = WALL0 + k * 60 * 10**9
    faults = FaultPlan(tip_at_s=4.0) if tipped else None
    return logged_run(log_path(log_dir, wall0 / 1e9), cfg, 8.0, faults, split, wall0=wall0)


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    """Three rigs, three runs each, one of each rig's tipped into FAULT, the
    second split in parts; alpha's last cut short (the whole service killed),
    and beta's last part of a split run cut after its first part."""
    root = tmp_path_factory.mktemp("lab")
    made: dict[str, object] = {"root": root, "runs": {}}
    k = 0
    for rig in RIGS:
        d = root / rig
        for n in range(3):
            split = Split(s=3.0) if n == 1 else Split()
            path = _flight(d, rig, k, tipped=n == 2, split=split)
            made["runs"][path] = (rig, n == 2)  # type: ignore[index]
            k += 1
    cut = root / "alpha" / sorted(p.name for p in (root / "alpha").glob("*.mcap"))[-1]
    cut.write_bytes(cut.read_bytes()[: cut.stat().st_size // 2])
    made["cut"] = cut
    parts = sorted((root / "beta").glob("*_0*.mcap"))
    parts[-1].write_bytes(parts[-1].read_bytes()[:5000])
    made["cut_part"] = parts[-1]
    return made


def _listed(capsys: pytest.CaptureFixture[str], *args: str) -> list[dict[str, object]]:
    assert main(["runs", *args, "--json"]) == 0
    return [json.loads(line) for line in capsys.readouterr().out.splitlines()]


def test_every_run_once_newest_first_the_cut_ones_marked(
    lab: dict[str, object], capsys: pytest.CaptureFixture[str]
) -> None:
    root = lab["root"]
    assert isinstance(root, Path)
    rows = _listed(capsys, *(str(root / r) for r in RIGS))
    assert len(rows) == 9  # a split run once, by its first file
    starts = [r["start_s"] for r in rows]  # a run without a summary: its file name's
    assert starts == sorted(starts, reverse=True)
    cut = {Path(str(r["path"])).name for r in rows if r["cut"]}
    # alpha's last (no summary at all) and beta's split run (its last part cut)
    assert lab["cut"].name in cut and len(cut) == 2  # type: ignore[attr-defined]
    by_path = {Path(str(r["path"])): r for r in rows}
    for path, (rig, tipped) in lab["runs"].items():  # type: ignore[attr-defined]
        row = by_path[path]
        if path == lab["cut"]:
            assert "rig" not in row  # nothing to say but its name
            continue
        assert row["rig"] == rig
        if not row["cut"]:
            assert row["faulted"] == tipped
            replay = to_dict(summarize_run(following_parts(path)))
            assert row["steps"] == replay["control"]["steps"]


def test_faulted_runs_of_one_rig(
    lab: dict[str, object], capsys: pytest.CaptureFixture[str]
) -> None:
    root = lab["root"]
    assert isinstance(root, Path)
    rows = _listed(capsys, str(root / "alpha"), str(root / "beta"), "--faulted", "--rig", "beta")
    expected = [p for p, (rig, tipped) in lab["runs"].items() if rig == "beta" and tipped]  # type: ignore[attr-defined]
    assert [Path(str(r["path"])) for r in rows] == expected
    assert all(r["faults"][0]["code"] == "axis_tilt" for r in rows)  # type: ignore[index]


def test_the_lines_and_the_salvage_of_a_cut_run(
    lab: dict[str, object], capsys: pytest.CaptureFixture[str]
) -> None:
    root = lab["root"]
    assert isinstance(root, Path)
    assert main(["runs", str(root / "alpha")]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 3
    assert "CUT, no summary" in lines[0] and lab["cut"].name in lines[0]  # type: ignore[attr-defined]
    assert all("alpha" in x and " ok " in x and "settles 1." in x for x in lines[1:])
    assert main(["runs", str(root / "gamma")]) == 0
    newest = capsys.readouterr().out.splitlines()[0]
    assert "gamma" in newest and "FAULT axis_tilt" in newest and "CUT" not in newest
    rows = _listed(capsys, str(root / "alpha"), "--salvage")
    salvaged = rows[0]
    assert salvaged["cut"] and salvaged["read_whole"] and salvaged["rig"] == "alpha"
    assert salvaged["cycles"] > 0 and salvaged["steps"]


def test_since_and_a_missing_directory(
    lab: dict[str, object], capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    root = lab["root"]
    assert isinstance(root, Path)
    since = "2025-12-12T00:47"  # WALL0 + 7 min: runs 7 and 8 (gamma's last two)
    rows = _listed(capsys, *(str(root / r) for r in RIGS), "--since", since)
    assert [r["rig"] for r in rows] == ["gamma", "gamma"]
    assert main(["runs", str(tmp_path / "nowhere")]) == 2
    assert "no such directory" in capsys.readouterr().err
    assert main(["runs", str(root), "--since", "last tuesday"]) == 2


def _replayed(path: Path) -> dict[str, Any]:
    """`rigd replay --json` of the run, as it reads a split run: all its parts."""
    return to_dict(summarize_run(following_parts(path)))


def test_the_dataset_exported_twice_holds_each_run_once_as_replay_reads_it(
    lab: dict[str, object], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The lab into a Parquet dataset twice; DuckDB reads it in place: nine runs,
    the faults per rig, every step's settling and every run's cycles as `rigd
    replay` says them run by run (the cut run's too, read up to its cut)."""
    root = lab["root"]
    assert isinstance(root, Path)
    dirs = [str(root / r) for r in RIGS]
    ds = tmp_path / "lab"
    for _ in range(2):
        assert main(["export", "--dataset", str(ds), *dirs]) == 0
    assert "9 runs" in capsys.readouterr().out
    db = duckdb.connect()
    for table in ("runs", "steps", "cycles"):
        db.execute(
            f"CREATE VIEW {table} AS SELECT * FROM read_parquet("
            f"'{ds}/{table}/*/*/*.parquet', hive_partitioning = true)"
        )
    assert db.execute("SELECT count(*), count(DISTINCT run_id) FROM runs").fetchone() == (9, 9)
    replayed = {p: _replayed(p) for p in lab["runs"]}  # type: ignore[attr-defined]
    faults = dict.fromkeys(RIGS, 0)
    for path, (rig, _) in lab["runs"].items():  # type: ignore[attr-defined]
        faults[rig] += len(replayed[path]["faults"])
    sql = "SELECT rig, count(f) FROM runs LEFT JOIN unnest(faults) AS u(f) ON true GROUP BY rig"
    by_rig = dict(db.execute(sql).fetchall())
    assert by_rig == faults == {"alpha": 1, "beta": 1, "gamma": 1}  # alpha's cut log holds it
    steps = db.execute(
        "SELECT run_id, step, settling_time_s, overshoot_pct FROM steps ORDER BY run_id, step"
    ).fetchall()
    expected = [
        (p.stem, k, st["settling_time_s"], st["overshoot_pct"])
        for p in sorted(replayed, key=lambda p: p.stem)
        for k, st in enumerate(replayed[p]["control"]["steps"])
    ]
    assert steps == expected and len(steps) >= 18
    cycles = dict(db.execute("SELECT run_id, count(*) FROM cycles GROUP BY run_id").fetchall())
    assert cycles == {p.stem: replayed[p]["loop"]["cycles"] for p in replayed}
    cut = db.execute("SELECT run_id FROM runs WHERE cut ORDER BY run_id").fetchall()
    assert {c for (c,) in cut} >= {lab["cut"].stem}  # type: ignore[attr-defined]


def test_the_index_page_draws_every_plot_and_links_each_runs_page(
    lab: dict[str, object], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`rigd runs --html`: the page opens in headless Chromium with no console
    error and nothing fetched from outside, its three trend plots drawn; every
    link is its run's own page (its file name in it), and one, opened, draws its
    four plots too (the cut run's, read up to its cut). A second index makes no
    page again."""
    assert chromium(), "chromium is needed (.ci/run installs it: apt-get install chromium)"
    root = lab["root"]
    assert isinstance(root, Path)
    index = tmp_path / "index.html"
    dirs = [str(root / r) for r in RIGS]
    assert main(["runs", *dirs, "--html", str(index)]) == 0
    assert "9 run pages made" in capsys.readouterr().out
    load = load_page(index)
    assert load.errors == [] and load.outside_requests == [], (load.errors, load.outside_requests)
    assert load.probe["plots"] == 3 and load.probe["drawn"] == 3, load.probe
    links = re.findall(r"href='([^']+\.html)'", index.read_text())
    runs = sorted(p.name for p in lab["runs"])  # type: ignore[attr-defined]
    assert sorted(Path(x).stem + ".mcap" for x in links) == runs
    for link in links:
        assert Path(link).stem in (index.parent / link).read_text()
    cut = next(x for x in links if Path(x).stem == lab["cut"].stem)  # type: ignore[attr-defined]
    page = load_page(index.parent / cut)  # the cut run's: read up to its cut
    assert page.errors == [] and page.probe["drawn"] == page.probe["plots"] == 4, page.probe
    assert main(["runs", *dirs, "--html", str(index)]) == 0
    assert "0 run pages made" in capsys.readouterr().out


def test_a_log_killed_before_its_first_flush_is_listed_and_skipped_by_the_rest(
    lab: dict[str, object], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The whole service killed in its first second: a file with no MCAP in it.
    `rigd runs` lists it, cut with no summary (`--salvage` finds nothing in it
    either); the dataset and the index page take the other runs and say so."""
    root = lab["root"]
    assert isinstance(root, Path)
    d = tmp_path / "delta"
    d.mkdir()
    good = next(p for p in lab["runs"] if p.parent.name == "gamma")  # type: ignore[attr-defined]
    (d / good.name).write_bytes(good.read_bytes())
    empty = log_path(d, WALL0 / 1e9 + 86400)
    empty.write_bytes(b"")
    for extra in ([], ["--salvage"]):
        rows = _listed(capsys, str(d), *extra)
        assert [(Path(str(r["path"])).name, r["cut"], "rig" in r) for r in rows] == [
            (empty.name, True, False),
            (good.name, False, True),
        ]
    assert main(["export", "--dataset", str(tmp_path / "ds"), str(d)]) == 0
    out = capsys.readouterr().out
    assert "1 runs" in out and f"skipped, no run in it: {empty}" in out
    index = tmp_path / "index.html"
    assert main(["runs", str(d), "--html", str(index)]) == 0
    assert "1 run pages made" in capsys.readouterr().out
    assert re.findall(r"href='([^']+\.html)'", index.read_text()) == [
        f"index_runs/{good.stem}.html"
    ]


def test_a_whole_log_from_before_summaries_is_listed_whole(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """tests/golden's logs were written before rigd kept a summary in them: listed
    as whole runs with nothing to say, and `--salvage` reads them to say it."""
    golden = ROOT / "tests" / "golden" / "tip_over.mcap"
    (tmp_path / golden.name).write_bytes(golden.read_bytes())
    (row,) = _listed(capsys, str(tmp_path))
    assert not row["cut"] and "rig" not in row
    (row,) = _listed(capsys, str(tmp_path), "--salvage")
    replay = _replayed(tmp_path / golden.name)
    assert row["read_whole"] and row["faulted"] and not row["cut"]
    assert row["steps"] == replay["control"]["steps"] and row["ended"] == replay["header"]["ended"]
