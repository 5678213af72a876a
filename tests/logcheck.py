"""Reading a run's MCAP back for the end-to-end tests (with the mcap package's reader)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.reader import make_reader


@dataclass
class RunLog:
    cycles: list[dict[str, Any]] = field(default_factory=list)
    events: list[dict[str, Any]] = field(default_factory=list)
    tx: list[dict[str, Any]] = field(default_factory=list)
    rx: list[dict[str, Any]] = field(default_factory=list)
    stats: list[dict[str, Any]] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)

    def hold_error_deg(self, after_s: float, target_deg: float, share: float = 0.99) -> float:
        """|θ − target| in RUN after ``after_s`` seconds of RUN, that ``share`` of the
        cycles keep within. These are real-time runs: a stall of the shared host
        (not of rigd) moves the odd frame, and on ORIENT8 one 0.45° step then took
        a max of 0.56° to 0.76–1.01°. A hold that drifts or rings moves far more
        than 1 % of its cycles, so this still fails it."""
        run = [c for c in self.cycles if c["state"] == "RUN"]
        t0 = run[0]["t"]
        held = sorted(
            abs(math.degrees(c["theta"]) - target_deg) for c in run if c["t"] - t0 >= after_s
        )
        return held[min(len(held) - 1, int(share * len(held)))]

    def true_hold_error_deg(
        self, trace: Path, after_s: float, target_deg: float, frame_rate_hz: float
    ) -> float:
        """Largest |true angle − target| over the hold, ``after_s`` into RUN to its end,
        from `rigd sim --trace` (t_us deg per frame), matched to the log through the
        MCU clock (each cycle records its frame's µs)."""
        run = [c for c in self.cycles if c["state"] == "RUN"]
        held = [c for c in run if c["t"] - run[0]["t"] >= after_s]
        lo, hi = held[0]["frame_us"], held[-1]["frame_us"]
        true = read_trace(trace)
        inside = [deg for t_us, deg in true if lo <= t_us <= hi]
        assert len(inside) > 0.9 * (hi - lo) / 1e6 * frame_rate_hz
        return max(abs(deg - target_deg) for deg in inside)

    def cycle_span_s(self) -> float:
        """The span of the cycles, for counting them against the frame period: the
        longer of the host's span and the device's (the frames' MCU µs). After a stall
        of the host the loop answers the frames that piled up back to back, so the
        host's span is shorter than their count says (CI: 3200 cycles in 15.91 s,
        12400 in 61.67 s); when the simulator itself stalls, its clock leaves the
        pause out and the loop coasts on the host's. A corrupted frame's extra wake
        would outrun both clocks, so a check against this span still fails it."""
        host_s = self.cycles[-1]["t"] - self.cycles[0]["t"]
        device_s = (self.cycles[-1]["frame_us"] - self.cycles[0]["frame_us"]) * 1e-6
        return float(max(host_s, device_s))

    def answered_at_once(self, period_s: float) -> int:
        """Cycles that answered a new frame less than half a period after the cycle
        before: the locked loop answers a frame that missed its slot's deadline at
        once, with a cycle of its own beside the slot's coasted one
        (rigd.runtime.locked, run_late), and after a stall it answers the frames
        that piled up back to back. Each is a frame's own cycle, by design (CI:
        12400 cycles in 61.59 s on both clocks). An extra wake without a new
        frame, a corrupted frame's, is not one of them."""
        pairs = zip(self.cycles, self.cycles[1:], strict=False)
        return sum(
            1
            for a, b in pairs
            if b["frame_seq"] != a["frame_seq"] and b["t"] - a["t"] < 0.5 * period_s
        )

    def cycles_allowed(self, period_s: float) -> float:
        """How many cycles one per frame period allows: the span's periods (0.5 %
        for the clocks' rates), and each late frame's own cycle."""
        return self.cycle_span_s() / period_s * 1.005 + 1 + self.answered_at_once(period_s)

    def faults(self) -> list[dict[str, Any]]:
        return [e for e in self.events if e["kind"] == "fault"]


def read_trace(path: Path) -> list[tuple[float, float]]:
    """`rigd sim --trace`: (MCU µs, true angle in degrees) at each frame."""
    rows = (line.split() for line in path.read_text().splitlines())
    return [(float(t_us), float(deg)) for t_us, deg in rows]


def read_log(path: Path) -> RunLog:
    out = RunLog()
    with path.open("rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None, "no summary: not closed"
        out.counts = {
            summary.channels[k].topic: v
            for k, v in summary.statistics.channel_message_counts.items()
        }
        for _, channel, message in reader.iter_messages():
            body = json.loads(message.data)
            if channel.topic == "/rigd/cycle":
                out.cycles.append(body)
            elif channel.topic == "/rigd/event":
                out.events.append(body)
            elif channel.topic == "/rigd/tx":
                out.tx.append(body)
            elif channel.topic == "/rigd/rx":
                out.rx.append(body)
            elif channel.topic == "/rigd/stats":
                out.stats.append(body)
        for md in reader.iter_metadata():
            out.metadata[md.name] = dict(md.metadata)
    return out


def only_log(log_dir: Path) -> Path:
    logs = sorted(log_dir.glob("*.mcap"))
    assert len(logs) == 1, f"expected one MCAP in {log_dir}, found {logs}"
    return logs[0]
