"""Identify the static hover map from a staircase: ``u(θ) ≈ u0 + K·sin θ``.

At rest at angle θ the thrust balances gravity: ``F_max·l_T·u = m·g·l_m·sin θ``
(plus whatever the motor needs to start turning, u0). K is therefore the
feed-forward gain ``m·g·l_m / (F_max·l_T)`` (the seed's Ks).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import orjson

from rigd.replay.logfile import Source, as_run
from rigd.replay.mcapscan import McapScan


def plateaus(path: Source, settle_fraction: float = 0.6) -> list[tuple[float, float, int]]:
    """(mean sin θ, mean u, samples) over the settled part of each held angle."""
    scan = McapScan(as_run(path).parts, ["/rigd/cycle", "/rigd/event"])
    segments: list[list[tuple[float, float]]] = []
    current: list[tuple[float, float]] | None = None
    for topic, _, data in scan:
        msg = orjson.loads(data)
        if topic == "/rigd/event":
            if msg.get("kind") == "setpoint" and msg["target"] > 0:
                current = []
                segments.append(current)
            continue
        if current is not None and msg["state"] == "RUN" and msg["theta"] is not None:
            current.append((math.sin(msg["theta"]), msg["u"]))
    out = []
    for seg in segments:
        settled = seg[int(len(seg) * settle_fraction) :]
        if len(settled) >= 20:
            s, u = np.asarray(settled).T
            out.append((float(s.mean()), float(u.mean()), len(settled)))
    return out


def identify(points: list[tuple[float, float, int]]) -> dict[str, Any]:
    if len(points) < 3:
        raise ValueError("fewer than three settled plateaus: run `rigd experiment staircase`")
    s = np.array([p[0] for p in points])
    u = np.array([p[1] for p in points])
    (k, u0), cov = np.polyfit(s, u, 1, cov=True)
    resid = u - (u0 + k * s)
    r2 = 1 - float(np.sum(resid**2) / np.sum((u - u.mean()) ** 2))
    return {
        "hover_gain": float(k),
        "hover_gain_sigma": float(math.sqrt(cov[0, 0])),
        "u0": float(u0),
        "u0_sigma": float(math.sqrt(cov[1, 1])),
        "r2": r2,
        "rms": float(np.sqrt(np.mean(resid**2))),
        "plateaus": len(points),
    }


def plot(points: list[tuple[float, float, int]], res: dict[str, Any], out: Any) -> None:
    """The settled throttle of each plateau against sin θ, and the fitted line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = np.array([p[0] for p in points])
    u = np.array([p[1] for p in points])
    line = np.linspace(min(0.0, float(s.min())), 1.0, 50)
    fig, ax = plt.subplots(figsize=(7, 4.5), layout="constrained")
    ax.plot(s, u, "o", color="black", label="settled plateaus")
    ax.plot(
        line,
        res["u0"] + res["hover_gain"] * line,
        color="#d62728",
        label=f"u0 + K·sin θ: K = {res['hover_gain']:.5f}, u0 = {res['u0']:.4f}",
    )
    ax.set_xlabel("sin θ")
    ax.set_ylabel("mean throttle u")
    ax.set_title(f"staircase: hover map, R² {res['r2']:.5f}", loc="left", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.savefig(out, dpi=110)
    plt.close(fig)
