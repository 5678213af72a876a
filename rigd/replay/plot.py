"""``rigd replay --plot run.png``: one figure, readable at a glance on a laptop.

Left, on one time axis: angle and setpoint with the states as coloured bands
and faults as red lines; throttle with its P, I, D and FF parts; frame age and
loop lateness. Right: the step responses, offset-corrected, with their metrics
written on the panel.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from rigd.replay.summary import Summary

STATE_COLOURS = {
    "WAIT": "#eeeeee",
    "LOCKED": "#f0e0e0",
    "CALIBRATE": "#dde8f5",
    "HAND_LIFT": "#e8ddf5",
    "ARMING": "#fff1c9",
    "LIFT": "#ffe3b3",
    "RUN": "#e3f5dd",
    "LANDING": "#d8efe9",
    "DONE": "#eeeeee",
    "FAULT": "#f8d0d0",
}


def _deg(x: float | None) -> float:
    return math.nan if x is None else math.degrees(x)


def _num(x: float | None) -> float:
    return math.nan if x is None else x


def plot(s: Summary, d: dict[str, Any], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = s.series.rows
    t = [r[0] for r in rows]
    fig = plt.figure(figsize=(15, 9), layout="constrained")
    grid = fig.add_gridspec(3, 3)
    ax_angle = fig.add_subplot(grid[0, :2])
    ax_u = fig.add_subplot(grid[1, :2], sharex=ax_angle)
    ax_t = fig.add_subplot(grid[2, :2], sharex=ax_angle)
    for ax in (ax_angle, ax_u, ax_t):
        for name, a, b in s.states:
            ax.axvspan(a, b, color=STATE_COLOURS.get(name, "#ffffff"), lw=0)
        for fault in s.faults:
            ax.axvline(fault["t"], color="#c00000", lw=1.5)
        ax.grid(alpha=0.3)
    _angle_panel(ax_angle, s, t, rows)
    ax_angle.set_title(
        f"rigd run {d['header']['start_utc']} — {d['header']['ended']}", fontsize=10, loc="left"
    )
    _throttle_panel(ax_u, t, rows)
    ax_t.plot(t, [_num(r[8]) * 1e3 for r in rows], label="frame age", color="#1f77b4", lw=0.8)
    ax_t.plot(t, [_num(r[9]) * 1e3 for r in rows], label="loop lateness", color="#d62728", lw=0.8)
    ax_t.set_ylabel("ms")
    ax_t.set_xlabel("time since start (s)")
    ax_t.legend(loc="upper right", fontsize=8)
    _step_panel(fig.add_subplot(grid[:, 2]), s)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def _angle_panel(ax: Any, s: Summary, t: list[float], rows: list[Any]) -> None:
    """Angle and setpoint, the states named where there is room, the faults marked."""
    ax.plot(t, [_deg(r[1]) for r in rows], label="angle θ", color="#1f4e9c", lw=1.2)
    ax.plot(t, [_deg(r[2]) for r in rows], label="setpoint", color="#e07b00", lw=1.0, ls="--")
    span = max(1e-9, (t[-1] - t[0]) if t else 1)
    for name, a, b in s.states:
        if b - a > 0.04 * span:
            ax.text(
                (a + b) / 2,
                0.98,
                name,
                transform=ax.get_xaxis_transform(),
                ha="center",
                va="top",
                fontsize=8,
                color="#555555",
            )
    for fault in s.faults:
        ax.text(
            fault["t"],
            0.5,
            f" FAULT {fault['code']}",
            color="#c00000",
            transform=ax.get_xaxis_transform(),
            fontsize=9,
            va="center",
        )
    ax.set_ylabel("angle (°)")
    ax.legend(loc="lower right", fontsize=8)


def _throttle_panel(ax: Any, t: list[float], rows: list[Any]) -> None:
    """The throttle and the PID's terms (P, I, D, feed-forward)."""
    terms = [
        ("u", "black"),
        ("P", "#1f77b4"),
        ("I", "#2ca02c"),
        ("D", "#d62728"),
        ("FF", "#9467bd"),
    ]
    for k, (label, colour) in enumerate(terms, start=3):
        ax.plot(
            t,
            [_num(r[k]) for r in rows],
            label=label,
            color=colour,
            lw=1.2 if label == "u" else 0.8,
        )
    ax.set_ylabel("throttle (0…1)")
    ax.legend(loc="upper right", fontsize=8, ncol=5)


def _step_panel(ax: Any, s: Summary) -> None:
    ax.set_title("step responses (offset-corrected)", fontsize=10, loc="left")
    ax.grid(alpha=0.3)
    ax.set_xlabel("time since step (s)")
    ax.set_ylabel("fraction of the step")
    ax.axhline(1.0, color="grey", lw=0.8)
    ax.axhspan(0.98, 1.02, color="#e3f5dd")
    text = []
    for k, (metrics, series) in enumerate(zip(s.steps, s.step_series, strict=False), 1):
        span = math.radians(metrics["target_deg"] - metrics["from_deg"])
        theta0 = math.radians(metrics["from_deg"])
        ax.plot(
            [x for x, _ in series],
            [(y - theta0) / span for _, y in series],
            lw=1,
            label=f"{k}: {metrics['from_deg']:.0f}°→{metrics['target_deg']:.0f}°"
            + (" (landing)" if metrics["landing"] else ""),
        )
        rise, settle = metrics["rise_time_s"], metrics["settling_time_s"]
        text.append(
            f"{k}: rise {_fmt(rise)} s, settle {_fmt(settle)} s, "
            f"OS {metrics['overshoot_pct']:.1f} %, "
            f"ess {_fmt(metrics['steady_state_error_deg'])}°"
        )
    if text:
        ax.legend(loc="center right", fontsize=8)
        ax.text(
            0.98,
            0.02,
            "\n".join(text[:12]),
            transform=ax.transAxes,
            fontsize=8,
            va="bottom",
            ha="right",
            family="monospace",
            bbox={"facecolor": "white", "alpha": 0.85, "edgecolor": "#cccccc"},
        )
    else:
        ax.text(0.5, 0.5, "no setpoint steps", transform=ax.transAxes, ha="center")


def _fmt(x: float | None) -> str:
    return "—" if x is None else f"{x:.3f}"


def plot_what_if(rows: list[tuple[float, float, float, str]], out: Path) -> None:
    """Recorded throttle against what another config would have commanded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    step = max(1, len(rows) // 20_000)
    fig, ax = plt.subplots(figsize=(12, 4.5), layout="constrained")
    ax.plot(
        [r[0] for r in rows[::step]],
        [r[1] for r in rows[::step]],
        label="recorded u",
        color="black",
        lw=1,
    )
    ax.plot(
        [r[0] for r in rows[::step]],
        [r[2] for r in rows[::step]],
        label="what-if u",
        color="#d62728",
        lw=1,
    )
    ax.set_title(
        "WHAT-IF, open loop: the commands the other config would have sent for the "
        "same frames (the rig reacted to the recorded ones)",
        fontsize=10,
        loc="left",
    )
    ax.set_xlabel("time since start (s)")
    ax.set_ylabel("throttle (0…1)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right")
    fig.savefig(out, dpi=110)
    plt.close(fig)
