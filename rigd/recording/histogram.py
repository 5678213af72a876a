"""A fixed-bin histogram of times: 10 µs bins up to 1 s, so its memory stays
fixed however long the run. The loop's timing (rigd.runtime.timing), the log's
run summary and ``rigd replay`` count lateness and frame age in it, and read the
same quantiles (upper bin edges)."""

from __future__ import annotations

BIN_S = 10e-6
N_BINS = 100_000  # 10 µs bins up to 1 s; the last bin takes everything above


class Histogram:
    def __init__(self) -> None:
        self.counts = [0] * (N_BINS + 1)
        self.n = 0
        self.max = 0.0

    def add(self, x: float) -> None:
        k = int(x / BIN_S)
        self.counts[k if k < N_BINS else N_BINS] += 1
        self.n += 1
        if x > self.max:
            self.max = x

    def quantile(self, q: float) -> float | None:
        if not self.n:
            return None
        rank, acc = q * self.n, 0
        for k, c in enumerate(self.counts):
            acc += c
            if acc >= rank:
                return min(self.max, (k + 1) * BIN_S)  # upper edge of the bin
        return self.max

    def summary_us(self) -> dict[str, float | None]:
        """p50, p90, p99 and max in microseconds (upper bin edges)."""
        out: dict[str, float | None] = {}
        for name, q in (("p50", 0.5), ("p90", 0.9), ("p99", 0.99)):
            v = self.quantile(q)
            out[name] = None if v is None else round(v * 1e6, 1)
        out["max"] = round(self.max * 1e6, 1) if self.n else None
        return out
