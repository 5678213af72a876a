"""Identify the beam from a free swing: the seed's method, and a direct fit.

The swing obeys ``J·θ̈ = −m·g·l_m·sin θ − k_v·θ̇ − k_a·θ̇·|θ̇|`` (motor off).

1. The period gives ``m·g·l_m / J`` (ω0²), after the large-amplitude correction
   ``T = T0·(1 + θ0²/16 + 11·θ0⁴/3072)``; with ``m`` and ``l_m`` measured, J.
2. The seed's envelope method: simulate from the first peak, take the simulated
   peaks, interpolate them with a spline at the measured peak times, minimise
   the sum of squared differences over (k_v, k_a) with a bounded optimiser
   starting from zero.
3. A direct fit of the whole trajectory (phase included, the period from step
   1): least squares over (k_v, k_a, θ(0), θ̇(0)).

Both are reported with their RMS residual and R², and which fits better.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from rigd.core import beam
from rigd.core.beam import Beam
from rigd.identify._errors import inflation

Arr = npt.NDArray[np.float64]
G = 9.81


@dataclass
class Swing:
    t: Arr  # s, from the first peak
    theta: Arr  # rad


@dataclass
class FitResult:
    method: str
    k_v: float
    k_a: float
    k_v_sigma: float
    k_a_sigma: float
    rms_rad: float
    r2: float
    y0: tuple[float, float] = (0.0, 0.0)  # θ, θ̇ the simulation starts from
    w0sq: float = 0.0  # the ω0² it flies (the period's, or its own), and its J
    j_kgm2: float = 0.0
    j_sigma: float = 0.0


def simulate(
    w0sq: float, kv_j: float, ka_j: float, y0: tuple[float, float], t: Arr, h: float = 0.0025
) -> Arr:
    """θ at the times ``t`` (from 0): the beam's RK4 step (rigd.core.beam) in plain
    floats, then linear interpolation. A minute of swing takes tens of milliseconds, where scipy's
    adaptive solvers, calling back into Python, take a good part of a second."""
    n = math.ceil(float(t[-1]) / h) + 1
    out = np.empty(n)
    th, om = y0
    swing = Beam(gravity=w0sq, thrust=0.0, k_v=kv_j, k_a=ka_j, motor_tau_s=0.0)  # motor off
    for k in range(n):
        out[k] = th
        if not -1e3 < om < 1e3:  # diverged (absurd parameters): say so, do not crash
            out[k:] = math.nan
            break
        th, om, _ = beam.step(swing, th, om, 0.0, 0.0, 0.0, h, math.sin)
    y = np.interp(t, np.arange(n) * h, out)
    return np.asarray(np.where(np.isfinite(y), y, 10.0), dtype=np.float64)


def peaks(t: Arr, theta: Arr) -> tuple[Arr, Arr]:
    """The swing's maxima, one per period, with sub-sample times and values.

    Quantised frames (ORIENT8 resolves ≈ 0.45°) make many tiny local maxima, so
    the peaks are looked for at least 0.6 of a rough period apart (the period
    from the upward zero crossings of a Savitzky–Golay-smoothed signal), and
    each is refined by a least-squares parabola over ±0.05 s of raw samples."""
    from scipy.signal import find_peaks, savgol_filter

    dt = float(np.median(np.diff(t)))
    win = max(5, int(0.1 / dt) | 1)
    smooth = savgol_filter(theta, win, 3) if len(theta) > win else theta
    up = np.flatnonzero((smooth[:-1] < 0) & (smooth[1:] >= 0))
    period = float(np.median(np.diff(t[up]))) if len(up) > 2 else 1.0
    idx, _ = find_peaks(
        smooth, distance=max(1, int(0.6 * period / dt)), prominence=math.radians(0.5)
    )
    half = max(2, int(0.05 / dt))
    times, values = [], []
    for i in idx:
        lo, hi = max(0, i - half), min(len(t), i + half + 1)
        if hi - lo < 5:
            continue
        c2, c1, c0 = np.polyfit(t[lo:hi] - t[i], theta[lo:hi], 2)
        if c2 >= 0:
            continue
        tv = -c1 / (2 * c2)
        times.append(t[i] + tv)
        values.append(c0 - c1 * c1 / (4 * c2))
    return np.array(times), np.array(values)


def natural_frequency(t_pk: Arr, a_pk: Arr) -> tuple[float, float]:
    """ω0² and its standard error, from the peak-to-peak periods."""
    periods = np.diff(t_pk)
    amp = 0.5 * (a_pk[1:] + a_pk[:-1])
    t0 = periods / (1 + amp**2 / 16 + 11 * amp**4 / 3072)
    w0 = 2 * math.pi / t0
    w0sq = w0**2
    return float(np.mean(w0sq)), float(np.std(w0sq, ddof=1) / math.sqrt(len(w0sq)))


def _quality(resid: Arr, data: Arr) -> tuple[float, float]:
    rms = float(np.sqrt(np.mean(resid**2)))
    r2 = 1.0 - float(np.sum(resid**2) / np.sum((data - data.mean()) ** 2))
    return rms, r2


def envelope_fit(s: Swing, w0sq: float, j: float) -> FitResult:
    """The seed's method: peaks → spline → bounded minimisation of the RSS from k = 0."""
    from scipy.interpolate import CubicSpline
    from scipy.optimize import minimize

    t_pk, a_pk = peaks(s.t, s.theta)
    dense = np.arange(0.0, s.t[-1] + 1e-9, 0.0025)

    def residual(k: Arr) -> Arr:
        sim = simulate(w0sq, k[0] / j, k[1] / j, (float(a_pk[0]), 0.0), dense)
        ts, as_ = peaks(dense, sim)
        if len(ts) < 3:
            return np.full(len(t_pk), 1.0)
        spline = CubicSpline(ts, as_, extrapolate=True)
        return np.asarray(spline(t_pk) - a_pk, dtype=np.float64)

    scale = np.array([1e-4, 1e-4])  # the optimiser works on k / 1e-4
    # up to k/J = 1/s: the seed's bound (1e-2) held a 5 g beam's damping, not a
    # heavy beam's (k_v = 2ζ·J·ω0 reaches 0.016 N·m·s on the drawn stands)
    top = max(100.0, j / 1e-4)
    res = minimize(
        lambda z: float(np.sum(residual(z * scale) ** 2)),
        x0=np.zeros(2),
        method="L-BFGS-B",
        bounds=[(0.0, top), (0.0, top)],
    )
    k = res.x * scale
    sigma = _sigma(residual, k)
    sim = simulate(w0sq, k[0] / j, k[1] / j, (float(a_pk[0]), 0.0), s.t)
    rms, r2 = _quality(sim - s.theta, s.theta)
    return FitResult(
        "envelope (seed)",
        float(k[0]),
        float(k[1]),
        sigma[0],
        sigma[1],
        rms,
        r2,
        (float(a_pk[0]), 0.0),
        w0sq,
        j,
    )


def direct_fit(s: Swing, w0sq: float, j: float, k0: tuple[float, float]) -> FitResult:
    """Least squares on the whole trajectory: (k_v, k_a, θ(0), θ̇(0)) and ω0² itself,
    from the period's. With ω0² held at the period's, a small error in it (the
    large-amplitude correction, peak times a frame apart) put the phase off over
    the swing, and the damping bent to fit it: k_v −4.4 %, k_a +4.4 % on the
    seed's beam, ±30 % on drawn ones; fitted with it, −0.5 % and +0.5 %."""
    from scipy.optimize import least_squares

    def residual(p: Arr) -> Arr:
        return simulate(w0sq * p[4], p[0] * 1e-4 / j, p[1] * 1e-4 / j, (p[2], p[3]), s.t) - s.theta

    top = max(50.0, 0.5 * j / 1e-4)  # k/J up to 0.5/s (the seed's: 50, k ≤ 5e-3)
    p0 = np.array([*np.clip(np.array(k0) / 1e-4, 0.0, 0.999 * top), s.theta[0], 0.0, 1.0])
    res = least_squares(
        residual,
        p0,
        bounds=([0, 0, -3, -2, 0.8], [top, top, 3, 2, 1.25]),
        x_scale=[1, 1, 0.01, 0.1, 1e-3],
        diff_step=1e-3,
    )
    n, p = len(s.t), len(res.x)
    cov = np.linalg.pinv(res.jac.T @ res.jac) * float(np.sum(res.fun**2)) / max(1, n - p)
    sig = np.sqrt(np.abs(np.diag(cov))) * inflation(res.fun)
    rms, r2 = _quality(res.fun, s.theta)
    ratio = float(res.x[4])  # its ω0² over the period's: its J is the period's over it
    j_fit = j / ratio
    per_j = 1e-4 * j_fit / j  # k = (k/J)·J, with the fit's own J
    return FitResult(
        "direct trajectory fit",
        float(res.x[0] * per_j),
        float(res.x[1] * per_j),
        float(sig[0] * per_j),
        float(sig[1] * per_j),
        rms,
        r2,
        (float(res.x[2]), float(res.x[3])),
        w0sq * ratio,
        j_fit,
        j_fit * float(sig[4]) / ratio,
    )


def _sigma(residual: Any, k: Arr) -> tuple[float, float]:
    """Standard errors from a finite-difference Jacobian of the residuals at ``k``."""
    r0 = residual(k)
    jac = np.empty((len(r0), 2))
    for i in range(2):
        h = max(1e-7, 1e-3 * abs(k[i]))
        kk = k.copy()
        kk[i] += h
        jac[:, i] = (residual(kk) - r0) / h
    dof = max(1, len(r0) - 2)
    cov = np.linalg.pinv(jac.T @ jac) * float(np.sum(r0**2)) / dof
    return float(math.sqrt(abs(cov[0, 0]))), float(math.sqrt(abs(cov[1, 1])))


def identify(s: Swing, mass_kg: float, l_m_m: float, g: float = G) -> dict[str, Any]:
    t_pk, a_pk = peaks(s.t, s.theta)
    if len(t_pk) < 4:
        raise ValueError("fewer than four swing peaks: record a longer swing")
    start = np.searchsorted(s.t, t_pk[0])  # fit from the first peak on
    swing = Swing(s.t[start:] - s.t[start], s.theta[start:])
    w0sq, w0sq_se = natural_frequency(t_pk, a_pk)
    mgl = mass_kg * g * l_m_m
    j = mgl / w0sq
    env = envelope_fit(swing, w0sq, j)
    env.j_sigma = j * w0sq_se / w0sq
    direct = direct_fit(swing, w0sq, j, (env.k_v, env.k_a))
    # the periods' scatter is an error the direct fit's J cannot be surer than: its
    # own counts the misfit's smooth part, not a clock or a sensor that bends time
    direct.j_sigma = max(direct.j_sigma, env.j_sigma)
    best = min((env, direct), key=lambda f: f.rms_rad)
    return {
        "w0_rad_s": math.sqrt(w0sq),
        "period_s": 2 * math.pi / math.sqrt(w0sq),
        "j_kgm2": best.j_kgm2,  # the better fit's: the direct fit fits ω0 too
        "j_sigma": best.j_sigma,
        "peaks": len(t_pk),
        "fits": [env, direct],
        "best": best,
        "swing": swing,
        "w0sq": w0sq,
    }


def plot(res: dict[str, Any], out: Any) -> None:
    """The recorded swing against both fitted models, and the residuals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s: Swing = res["swing"]
    fig, (ax, ax_r) = plt.subplots(
        2,
        1,
        figsize=(12, 6.5),
        sharex=True,
        layout="constrained",
        gridspec_kw={"height_ratios": [3, 1]},
    )
    ax.plot(s.t, np.degrees(s.theta), color="black", lw=0.8, label="recorded")
    for f, colour in zip(res["fits"], ("#1f77b4", "#d62728"), strict=True):
        sim = simulate(f.w0sq, f.k_v / f.j_kgm2, f.k_a / f.j_kgm2, f.y0, s.t)
        label = f"{f.method}: k_v {f.k_v:.3e}, k_a {f.k_a:.3e}, RMS {math.degrees(f.rms_rad):.2f}°"
        ax.plot(s.t, np.degrees(sim), color=colour, lw=0.8, label=label)
        ax_r.plot(s.t, np.degrees(s.theta - sim), color=colour, lw=0.6)
    ax.set_ylabel("angle (°)")
    ax.set_title(
        f"free swing: period {res['period_s']:.4f} s, J = {res['j_kgm2']:.4e} kg·m²",
        loc="left",
        fontsize=10,
    )
    ax.legend(fontsize=8, loc="upper right")
    ax_r.set_ylabel("data − model (°)")
    ax_r.set_xlabel("time since the first peak (s)")
    for a in (ax, ax_r):
        a.grid(alpha=0.3)
    fig.savefig(out, dpi=110)
    plt.close(fig)
