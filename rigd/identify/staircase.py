"""Identify the static hover map from a staircase: the thrust curve and the hover gain.

At rest at angle θ the thrust balances gravity: ``F_max·l_T·f(u) = m·g·l_m·sin θ``
with the propeller's curve ``f(u) = (1 − k)·u + k·u²`` (rigd.core.beam), so the
throttle held at each plateau is ``u = f⁻¹(K·sin θ)``, K the share of full thrust
that holds 90°, ``m·g·l_m / (F_max·l_T)``. Each plateau gives thrust at one
throttle; K and k are fitted to the plateaus' mean throttles by least squares
(the throttle is what is noisy: the angle's mean is the PID's target). A linear
fit ``u ≈ u0 + K·sin θ``, the seed's Ks with whatever the motor needs to start
turning, is kept beside it: it is the feed-forward gain for a rig without a
model, and its u0 says whether the curve's zero offset holds.

Each plateau's throttle is known to a few parts in 10⁵, so the residuals alone
give K and k errors of a few hundredths of a percent. Their bias is the angle's:
the PID holds the *measured* angle at its target, and the device's attitude at
rest is off the true one by its own static error (a fusion's gate under the
propeller's vibration, a gyro bias the filter leaves) and by the frame's
resolution (ORIENT8's steps of 1/127). Six plateaus cannot tell such an error,
smooth in the throttle, from the curve, so the fit's residuals do not show it.
Its share of the errors is added to theirs (GUM's type B beside type A): each
plateau's angle is taken as off by an independent ``angle_sigma_rad``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt
import orjson

from rigd.core.beam import slope, throttle_for
from rigd.core.protocol import ORIENT8_SCALE
from rigd.replay.logfile import Source, as_run
from rigd.replay.mcapscan import McapScan

# The attitude's static error at rest, before the frame's resolution. The drawn
# devices' (rigd.sim.population: their fusion, gate, vibration and bias) held
# their plateaus within 0.08° of the true angle on ORIENT16, bar one stand whose
# gate rectified its vibration (0.7°, which its residuals showed). A datasheet
# MPU6050 (cross-axis sensitivity ±2 %) can do worse: --angle-sigma-deg says so.
ATTITUDE_SIGMA_DEG = 0.1
# A matrix element in ORIENT8 steps by 1/127, so the angle from two of them is off
# by a uniform error of about that width: its standard deviation is width/√12.
ORIENT8_SIGMA_RAD = 1.0 / ORIENT8_SCALE / math.sqrt(12.0)


def angle_sigma_rad(path: Source, attitude_sigma_deg: float = ATTITUDE_SIGMA_DEG) -> float:
    """The error of one plateau's measured angle: the device's attitude at rest and,
    on ORIENT8, the frame's resolution (the log's frame type)."""
    resolution = ORIENT8_SIGMA_RAD if as_run(path).config.serial.frame_type == "orient8" else 0.0
    return math.hypot(math.radians(attitude_sigma_deg), resolution)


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


def identify(
    points: list[tuple[float, float, int]],
    angle_sigma: float = math.radians(ATTITUDE_SIGMA_DEG),
) -> dict[str, Any]:
    """The linear fit's hover gain and u0, and the curve's K and k, each with its
    standard error: the residuals' and, added to it, each plateau's angle off by
    ``angle_sigma`` (rad; :func:`angle_sigma_rad` of the log)."""
    if len(points) < 3:
        raise ValueError("fewer than three settled plateaus: run `rigd experiment staircase`")
    s = np.array([p[0] for p in points])
    u = np.array([p[1] for p in points])
    (k, u0), cov = np.polyfit(s, u, 1, cov=True)
    cos = np.sqrt(np.clip(1.0 - s * s, 0.0, None))
    cov = cov + _angle_cov(np.stack([s, np.ones_like(s)], axis=1), k * cos * angle_sigma)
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
        **_curve(s, u, cos * angle_sigma),
    }


def _angle_cov(jac: npt.NDArray[np.float64], du: npt.NDArray[np.float64]) -> Any:
    """The parameters' covariance from independent errors ``du`` in each point's
    modelled throttle (the angle's, through the fit's slope): the least-squares
    solution moves by (JᵀJ)⁻¹Jᵀ·δu."""
    gain = np.linalg.pinv(jac.T @ jac) @ jac.T
    return gain @ np.diag(du * du) @ gain.T


def _curve(
    s: npt.NDArray[np.float64], u: npt.NDArray[np.float64], ds: npt.NDArray[np.float64]
) -> dict[str, Any]:
    """K and k of ``u = f⁻¹(K·s)`` by least squares in u, from the linear start
    ``s = b·u + c·u²`` (K = 1/(b + c), k = c/(b + c)). The curve is kept where its
    k differs from 0 by more than twice its standard error; else the propeller is
    taken as linear and K refitted with k = 0. On a stand whose hover throttles
    are few and low (the seed's beam holds 90° at 0.097) the curvature is weak and
    K, extrapolated to full throttle, comes out with a 3 % error the linear model
    does not have (0.3 %). ``ds`` is each plateau's error in sin θ."""
    (b, c), *_ = np.linalg.lstsq(np.stack([u, u * u], axis=1), s, rcond=None)
    start = 1.0 / (b + c), min(0.9, max(-0.5, c / (b + c)))
    curve = _fit(s, u, ds, start)
    significant = abs(curve["thrust_k"]) > 2.0 * curve["thrust_k_sigma"]
    chosen = curve if significant else _fit(s, u, ds, (start[0],))
    return {
        **chosen,
        "curve_significant": significant,
        "curve_k": curve["thrust_k"],
        "curve_k_sigma": curve["thrust_k_sigma"],
    }


def _fit(
    s: npt.NDArray[np.float64],
    u: npt.NDArray[np.float64],
    ds: npt.NDArray[np.float64],
    start: tuple[float, ...],
) -> dict[str, float]:
    """The least-squares fit from ``start``: (K, k), or (K,) with k = 0; standard
    errors from the residuals and from ``ds``, each plateau's error in sin θ."""
    from scipy.optimize import least_squares  # the tune extra's, as the free swing's

    def residual(x: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        share = np.asarray(x[0] * s, dtype=np.float64)
        k = float(x[1]) if len(x) > 1 else None
        return throttle_for(k, share, np.sqrt) - u

    lo, hi = [1e-6, -1.0][: len(start)], [10.0, 0.99][: len(start)]
    fit = least_squares(residual, start, bounds=(lo, hi))
    sigma2 = float(np.sum(fit.fun**2)) / max(1, len(s) - len(start))
    cov = sigma2 * np.linalg.pinv(fit.jac.T @ fit.jac)
    cov = cov + _angle_cov(fit.jac, _slope(fit.x, s) * ds)
    k, k_sigma = (float(fit.x[1]), math.sqrt(cov[1, 1])) if len(start) > 1 else (0.0, 0.0)
    return {
        "hover_share": float(fit.x[0]),
        "hover_share_sigma": math.sqrt(cov[0, 0]),
        "thrust_k": k,
        "thrust_k_sigma": k_sigma,
        "curve_rms": math.sqrt(float(np.mean(fit.fun**2))),
    }


def _slope(x: npt.NDArray[np.float64], s: npt.NDArray[np.float64]) -> Any:
    """∂u/∂(sin θ) of the fitted curve at each plateau: K/f′(u)."""
    k = float(x[1]) if len(x) > 1 else 0.0
    u = throttle_for(k, np.asarray(x[0] * s, dtype=np.float64), np.sqrt)
    return x[0] / slope(k, u)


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
    ax.plot(
        line,
        throttle_for(res["thrust_k"], np.clip(res["hover_share"] * line, 0.0, None), np.sqrt),
        color="#1f77b4",
        linestyle="--",
        label=f"f⁻¹(K·sin θ): K = {res['hover_share']:.5f}, k = {res['thrust_k']:.3f}",
    )
    ax.set_xlabel("sin θ")
    ax.set_ylabel("mean throttle u")
    ax.set_title(f"staircase: hover map, R² {res['r2']:.5f}", loc="left", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.savefig(out, dpi=110)
    plt.close(fig)
