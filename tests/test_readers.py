"""Every reader of a log against files it cannot read (one line, exit 2), against
damaged real logs (fuzzing, bounded here; bench/fuzz_readers.py runs longer),
and `rigd export`'s tables read back by pyarrow against what replay reads."""

from __future__ import annotations

import json
import random
import re
from pathlib import Path

import orjson
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.writer import Writer
from readerkit import readers, records, verdict

from conftest import ROOT
from rigd.cli import main
from rigd.replay import dataframe, read_run
from rigd.replay.mcapscan import MAGIC, OP_CHUNK, McapScan

GOLDEN = ROOT / "tests" / "golden" / "tip_over.mcap"  # a real pty run: a step, a tip-over fault


def read(capsys: pytest.CaptureFixture[str], args: list[str], log: Path) -> tuple[int, str, str]:
    rc = main([*args, str(log)])
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.fixture(scope="module")
def bad_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("bad")
    noise = tmp / "noise.mcap"
    noise.write_bytes(random.Random(7).randbytes(20_000))
    other = tmp / "imu.mcap"
    with other.open("wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="another program")
        channel = w.register_channel("/imu", "json", w.register_schema("imu", "jsonschema", b"{}"))
        for i in range(200):
            w.add_message(channel, i * 10**7, json.dumps({"ax": i}).encode(), i * 10**7)
        w.finish()
    head = tmp / "head.mcap"
    head.write_bytes(GOLDEN.read_bytes()[:2048])
    return {"noise": noise, "imu": other, "head": head}


EXPECTED = {
    "noise": "not an MCAP file",
    "imu": "an MCAP file, but not a rigd log (its channels: /imu)",
    "head": "a rigd log cut before its first cycle",
}


@pytest.mark.parametrize("reader", list(readers(Path())))
@pytest.mark.parametrize("kind", list(EXPECTED))
def test_every_reader_refuses_what_it_cannot_read_in_one_line(
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    bad_files: dict[str, Path],
    kind: str,
    reader: str,
) -> None:
    rc, out, err = read(capsys, readers(tmp_path)[reader], bad_files[kind])
    assert rc == 2, (out, err)
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and EXPECTED[kind] in lines[0], err
    for written in ("run.parquet", "run.png", "run.html"):
        assert not (tmp_path / written).exists(), written


def test_salvage_refuses_a_file_that_is_not_mcap(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, bad_files: dict[str, Path]
) -> None:
    rc = main(["replay", "--salvage", str(bad_files["noise"]), str(tmp_path / "out.mcap")])
    assert rc == 2 and "not an MCAP file" in capsys.readouterr().err
    assert not (tmp_path / "out.mcap").exists()


STRIDE = {
    **{"summary": 1, "json": 4, "plot": 40, "html": 40, "verify": 8},
    **{"what-if": 12, "identify": 4, "export": 6},
}


def judge(rc: int, out: str, err: str, reader: str) -> None:
    """What any reader may answer a damaged log: a real answer, or one line and 2."""
    assert not verdict(rc, out, err, reader), (verdict(rc, out, err, reader), rc, out, err)


@pytest.mark.long(13)
def test_every_truncation_at_a_record_boundary(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    """The golden log cut after each of its records: the summary at every cut, the
    other readers at a stride their cost allows (the plot takes a second); each cut
    before the first cycle is refused. bench/fuzz_readers.py runs every reader at
    every cut."""
    data = GOLDEN.read_bytes()
    log, refused = tmp_path / "cut.mcap", 0
    for n, (_, _, end) in enumerate(records(data)):
        log.write_bytes(data[:end])
        for name, args in readers(tmp_path).items():
            if n % STRIDE[name] == 0:
                rc, out, err = read(capsys, args, log)
                judge(rc, out, err, name)
                refused += name == "summary" and rc == 2
    assert refused >= 3  # the header, the two metadata records: no cycle yet


def test_flipped_bytes_inside_chunks(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    data = bytearray(GOLDEN.read_bytes())
    chunks = [(a, b) for op, a, b in records(bytes(data)) if op == OP_CHUNK]
    rng = random.Random(19)
    log = tmp_path / "flipped.mcap"
    for trial in range(12):
        damaged = bytearray(data)
        start, end = rng.choice(chunks)  # its header, its compressed body or its CRC
        for _ in range(1 + trial % 3):
            damaged[rng.randrange(start, end)] ^= 1 << rng.randrange(8)
        log.write_bytes(bytes(damaged))
        for name in ("summary", "json", "verify", "export"):
            rc, out, err = read(capsys, readers(tmp_path)[name], log)
            judge(rc, out, err, name)


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(st.binary(max_size=4096), st.booleans())
def test_random_bytes(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, noise: bytes, magic: bool
) -> None:
    log = tmp_path / "random.mcap"
    log.write_bytes((MAGIC if magic else b"") + noise)
    for name in ("summary", "verify", "identify", "export"):
        rc, out, err = read(capsys, readers(tmp_path)[name], log)
        assert rc == 2, (name, out, err)
        judge(rc, out, err, name)


def recorded_cycles(log: Path) -> list[dict[str, object]]:
    return [orjson.loads(data) for _, _, data in McapScan(log, ["/rigd/cycle"])]


def replay_cycle_count(capsys: pytest.CaptureFixture[str], log: Path) -> int:
    rc, out, _ = read(capsys, ["replay", "--json"], log)
    assert rc == 0
    cycles: int = json.loads(out)["loop"]["cycles"]
    return cycles


@pytest.mark.parametrize("suffix", [".parquet", ".csv"])
def test_export_reads_back_as_replay_reads_the_log(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, suffix: str
) -> None:
    to = tmp_path / f"run{suffix}"
    rc, out, _ = read(capsys, ["export", "--to", str(to)], GOLDEN)
    assert rc == 0 and "cut" not in out
    table = pq.read_table(to) if suffix == ".parquet" else pacsv.read_csv(to)
    events = (pq.read_table if suffix == ".parquet" else pacsv.read_csv)(
        tmp_path / f"run.events{suffix}"
    )
    recorded = recorded_cycles(GOLDEN)
    assert table.num_rows == len(recorded) == replay_cycle_count(capsys, GOLDEN)
    rows = table.to_pylist()
    for key in ("t", "theta", "setpoint", "u", "frame_seq", "state", "arm", "late", "p"):
        assert [r[key] for r in rows] == [c.get(key) for c in recorded], key
    assert table.schema.field("frame_seq").type == "int64"
    assert table.schema.field("arm").type == "bool"
    kinds = events.column("kind").to_pylist()
    assert kinds.count("fault") == 1 and "state" in kinds


def test_a_cut_log_exports_to_its_cut(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(GOLDEN.read_bytes()[:150_000])
    to = tmp_path / "cut.parquet"
    rc, out, _ = read(capsys, ["export", "--to", str(to)], cut)
    assert rc == 0 and "the log is cut" in out
    n = pq.read_metadata(to).num_rows
    assert 0 < n == len(recorded_cycles(cut)) == replay_cycle_count(capsys, cut)
    assert read_run(cut).cut and not read_run(GOLDEN).cut


def test_the_notebook_dataframe_is_the_exported_table() -> None:
    df = dataframe(GOLDEN)
    recorded = recorded_cycles(GOLDEN)
    assert len(df) == len(recorded)
    assert df["frame_seq"].tolist() == [c["frame_seq"] for c in recorded]
    assert str(df["log_time"].dtype).startswith("datetime64[ns, UTC]")
    events = dataframe(GOLDEN, "events")
    assert (events["kind"] == "fault").sum() == 1
    with pytest.raises(ValueError, match="library"):
        dataframe(GOLDEN, library="excel")


def test_help_lists_every_verb_and_each_verb_answers_its_help(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from rigd.cli.verbs import VERBS

    with pytest.raises(SystemExit) as done:
        main(["--help"])
    assert done.value.code == 0
    listing = capsys.readouterr().out
    for name, verb in VERBS.items():
        assert re.search(rf"^ +{re.escape(name)} +{re.escape(verb.purpose)}$", listing, re.M), name
        with pytest.raises(SystemExit) as done:
            main([name, "--help"])
        assert done.value.code == 0, name
        assert capsys.readouterr().out.startswith("usage:"), name


@pytest.mark.parametrize(
    ("word", "suggested"), [("repaly", "'replay'"), ("tnue", "'tune'"), ("exprt", "'export'")]
)
def test_a_misspelt_verb_gets_did_you_mean_and_exit_2(
    capsys: pytest.CaptureFixture[str], word: str, suggested: str
) -> None:
    assert main([word, "RUN.mcap"]) == 2
    err = capsys.readouterr().err
    assert f"did you mean {suggested}" in err and len(err.strip().splitlines()) == 1


def test_a_word_like_no_verb_points_at_the_help(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["frobnicate"]) == 2
    assert "rigd --help" in capsys.readouterr().err
