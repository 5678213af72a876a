"""Standard errors that own up to a model's misfit.

A least-squares fit's covariance, σ²·(JᵀJ)⁻¹, assumes independent residuals.
When the model misses something the data has (a sensor's filter and fusion, a
lag it does not model), the residuals are a smooth curve, each sample nearly
its neighbour: there are far fewer independent samples than samples, and the
plain standard errors shrink with the sampling rate, not with the evidence. On
drawn stands with an IMU device they missed the truth by up to 34 σ.

The correction divides the sample count by the residuals' integrated
autocorrelation time (the effective sample size, as for a time series or a
Markov chain): it leaves a fit to white noise as it is and widens one that
leaves a curve behind, by the square root of the curve's length in samples.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

MAX_INFLATION = 100.0


def inflation(*residual_runs: npt.NDArray[np.float64]) -> float:
    """√τ, τ = 1 + 2·Σ ρ_k the residuals' integrated autocorrelation time (in
    samples), the sum to the first lag where ρ_k ≤ 0, pooled over
    ``residual_runs`` (each a run of consecutive samples: no pair spans two
    runs); 1 where there is nothing to correlate."""
    runs = [np.asarray(r, dtype=np.float64) for r in residual_runs]
    runs = [r - r.mean() for r in runs if r.size >= 3]
    den = sum(float(r @ r) for r in runs)
    if den <= 0.0:
        return 1.0
    longest = max(r.size for r in runs)
    acf = np.zeros(longest)
    for r in runs:  # each run's autocovariance at every lag, by FFT
        spec = np.fft.rfft(r, 2 * r.size)
        acf[: r.size] += np.fft.irfft(spec * np.conj(spec))[: r.size]
    rho = acf / den
    stop = int(np.argmax(rho[1:] <= 0.0)) + 1 if np.any(rho[1:] <= 0.0) else longest
    tau = 1.0 + 2.0 * float(np.sum(rho[1:stop]))
    return min(MAX_INFLATION, math.sqrt(max(1.0, tau)))
