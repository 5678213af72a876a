"""`rigd replay RUN.mcap --html`: the page of a real pty run (a step, then the stand
tipping over: tests/golden/tip_over.mcap) opened in a real browser (headless
Chromium, no network): no console error, nothing fetched from outside the file,
every plot drawn; and the envelopes that decimate a long run keep every spike."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import cast

import numpy as np
import pytest

from browser import chromium, load_page
from conftest import ROOT
from rigd.cli import main
from rigd.replay.envelope import BINS, RAW_MAX, SCALES, Envelope, PageSeries, envelope

GOLDEN = ROOT / "tests" / "golden" / "tip_over.mcap"
PLOTS = 4  # the state timeline, the angle, the throttle, the timing


@pytest.fixture
def needs_chromium() -> None:
    # A failure, not a skip: a suite that skips its browser test looks green without it.
    assert chromium(), "chromium is needed (.ci/run installs it: apt-get install chromium)"


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("html") / "report.html"
    assert main(["replay", str(GOLDEN), "--html", str(out)]) == 0
    return out


def test_the_page_holds_the_run_and_needs_no_network(report: Path) -> None:
    page = report.read_text()
    assert "FAULT axis_tilt" in page and "config as run" in page and "table class='steps'" in page
    # no script, style or image from outside the file: Bokeh is inlined
    assert not re.search(r"<(script|link|img)[^>]+(src|href)=\"https?:", page)
    assert report.stat().st_size < 3e6


@pytest.mark.usefixtures("needs_chromium")
def test_the_page_renders_in_a_real_browser(report: Path, tmp_path: Path) -> None:
    load = load_page(report)
    assert load.errors == [] and load.outside_requests == [], (load.errors, load.outside_requests)
    assert load.probe["plots"] == PLOTS and load.probe["drawn"] == PLOTS, load.probe
    assert load.screenshot[:8] == b"\x89PNG\r\n\x1a\n" and len(load.screenshot) > 50_000


@pytest.mark.usefixtures("needs_chromium")
def test_the_browser_check_fails_on_a_broken_page(report: Path, tmp_path: Path) -> None:
    broken = tmp_path / "broken.html"
    broken.write_text(
        report.read_text().replace(
            "</body>",
            '<script>throw new Error("broken on purpose")</script>'
            '<script src="https://example.org/x.js"></script></body>',
        )
    )
    # each load ends when what it must catch has happened (at most its timeout)
    load = load_page(
        broken,
        timeout_s=20,
        until=lambda p: (
            any("broken on purpose" in e for e in p.errors) and bool(p.outside_requests)
        ),
    )
    assert any("broken on purpose" in e for e in load.errors), load.errors
    assert set(load.outside_requests) == {"https://example.org/x.js"}
    blank = tmp_path / "blank.html"  # a page whose plots are never embedded
    blank.write_text(report.read_text().replace("embed.embed_items(", "embed.embed_items_not("))
    load = load_page(blank, timeout_s=10, until=lambda p: bool(p.errors))
    assert any("embed_items_not" in e for e in load.errors), load.errors
    assert load.probe.get("drawn") != PLOTS


def test_envelopes_keep_every_spike_and_bound_the_points() -> None:
    n = 1_800_000  # an hour at 500 Hz
    t = np.arange(n) / 500.0
    y = np.sin(t)
    y[1_234_567] = 50.0  # one cycle's spike
    y[777_777] = -50.0
    gaps = np.full(n, np.nan)
    gaps[:1000] = 1.0
    shown_t, shown = envelope(t, {"y": y, "gaps": gaps})
    assert len(shown_t) <= 2 * BINS and len(shown["y"]) == len(shown_t)
    assert shown["y"].max() == 50.0 and shown["y"].min() == -50.0
    assert np.all(np.diff(shown_t) >= 0)
    assert np.isnan(shown["gaps"][-1]) and shown["gaps"][0] == 1.0
    short_t, short = envelope(t[:RAW_MAX], {"y": y[:RAW_MAX]})
    assert len(short_t) == RAW_MAX and np.array_equal(short["y"], y[:RAW_MAX])


def test_envelopes_fed_a_block_at_a_time_are_bounded_and_keep_every_spike() -> None:
    """As the page's pass feeds them: blocks of a run whose length nobody knows in
    advance, its time going back once (a log's clock step); the spans double as it
    grows, and every spike, in whichever block, keeps its height."""
    env = Envelope(("y",))
    rng = np.random.default_rng(3)
    n, block = 1_800_000, 65_536
    t = np.arange(n) / 500.0
    t[900_000:] -= 0.5  # back by half a second
    y = rng.normal(size=n)
    spikes = rng.choice(n, 7, replace=False)
    y[spikes] = 100.0 + np.arange(7)
    for a in range(0, n, block):
        env.add(t[a : a + block], {"y": y[a : a + block]})
        shown_t, _ = env.result()
        assert len(shown_t) <= 2 * BINS
    shown_t, shown = env.result()
    assert env.decimated and len(shown_t) >= BINS  # at least BINS / 2 spans
    assert sorted(shown["y"][shown["y"] >= 100.0]) == sorted(y[spikes])
    assert shown_t[0] == t.min() and shown_t[-1] == t.max()


def test_the_page_series_take_every_record_as_it_is() -> None:
    """A record with a value it had not (None) or a column an older log lacks
    draws a gap there and nothing else changes; the values arrive in the page's
    units, record by record as the pass hands them on."""
    from rigd.core.records import CycleRecord

    series = PageSeries()
    full = {k: 0.1 for k in SCALES} | {"t": 0.0}
    records = [
        full,
        full | {"t": 0.002, "theta": None},
        {k: v for k, v in (full | {"t": 0.004}).items() if k != "ff"},
        full | {"t": 0.006, "late": 0.003},
    ]
    for r in records:
        series.cycle(cast(CycleRecord, r))
    assert series.rows == 4
    t, cols = series.result()
    assert list(t) == [0.0, 0.002, 0.004, 0.006]
    assert np.isnan(cols["theta"][1]) and np.isnan(cols["ff"][2])
    assert cols["theta"][0] == pytest.approx(np.degrees(0.1)) and cols["late"][3] == 3.0
    assert np.count_nonzero(np.isnan(np.column_stack(list(cols.values())))) == 2


def test_every_reader_refusal_holds_for_html_too(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    noise = tmp_path / "noise.mcap"
    noise.write_bytes(b"not an mcap at all" * 100)
    assert main(["replay", str(noise), "--html", str(tmp_path / "r.html")]) == 2
    assert "not an MCAP file" in capsys.readouterr().err and not (tmp_path / "r.html").exists()


def test_the_json_summary_is_unchanged_by_html(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    assert main(["replay", "--json", str(GOLDEN)]) == 0
    alone = json.loads(capsys.readouterr().out)
    assert main(["replay", "--json", str(GOLDEN), "--html", str(tmp_path / "r.html")]) == 0
    assert json.loads(capsys.readouterr().out) == alone and (tmp_path / "r.html").is_file()
