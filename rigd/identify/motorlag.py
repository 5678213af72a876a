"""Identify the motor's first-order lag from a log of setpoint steps.

With the beam model known (J, k_v, k_a from a free swing; m·g·l_m and
F_max·l_T from the scale and a staircase), the only unknown between the logged
throttle command and the logged angle is the motor: ``τ·u̇_m = u − u_m``. Each
step's first ``window_s`` is simulated from its measured start (angle, rate,
and the motor at the throttle held before the step) on the logged commands,
and τ is the least-squares fit over all steps at once. The step windows are
simulated side by side, one column each, with the tuner's vectorised RK4.

The model has one τ for steps up and steps down, so τ is fitted to each
direction alone too. Where they disagree by more than their errors, something
the model leaves out is in the angle, the same in every step of a direction,
which no fit's standard error owns up to: on drawn stands it was the
accelerometer at its radius, read through the device's fusion (up 42, down 19 ms
for a true 28). The reported error then includes the two estimates' spread (the
standard error of their mean, as a random-effects pooling does), and says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import orjson
from scipy.optimize import least_squares

from rigd.config import ModelConfig
from rigd.core.beam import lag_terms, lagged
from rigd.devicecheck.clock import mcu_seconds
from rigd.identify._errors import inflation
from rigd.replay.logfile import Source, as_run
from rigd.replay.mcapscan import McapScan
from rigd.tune.batch import Arr, BeamModel, per_inertia, step_plant

H_S = 0.001  # plant step
HOLD_CYCLES = 20  # a step must follow this many cycles of holding (the motor's start)


def beam(
    j_kgm2: float,
    mgl_nm: float,
    thrust_nm: float,
    k_v: float,
    k_a: float,
    thrust_k: float | None = None,
) -> BeamModel:
    """The known beam, as the one-column model the vectorised RK4 takes (the logged
    command is a throttle: the thrust is the curve's of the motor's state)."""
    j, mgl, thrust, kv, ka, tau = (
        np.array([x], dtype=np.float64) for x in (j_kgm2, mgl_nm, thrust_nm, k_v, k_a, 0.0)
    )
    k = None if thrust_k is None else np.array([thrust_k])
    return BeamModel(j, mgl, thrust, kv, ka, tau, k)


def known_beam(model: ModelConfig) -> BeamModel:
    """[model]'s beam, as the fit takes it; a free swing must have given its J,
    k_v and k_a (ValueError, naming them, if not)."""
    if model.j_kgm2 is None or model.k_v is None or model.k_a is None:
        raise ValueError("steps need j_kgm2, k_v, k_a (a free swing first)")
    mgl_nm, thrust_nm = model.mass_kg * model.g_m_s2 * model.l_m_m, model.f_max_n * model.l_t_m
    return beam(model.j_kgm2, mgl_nm, thrust_nm, model.k_v, model.k_a, model.curve_k)


@dataclass
class StepWindow:
    t_cmd: Arr  # command times, s from the step
    u_cmd: Arr  # throttle commanded from each time on
    t_meas: Arr  # frame times (sampled, on the host's clock), s from the step
    theta: Arr  # measured angle, rad
    u_before: float  # the throttle held just before the step (the motor's start)
    up: bool = True  # a step to a higher setpoint
    link_spread_s: float = 0.0  # how much the frames' way to the host varied (p1–p99)


def _unusable(cycles: list[dict[str, Any]], start: int, inside: int, window_s: float) -> str:
    """Why a step window cannot be fitted: it must start from a hold in RUN and see
    every command and frame on time (a host stall leaves the device on an old
    command the log does not show). Empty when it is usable."""
    if cycles[start]["state"] != "RUN":
        return "not in RUN"  # the landing's ramp to rest
    held = cycles[max(0, start - HOLD_CYCLES) : start]
    if len(held) < HOLD_CYCLES or any(c["state"] != "RUN" for c in held):
        return "not from a hold"
    span = cycles[start : start + inside]
    if not span or span[-1]["t"] - span[0]["t"] < 0.9 * window_s:
        return "cut short"
    period = (span[-1]["t"] - span[0]["t"]) / max(1, len(span) - 1)
    if any(c["late"] > 0.5 * period or c["frame_age"] > 3 * period for c in held + span):
        return "host stall"
    return ""


def _frame_clock(cycles: list[dict[str, Any]]) -> float:
    """Give each cycle with a frame ``t_frame``: when its frame was sampled, on the
    host's clock, from the MCU's time stamp. The host's arrival times carry the
    link's wait (a USB-CDC frame, the host's latency: 0.1–1.3 ms), which a fit
    takes for motor lag; the MCU's clock mapped onto the earliest arrivals (a line
    through them: the two clocks' offset and drift) does not. Returns how much the
    wait varied, p1 to p99: the commands' way to the device is not in the log,
    and it is about as long."""
    have = [c for c in cycles if c["theta"] is not None]
    if len(have) < 10:
        for c in have:
            c["t_frame"] = c["t"] - c["frame_age"]
        return 0.0
    arrival = np.array([c["t"] - c["frame_age"] for c in have])
    mcu_s = mcu_seconds([c["frame_us"] for c in have])
    drift, offset = np.polyfit(mcu_s - mcu_s[0], arrival, 1)
    wait = arrival - (offset + drift * (mcu_s - mcu_s[0]))
    earliest, latest = np.quantile(wait, [0.01, 0.99])
    for c, t in zip(have, arrival - (wait - earliest), strict=True):
        c["t_frame"] = float(t)
    return float(latest - earliest)


def _segment(
    cycles: list[dict[str, Any]],
    start: int,
    stop: int,
    window_s: float,
    up: bool,
    link_spread: float,
) -> StepWindow | str:
    t0 = cycles[start]["t"]
    inside = [c for c in cycles[start:stop] if c["t"] - t0 <= window_s and c["state"] == "RUN"]
    why = _unusable(cycles, start, len(inside), window_s)
    if why:
        return why
    frames: dict[int, tuple[float, float]] = {}
    for c in cycles[start - 8 : start + len(inside)]:
        if c["theta"] is not None:
            frames.setdefault(c["frame_seq"], (c["t_frame"] - t0, c["theta"]))
    ordered = np.array(sorted(frames.values()), dtype=np.float64).reshape(-1, 2)
    return StepWindow(
        np.array([c["t"] - t0 for c in inside]),
        np.array([c["u"] for c in inside]),
        ordered[:, 0],
        ordered[:, 1],
        float(np.mean([c["u"] for c in cycles[start - HOLD_CYCLES : start]])),
        up,
        link_spread,
    )


def step_windows(
    path: Source, window_s: float = 0.6, min_deg: float = 10.0
) -> tuple[list[StepWindow], dict[str, int]]:
    """The first ``window_s`` after each setpoint step of at least ``min_deg`` in
    RUN, and how many steps were left out, by reason."""
    cycles: list[dict[str, Any]] = []
    starts: list[tuple[int, bool]] = []  # (cycle, upwards)
    for topic, _, data in McapScan(as_run(path).parts, ["/rigd/cycle", "/rigd/event"]):
        msg = orjson.loads(data)
        if topic == "/rigd/cycle":
            cycles.append(msg)
        elif msg.get("kind") == "setpoint" and abs(msg["target"] - msg["from"]) >= math.radians(
            min_deg
        ):
            # every cycle is logged, from cycle 0
            starts.append((msg["cycle"], msg["target"] > msg["from"]))
    link_spread = _frame_clock(cycles)
    bounds = [*(c for c, _ in starts[1:]), len(cycles)]
    windows: list[StepWindow] = []
    skipped: dict[str, int] = {}
    for (a, up), b in zip(starts, bounds, strict=True):
        w = _segment(cycles, a, b, window_s, up, link_spread)
        if isinstance(w, str):
            skipped[w] = skipped.get(w, 0) + 1
        else:
            windows.append(w)
    if not windows:
        raise ValueError(f"{path}: no usable setpoint steps in RUN ({skipped or 'none'})")
    return windows, skipped


def _start(w: StepWindow) -> tuple[float, float]:
    """Angle and rate at the step, from a line through the frames around it."""
    near = np.abs(w.t_meas) <= 0.02
    slope, icpt = np.polyfit(w.t_meas[near], w.theta[near], 1)
    return float(icpt), float(slope)


def simulate(
    plant: BeamModel, windows: list[StepWindow], tau_s: float, y0: Arr, sensor_lag_s: float = 0.0
) -> list[Arr]:
    """θ as the device reports it (``sensor_lag_s`` behind the beam) at each
    window's frame times, from its start ``y0[k] = (θ, θ̇)``, every window one
    column of one integration."""
    n = len(windows)
    t_end = max(float(w.t_meas[-1]) for w in windows)
    steps = math.ceil(t_end / H_S) + 1
    grid = np.arange(steps) * H_S
    u_cmd = np.empty((steps, n))
    for k, w in enumerate(windows):
        idx = np.clip(np.searchsorted(w.t_cmd, grid, side="right") - 1, 0, None)
        u_cmd[:, k] = np.where(grid >= w.t_cmd[0], w.u_cmd[idx], w.u_before)
    theta, omega = y0[:, 0].copy(), y0[:, 1].copy()
    u_m = np.array([w.u_before for w in windows])
    out = np.empty((steps, n))
    decay_half = np.full(n, math.exp(-0.5 * H_S / max(tau_s, 1e-6)))
    accel = per_inertia(plant)
    lag = lag_terms(sensor_lag_s, H_S) if sensor_lag_s > 0 else None
    seen = theta - omega * sensor_lag_s  # a lag's output behind a steady ramp
    for k in range(steps):
        out[k] = theta if lag is None else seen
        before = theta
        theta, omega, u_m = step_plant(accel, theta, omega, u_m, u_cmd[k], decay_half, H_S)
        if lag is not None:
            seen = lagged(seen, before, theta, *lag)
    return [np.interp(w.t_meas, grid, out[:, k]) for k, w in enumerate(windows)]


def _fit(plant: BeamModel, windows: list[StepWindow], sensor_lag_s: float) -> dict[str, Any]:
    """τ by least squares over ``windows`` (each window's start angle and rate
    fitted with it: a frame is too coarse to give them), its standard error and
    the fit quality."""
    frames = [w.t_meas >= 0 for w in windows]
    used = np.concatenate([w.theta[m] for w, m in zip(windows, frames, strict=True)])
    y0 = np.array([_start(w) for w in windows])

    def residual(x: Arr) -> Arr:
        sim = simulate(plant, windows, float(x[0]), x[1:].reshape(-1, 2), sensor_lag_s)
        return np.concatenate(
            [(s - w.theta)[m] for s, w, m in zip(sim, windows, frames, strict=True)]
        )

    span = np.array([0.05, 2.0])  # how far the fit may move each start (rad, rad/s)
    x0 = np.r_[0.05, y0.ravel()]
    lo, hi = np.r_[0.001, (y0 - span).ravel()], np.r_[0.5, (y0 + span).ravel()]
    scale = np.r_[0.05, np.tile([0.01, 0.1], len(windows))]
    fit = least_squares(residual, x0, bounds=(lo, hi), x_scale=scale)
    r = fit.fun
    dof = max(1, len(r) - len(x0))
    cov = np.linalg.pinv(fit.jac.T @ fit.jac) * float(r @ r) / dof
    runs = np.split(r, np.cumsum([int(np.count_nonzero(m)) for m in frames])[:-1])
    cov *= inflation(*runs) ** 2  # one run per step window
    r2 = 1 - float(r @ r) / float(np.sum((used - used.mean()) ** 2))
    return {
        "motor_tau_s": float(fit.x[0]),
        "motor_tau_sigma": float(math.sqrt(abs(cov[0, 0]))),
        "rms_rad": float(np.sqrt(np.mean(r**2))),
        "r2": r2,
        "steps": len(windows),
        "samples": int(used.size),
        "y0": fit.x[1:].reshape(-1, 2),
    }


def identify(
    plant: BeamModel, windows: list[StepWindow], sensor_lag_s: float = 0.0
) -> dict[str, Any]:
    """τ over every window (:func:`_fit`), the device's attitude ``sensor_lag_s``
    behind the beam, and over the steps up and the steps down alone.
    ``motor_tau_sigma`` includes the directions' disagreement beyond their
    own errors (``direction_spread_s``, 0 when they agree or one is missing) and
    the link's unseen half (``link_s``, :func:`_frame_clock`)."""
    res = _fit(plant, windows, sensor_lag_s)
    res["sensor_lag_s"] = sensor_lag_s
    ups = [w for w in windows if w.up]
    downs = [w for w in windows if not w.up]
    res["direction_spread_s"] = 0.0
    if ups and downs:
        up, down = _fit(plant, ups, sensor_lag_s), _fit(plant, downs, sensor_lag_s)
        res["motor_tau_up_s"], res["motor_tau_down_s"] = up["motor_tau_s"], down["motor_tau_s"]
        gap = up["motor_tau_s"] - down["motor_tau_s"]
        # the between-directions variance beyond what their own errors explain
        # (DerSimonian–Laird's, for two estimates), as the mean's standard error
        excess = gap**2 - up["motor_tau_sigma"] ** 2 - down["motor_tau_sigma"] ** 2
        res["direction_spread_s"] = 0.5 * math.sqrt(max(0.0, excess))
        res["motor_tau_sigma"] = math.hypot(res["motor_tau_sigma"], res["direction_spread_s"])
    # the commands' way to the device, which the log does not show, is in τ: as
    # uncertain as the frames' way varied (half of it, one σ)
    res["link_s"] = max(w.link_spread_s for w in windows)
    res["motor_tau_sigma"] = math.hypot(res["motor_tau_sigma"], 0.5 * res["link_s"])
    return res


def plot(plant: BeamModel, windows: list[StepWindow], res: dict[str, Any], out: Any) -> None:
    """Each step's measured angle against the model with the fitted lag."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sim = simulate(plant, windows, res["motor_tau_s"], res["y0"], res["sensor_lag_s"])
    fig, ax = plt.subplots(figsize=(10, 5), layout="constrained")
    for k, (w, s) in enumerate(zip(windows, sim, strict=True)):
        ax.plot(w.t_meas, np.degrees(w.theta), ".", ms=2, color=f"C{k % 10}")
        ax.plot(w.t_meas, np.degrees(s), lw=1, color=f"C{k % 10}")
    ax.set_xlim(left=-0.02)
    ax.set_xlabel("time since the step (s)")
    ax.set_ylabel("angle (°)")
    ax.set_title(
        f"steps: measured (dots) against the model with τ = {res['motor_tau_s'] * 1e3:.1f} ms "
        f"(lines), RMS {math.degrees(res['rms_rad']):.2f}°",
        loc="left",
        fontsize=10,
    )
    ax.grid(alpha=0.3)
    fig.savefig(out, dpi=110)
    plt.close(fig)
