"""Re-execute a run from its log: the recorded bytes, with their recorded arrival
times, through the same cycle code and config.

``verify`` compares every command and state with the log ("reproduced N cycles
exactly", or the first cycle that differs). ``what_if`` runs the same frames
through another config and returns the commands it would have sent: open loop,
since the rig reacted to the original commands, not to these.
"""

from __future__ import annotations

import base64
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import orjson

from rigd.config import RigConfig
from rigd.core.cycle import ControlCycle
from rigd.core.inputs import CycleInput, RunInputs
from rigd.recording.mcapfile import compact_cycle
from rigd.replay.logfile import Source, as_run
from rigd.replay.mcapscan import McapScan
from rigd.units import NS

TOPICS = ("/rigd/cycle", "/rigd/event", "/rigd/rx", "/rigd/tx")


@dataclass
class ReplayedCycle:
    index: int
    recorded: dict[str, Any]
    recorded_tx: bytes | None
    replayed: dict[str, Any]
    replayed_tx: bytes


@dataclass
class VerifyResult:
    cycles: int = 0
    first_divergence: dict[str, Any] | None = None
    end: str = ""
    config_source: str = "recorded"
    notes: list[str] = field(default_factory=list)

    @property
    def exact(self) -> bool:
        return self.first_divergence is None and self.cycles > 0


def recorded_config(path: Source) -> tuple[RigConfig, dict[str, dict[str, str]]]:
    """The config a run ran with and its metadata; :class:`NotARun` if it is no run."""
    run = as_run(path)
    return run.config, run.head.metadata


def replay_cycles(
    path: Source,
    cfg: RigConfig,
    progress: Callable[[int], None] | None = None,
) -> Iterator[ReplayedCycle]:
    """Feed the log through a fresh ControlCycle; yield each cycle, both sides."""
    run = as_run(path)
    if not run.config.log.raw:
        raise ValueError(
            f"{run.path}: written with log.raw = false; re-execution needs the bytes the "
            "daemon received: set [log] raw = true for runs you want to replay"
        )
    start = run.head.metadata.get("rigd", {}).get("start_wall_ns")
    wall0 = int(start) if start else None
    scan = McapScan(run.parts, topics=TOPICS)
    cycle = ControlCycle(cfg)
    rx: list[tuple[int, bytes]] = []
    tx: bytes | None = None
    inputs = RunInputs()
    exact_late: dict[int, int] = {}  # late cycles' lateness, to the ns
    index = 0
    for topic, log_time, data in scan:
        msg = orjson.loads(data)
        if topic == "/rigd/rx":
            rx.append((log_time - (wall0 or 0), base64.b64decode(msg["data"])))
        elif topic == "/rigd/tx":
            tx = base64.b64decode(msg["data"])
        elif topic == "/rigd/event" and msg.get("kind") == "input":
            inputs = RunInputs.from_event(msg)
        elif topic == "/rigd/event" and msg.get("kind") == "late":
            exact_late[msg["cycle"]] = msg["late_ns"]
        elif topic == "/rigd/cycle":
            t_ns = log_time - wall0 if wall0 is not None else round(msg["t"] * NS)
            late_ns = exact_late.pop(index, round(msg["late"] * NS))
            inp = CycleInput(t_ns=t_ns, late_ns=late_ns, rx=rx, run=inputs)
            out = cycle.step(inp)
            yield ReplayedCycle(index, msg, tx, compact_cycle(out.record), out.tx)
            rx, tx = [], None
            index += 1
            if progress is not None and index % 5000 == 0:
                progress(5000)


def verify(
    path: Source, cfg: RigConfig | None = None, progress: Callable[[int], None] | None = None
) -> VerifyResult:
    """Compare every replayed command and state with the recorded ones."""
    run = as_run(path)
    result = VerifyResult(config_source="recorded" if cfg is None else "override")
    newer: set[str] = set()
    for rc in replay_cycles(run, cfg or run.config, progress):
        result.cycles += 1
        same_tx = rc.recorded_tx is None or rc.recorded_tx == rc.replayed_tx
        if same_tx and rc.recorded == rc.replayed:
            continue
        # A field this rigd records and the log's does not (it was written before the
        # field existed) is no divergence: every field the log has must match.
        newer.update(k for k in rc.replayed if k not in rc.recorded)
        diff = {
            k: {"recorded": rc.recorded.get(k), "replayed": rc.replayed.get(k)}
            for k in rc.replayed
            if k in rc.recorded and rc.recorded[k] != rc.replayed[k]
        }
        diff.update(
            {
                k: {"recorded": rc.recorded[k], "replayed": None}
                for k in rc.recorded.keys() - rc.replayed.keys()
            }
        )
        if same_tx and not diff:
            continue
        if not same_tx:
            diff["command"] = {"recorded": _hex(rc.recorded_tx), "replayed": _hex(rc.replayed_tx)}
        result.first_divergence = {"cycle": rc.index, "t": rc.recorded["t"], "differs": diff}
        break
    if newer:
        result.notes.append(f"fields the log predates, not compared: {', '.join(sorted(newer))}")
    if result.cycles == 0:
        result.notes.append("no cycles in the log")
    return result


def _hex(data: bytes | None) -> str | None:
    return None if data is None else data.hex(" ")


def what_if(
    path: Source, other: RigConfig, progress: Callable[[int], None] | None = None
) -> list[tuple[float, float, float, str]]:
    """(t, recorded u, what-if u, what-if state) per cycle: open loop."""
    return [
        (rc.recorded["t"], rc.recorded["u"], rc.replayed["u"], rc.replayed["state"])
        for rc in replay_cycles(path, other, progress)
    ]
