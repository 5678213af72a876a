"""The decimated preview channel (/rigd/preview) and the viewer layout that reads it:
the channel at 50 Hz keeps every window's extremes; docs/foxglove-layout.json
holds only keys the viewer knows (tests/viewer_panels.json, from Lichtblick's
source) and message paths that exist in a real log's channels."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader

from conftest import ROOT
from rigd.config import RigConfig
from rigd.core.records import CycleRecord
from rigd.recording.mcapfile import McapSink, run_metadata
from rigd.recording.preview import WINDOW_NS, Preview
from rigd.sim.virtual import run_virtual

LAYOUT = ROOT / "docs" / "foxglove-layout.json"
VIEWER = json.loads((ROOT / "tests" / "viewer_panels.json").read_text())
WALL0 = 1_765_500_000 * 10**9


def cycle(t_ns: int, theta: float | None, u: float, late: float = 0.0) -> CycleRecord:
    rec: dict[str, Any] = {"t": t_ns / 1e9, "theta": theta, "u": u, "frame_age": 0.002}
    return rec | {"late": late, "state": "RUN", "arm": True}  # type: ignore[return-value]


def test_each_window_is_its_last_cycle_with_the_extremes_of_all() -> None:
    preview, out = Preview(), []
    period_ns = 2_000_000  # 500 Hz: ten cycles a window
    for k in range(1000):
        theta = None if k < 5 else math.sin(k / 50) + (3.0 if k == 437 else 0.0)
        done = preview.add(k * period_ns, cycle(k * period_ns, theta, 0.2 + 0.001 * (k % 10)))
        if done is not None:
            out.append(done)
    last = preview.flush()
    assert last is not None
    out.append(last)
    assert len(out) == 1000 * period_ns // WINDOW_NS  # 100 windows: 50 Hz over 2 s
    assert all(r["cycles"] == 10 for _, r in out)
    assert [t for t, _ in out] == [k * period_ns for k in range(9, 1000, 10)]
    (spike,) = [r for _, r in out if r["theta_max"] is not None and r["theta_max"] > 2.0]
    assert spike["t"] == 0.878 and spike["theta_max"] == math.sin(437 / 50) + 3.0
    assert out[0][1]["theta_min"] == math.sin(5 / 50)  # the cycles without an angle skipped
    assert all(r["u_min"] == 0.2 and math.isclose(r["u_max"], 0.209) for _, r in out)
    assert preview.flush() is None


@pytest.fixture(scope="module")
def real_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A run of the daemon's runner against the simulated rig, logged as the daemon
    logs (8 s at 500 Hz: the lift, the climb, the hold)."""
    path = tmp_path_factory.mktemp("preview") / "run.mcap"
    cfg = RigConfig.model_validate({"loop": {"rate_hz": 500.0}})
    sink = McapSink(path, run_metadata(cfg, "virtual", WALL0, 8.0), WALL0, block_when_full=True)
    run_virtual(cfg, 8.0, None, sink)
    return path


def channels_of(log: Path) -> tuple[dict[str, dict[str, Any]], dict[str, list[dict[str, Any]]]]:
    """The log's channels with their JSON schemas, and its messages by topic."""
    with log.open("rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None
        schemas = {
            ch.topic: json.loads(summary.schemas[ch.schema_id].data)
            for ch in summary.channels.values()
        }
        msgs: dict[str, list[dict[str, Any]]] = {t: [] for t in schemas}
        for _, ch, m in reader.iter_messages(topics=["/rigd/cycle", "/rigd/preview"]):
            msgs[ch.topic].append(json.loads(m.data) | {"log_time": m.log_time})
    return schemas, msgs


def test_the_preview_channel_is_in_a_new_log_at_50_hz(real_log: Path) -> None:
    schemas, msgs = channels_of(real_log)
    cycles, previews = msgs["/rigd/cycle"], msgs["/rigd/preview"]
    span_s = (cycles[-1]["log_time"] - cycles[0]["log_time"]) / 1e9
    rate_hz = len(previews) / span_s
    assert 45.0 <= rate_hz <= 60.0, rate_hz
    assert sum(p["cycles"] for p in previews) == len(cycles)  # every cycle in one window
    by_t = {c["t"]: c for c in cycles}
    for p in previews:
        last = by_t[p["t"]]
        assert {k: p[k] for k in last if k != "log_time"} == {
            k: v for k, v in last.items() if k != "log_time"
        }
    assert max(p["late_max"] for p in previews) == max(c["late"] for c in cycles)
    thetas = [c["theta"] for c in cycles if c["theta"] is not None]
    assert max(p["theta_max"] for p in previews if p["theta_max"] is not None) == max(thetas)
    assert set(schemas["/rigd/preview"]["properties"]) >= set(schemas["/rigd/cycle"]["properties"])


def check_layout(layout: dict[str, Any], schemas: dict[str, dict[str, Any]]) -> list[str]:
    """Everything in a layout file the viewer would not take, or that names a topic or
    a field no log has: one line each (empty: the layout is sound)."""
    errors = [f"top level: unknown key {k!r}" for k in layout if k not in VIEWER["layout_keys"]]
    for key, kind in VIEWER["layout_required"].items():
        if not isinstance(layout.get(key), dict):
            errors.append(f"top level: {key!r} must be an {kind}")
    for panel_id, config in layout.get("configById", {}).items():
        errors += _check_panel(panel_id, config, schemas)
    errors += [
        f"layout names {p!r}, which has no config"
        for p in _leaves(layout.get("layout"))
        if p not in layout.get("configById", {})
    ]
    return errors


def _leaves(node: Any) -> list[str]:
    if isinstance(node, str):
        return [node]
    if isinstance(node, dict):
        return _leaves(node.get("first")) + _leaves(node.get("second"))
    return []


def _check_panel(panel_id: str, config: dict[str, Any], schemas: dict[str, Any]) -> list[str]:
    kind = panel_id.split("!", 1)[0]
    spec = VIEWER["panels"].get(kind)
    if spec is None:
        return [f"{panel_id}: no such panel type {kind!r}"]
    allowed = set(spec["keys"]) | set(VIEWER["title_keys"])
    errors = [f"{panel_id}: unknown key {k!r}" for k in config if k not in allowed]
    errors += _check_enums(panel_id, config, spec)
    for i, path in enumerate(config.get("paths", [])):
        where = f"{panel_id} paths[{i}]"
        errors += [f"{where}: unknown key {k!r}" for k in path if k not in spec["path_keys"]]
        errors += [f"{where}: needs {k!r}" for k in spec["path_required"] if k not in path]
        errors += _check_enums(where, path, spec)
        errors += _check_message_path(where, path.get("value", ""), schemas, field=True)
    for key in spec["message_path_keys"]:
        if key in config:
            errors += _check_message_path(panel_id, config[key], schemas, field=False)
    return errors


def _check_enums(where: str, config: dict[str, Any], spec: dict[str, Any]) -> list[str]:
    return [
        f"{where}: {k} = {config[k]!r} is none of {values}"
        for k, values in spec["enums"].items()
        if k in config and config[k] not in values
    ]


def _check_message_path(where: str, path: str, schemas: dict[str, Any], field: bool) -> list[str]:
    topic, _, rest = path.partition(".")
    if topic not in schemas:
        return [f"{where}: topic {topic!r} is in no log (channels: {sorted(schemas)})"]
    if field and rest.split(".")[0] not in schemas[topic]["properties"]:
        return [f"{where}: {topic} has no field {rest!r}"]
    return []


def test_the_layout_takes_only_what_the_viewer_and_a_real_log_have(real_log: Path) -> None:
    schemas, _ = channels_of(real_log)
    layout = json.loads(LAYOUT.read_text())
    assert check_layout(layout, schemas) == []
    # the plots of whole runs read the preview channel, not the full-rate one
    plots = [c for k, c in layout["configById"].items() if k.startswith(("Plot!", "StateT"))]
    assert plots and all(p["value"].startswith("/rigd/preview.") for c in plots for p in c["paths"])


@pytest.mark.parametrize(
    ("damage", "expected"),
    [
        (
            lambda d: d["configById"]["Plot!angle"]["paths"][0].update(value="/rigd/preveiw.theta"),
            "topic '/rigd/preveiw' is in no log",
        ),
        (
            lambda d: d["configById"]["Plot!timing"]["paths"][0].update(value="/rigd/preview.age"),
            "/rigd/preview has no field 'age'",
        ),
        (
            lambda d: d["configById"]["RawMessages!events"].update(topicPath="/rigd/events"),
            "topic '/rigd/events' is in no log",
        ),
        (lambda d: d["configById"]["Plot!angle"].update(title="angle"), "unknown key 'title'"),
        (
            lambda d: d["configById"]["Plot!angle"].update(legendDisplay="right"),
            "legendDisplay = 'right' is none of",
        ),
        (
            lambda d: d["configById"]["Plot!angle"]["paths"][0].pop("timestampMethod"),
            "needs 'timestampMethod'",
        ),
        (lambda d: d.pop("playbackConfig"), "'playbackConfig' must be an object"),
    ],
)
def test_the_layout_check_fails_on_a_wrong_name(real_log: Path, damage: Any, expected: str) -> None:
    schemas, _ = channels_of(real_log)
    layout = copy.deepcopy(json.loads(LAYOUT.read_text()))
    damage(layout)
    errors = check_layout(layout, schemas)
    assert any(expected in e for e in errors), errors
