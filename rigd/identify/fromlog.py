"""Take the identification data out of a run's log."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import orjson

from ..replay.mcapscan import McapScan
from .freeswing import Swing


def free_swing(path: Path) -> Swing:
    """The disarmed swing after a ``release``: one sample per distinct frame, timed
    at its arrival (cycle time less frame age)."""
    scan = McapScan(path, ["/rigd/cycle", "/rigd/event"])
    released = False
    last_seq, t, th = None, [], []
    for topic, _, data in scan:
        msg = orjson.loads(data)
        if topic == "/rigd/event":
            released = released or (msg.get("kind") == "state" and msg.get("event") == "release")
            continue
        if not released or msg["state"] != "DONE" or msg["theta"] is None:
            continue
        if msg["frame_seq"] == last_seq:
            continue
        last_seq = msg["frame_seq"]
        t.append(msg["t"] - msg["frame_age"])
        th.append(msg["theta"])
    if len(t) < 50:
        raise ValueError(f"{path}: no free swing in this log (run `rigd experiment free-swing`)")
    ta = np.asarray(t, dtype=np.float64)
    order = np.argsort(ta)
    return Swing(ta[order] - ta[order][0], np.asarray(th, dtype=np.float64)[order])
