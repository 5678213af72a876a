"""The run's summary, written into its own log as it closes: a lab's listing of
hundreds of runs reads a few kilobytes of each, not its log.

:class:`RunDigest` sees every message the log writes, as encoded (so its values
are the ones ``rigd replay`` reads back), and keeps what a listing, an export
or a notebook asks of a run: who, when, on what, with which config and gains,
how it ended, its faults, its steps with their metrics (the same segmentation
as replay's, :mod:`.runsteps`), the frames and the loop. When a part of the run
closes, the file gets one MCAP metadata record, :data:`SUMMARY`, with the run
so far; the last part's is the whole run's. A file cut by a crash has none:
its reader says so, and ``rigd replay`` still reads what it holds.

Schema (:data:`SCHEMA`): the JSON object of :meth:`RunDigest.summary`, keys
documented in docs/logging.md ("The run's summary in its file").
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import orjson

from rigd.recording.histogram import Histogram
from rigd.recording.runsteps import StepSegmenter

if TYPE_CHECKING:  # the record types: pydantic's import is 0.1 s of `rigd runs`
    from rigd.core.records import CycleRecord, EndEvent, LogEvent, StatsRecord

SUMMARY = "rigd.summary"  # the metadata record's name
SCHEMA = 1
# The gains a run flew by, per mode: [control]'s for the pid mode, the reference's
# pilot and its PID's for the trajectory mode.
PID_GAINS = ("kp", "ki", "kd", "d_filter_hz", "setpoint_rate_deg_s", "i_band_deg")
TRAJECTORY_GAINS = ("kp", "ki", "kd", "d_filter_hz", "i_band_deg", "floor", "capture_hz", "margin")


def ending(
    end: EndEvent | None,
    fault: Mapping[str, Any] | None,
    cause: str | None,
    t_last: float | None,
    file_end: str = "",
) -> str:
    """How a run ended, in words: its end event, its last fault, the event of its
    last state change, the time of its last cycle. Shared with ``rigd replay``,
    which adds how the file itself ended (``file_end``) to a cut run's."""
    if end is None:
        cut = "" if t_last is None else f" after t = {t_last:.3f} s"
        how = f" ({file_end})" if file_end else ""
        return f"log cut{cut}{how}: the process did not finish (killed?)"
    if end.get("fault"):
        f = fault if fault is not None else {"code": end["fault"], "message": ""}
        return f"FAULT {f['code']}: {f.get('message', '')}"
    if cause == "kill":
        return f"disarmed at once (second signal, {end.get('stop_reason')})"
    reason = end.get("stop_reason") or "end of the bounded run"
    landed = cause == "landed"
    return f"clean stop ({reason}){', landed and disarmed' if landed else ', disarmed'}"


def _config_part(metadata: Mapping[str, Mapping[str, str]]) -> dict[str, Any]:
    """The config's digest, mode and gains, from the run's metadata."""
    text = metadata.get("config", {}).get("json", "")
    if not text:
        return {"config_sha256": None, "mode": None, "gains": {}}
    control = orjson.loads(text).get("control", {})
    mode = control.get("mode", "pid")
    source = control.get("trajectory", {}) if mode == "trajectory" else control
    names = TRAJECTORY_GAINS if mode == "trajectory" else PID_GAINS
    return {
        "config_sha256": hashlib.sha256(text.encode()).hexdigest(),
        "mode": mode,
        "gains": {k: source[k] for k in names if k in source},
    }


class RunDigest:
    """Fed every message as the log writes it; :meth:`record` is the metadata."""

    def __init__(self, metadata: Mapping[str, Mapping[str, str]]) -> None:
        rigd = metadata.get("rigd", {})
        self._head: dict[str, Any] = {
            "schema": SCHEMA,
            "rig": rigd.get("rig") or None,
            "start_utc": rigd.get("start_utc"),
            "start_wall_ns": int(rigd["start_wall_ns"]) if rigd.get("start_wall_ns") else None,
            "rigd_version": rigd.get("version"),
            "port": rigd.get("port"),
            "frame_type": rigd.get("frame_type"),
            "rate_hz": float(rigd["rate_hz"]) if rigd.get("rate_hz") else None,
            "experiment": rigd.get("experiment") or None,
            **_config_part(metadata),
            "device": None,  # protocol v1 has no identity frame: nothing to say yet
        }
        self._period_s = 1.0 / self._head["rate_hz"] if self._head["rate_hz"] else 0.005
        self._steps = StepSegmenter()
        self._late = Histogram()
        self.cycles, self._over_budget = 0, 0
        self.t_first: float | None = None
        self.t_last: float | None = None
        self.end: EndEvent | None = None
        self.faults: list[dict[str, Any]] = []
        self._cause: str | None = None  # the event of the last state change
        self._stats: StatsRecord | None = None
        self.unreadable = 0  # records it could not read

    def add(self, topic: str, data: bytes) -> None:
        """One message as written (the encoded bytes, what a reader gets back). A
        record it cannot read (not one rigd's runner writes) is counted, never
        raised: the summary must not cost the log it summarises."""
        try:
            if topic == "/rigd/cycle":
                self._cycle(orjson.loads(data))
            elif topic == "/rigd/event":
                self._event(orjson.loads(data))
            elif topic == "/rigd/stats":
                self._stats = orjson.loads(data)
        except (KeyError, TypeError, ValueError, AttributeError):
            self.unreadable += 1

    def _cycle(self, c: CycleRecord) -> None:
        self.cycles += 1
        if self.t_first is None:
            self.t_first = c["t"]
        self.t_last = c["t"]
        self._late.add(c["late"])
        if c["late"] > 0.5 * self._period_s:
            self._over_budget += 1
        self._steps.cycle(c)

    def _event(self, e: LogEvent) -> None:
        if e["kind"] == "state":
            self._cause = e["event"]
        elif e["kind"] == "fault":
            self._cause = None
            self.faults.append(dict(e))
        elif e["kind"] == "setpoint":
            self._steps.setpoint(e)
        elif e["kind"] == "end":
            self.end = e

    def summary(self, files: list[str]) -> dict[str, Any]:
        """The run so far, as the JSON object of the metadata record; ``files``: its
        parts' names, in order. Steps still open are measured as they stand."""
        steps = list(self._steps.steps)
        if self._steps.current is not None:
            steps.append(self._steps.current.metrics())
        st: Mapping[str, Any] = self._stats or {}
        dec = st.get("decoder", {})
        first, last = self.t_first, self.t_last
        duration = None if first is None or last is None else last - first
        return {
            **self._head,
            "files": files,
            "complete": self.end is not None,
            "duration_s": duration,
            "cycles": self.cycles,
            "ended": ending(self.end, self.faults[-1] if self.faults else None, self._cause, last),
            "end": self.end,
            "unreadable_records": self.unreadable,
            "faulted": bool(self.faults),
            "faults": self.faults,
            "steps": steps,
            "frames": {
                "valid": st.get("valid_frames"),
                "invalid_matrices": st.get("invalid_frames"),
                "crc_errors": dec.get("crc_errors"),
                "seq_gaps": dec.get("seq_gaps"),
                "skipped_bytes": dec.get("skipped_bytes"),
            },
            "loop": {
                "missed_deadlines": st.get("missed_deadlines"),
                "over_budget_share": self._over_budget / self.cycles if self.cycles else None,
                "lateness_p99_s": self._late.quantile(0.99),
                "lateness_max_s": self._late.max if self._late.n else None,
                "log_dropped": st.get("log_dropped"),
            },
        }

    def record(self, files: list[str]) -> dict[str, str]:
        """The metadata record's map: one key, the summary's JSON."""
        return {"json": orjson.dumps(self.summary(files)).decode()}
