"""Take the identification data out of a run's log."""

from __future__ import annotations

import numpy as np
import orjson

from rigd.core.protocol import us_elapsed
from rigd.identify.freeswing import Swing
from rigd.replay.logfile import Source, as_run
from rigd.replay.mcapscan import McapScan


def _unwrapped_s(mcu_us: int, previous_s: float | None) -> float:
    """MCU microseconds (uint32, wrapping every 71.6 min) as seconds after ``previous_s``."""
    if previous_s is None:
        return mcu_us * 1e-6
    prev_us = round(previous_s * 1e6)
    return (prev_us + us_elapsed(mcu_us, prev_us)) * 1e-6


def free_swing(path: Source) -> Swing:
    """The disarmed swing after a ``release``: one sample per distinct frame, timed
    by the MCU's clock (a host stall delays arrivals, not the sensor), or at its
    arrival (cycle time less frame age) in logs from before rigd recorded it."""
    scan = McapScan(as_run(path).parts, ["/rigd/cycle", "/rigd/event"])
    released = False
    last_seq = None
    t: list[float] = []
    th: list[float] = []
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
        mcu_us = msg.get("frame_us")
        if mcu_us is not None:
            t.append(_unwrapped_s(mcu_us, t[-1] if t else None))
        else:
            t.append(msg["t"] - msg["frame_age"])
        th.append(msg["theta"])
    if len(t) < 50:
        raise ValueError(f"{path}: no free swing in this log (run `rigd experiment free-swing`)")
    ta = np.asarray(t, dtype=np.float64)
    order = np.argsort(ta)
    return Swing(ta[order] - ta[order][0], np.asarray(th, dtype=np.float64)[order])
