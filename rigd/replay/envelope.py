"""The page's series, gathered in the one pass that summarizes the run.

A run's page draws nine columns of every cycle. An hour at 500 Hz is 1.8 M
cycles, a week of a service 300 M: far more than a screen's pixels, and more
than memory holds as columns. So :class:`Envelope` keeps the cycles as they are
up to :data:`RAW_MAX`, then each column's minimum and maximum over spans of time
(every spike keeps its height). The span doubles whenever the run outgrows
:data:`BINS` spans, so the number kept stays between ``BINS / 2`` and ``BINS``
however long the run, and the run's length need not be known in advance: the
page is written in the same pass of the log as the summary, part by part.
"""

from __future__ import annotations

import math
from array import array
from operator import itemgetter
from typing import Any, cast

import numpy as np
import orjson

from rigd.core.records import CycleRecord, LogEvent

RAW_MAX = 20_000  # cycles drawn as they are; a longer run is drawn as envelopes
BINS = 4_000  # at most this many spans of time: more than a screen's pixels across
BLOCK = 65_536  # cycles buffered before they are reduced
# The page's columns, and the unit each is drawn in (a positive scale commutes with min/max)
SCALES = {
    "theta": math.degrees(1.0),
    "setpoint": math.degrees(1.0),
    "u": 1.0,
    "p": 1.0,
    "i": 1.0,
    "d": 1.0,
    "ff": 1.0,
    "frame_age": 1e3,
    "late": 1e3,
}
_COLUMNS = ("t", *SCALES)
_ROW = itemgetter(*_COLUMNS)


class Envelope:
    """Columns of values at times ``t``, fed in blocks; :meth:`result` gives them as
    they are (up to ``raw_max`` rows) or as two points a span: at the span's first
    time its columns' minima, at its last their maxima, so a line through them
    covers every value the span had. An all-NaN span stays NaN: a gap."""

    def __init__(self, names: tuple[str, ...], raw_max: int = RAW_MAX, bins: int = BINS) -> None:
        if bins < 2 or bins % 2:
            raise ValueError(f"bins must be even and at least 2, not {bins}")
        self.names, self.raw_max, self.bins = names, raw_max, bins
        self.rows = 0
        self._raw: list[tuple[np.ndarray, dict[str, np.ndarray]]] = []
        self._t0 = 0.0
        self._width_s = 0.0  # 0 while the rows are kept as they are
        self._t_lo = np.empty(0)
        self._t_hi = np.empty(0)
        self._lo: dict[str, np.ndarray] = {}
        self._hi: dict[str, np.ndarray] = {}

    def add(self, t: np.ndarray, columns: dict[str, np.ndarray]) -> None:
        if not len(t):
            return
        self.rows += len(t)
        if not self._width_s:
            self._raw.append((t, columns))
            if self.rows <= self.raw_max:
                return
            self._start_spans()
            return
        self._reduce(t, columns)

    def _start_spans(self) -> None:
        """Past ``raw_max`` rows: the rows so far, into spans."""
        raw, self._raw = self._raw, []
        t = np.concatenate([b[0] for b in raw])
        self._t0 = float(t.min())
        self._width_s = max(float(t.max()) - self._t0, 1e-9) / (self.bins - 1)
        self._t_lo = np.full(self.bins, np.nan)
        self._t_hi = np.full(self.bins, np.nan)
        self._lo = {n: np.full(self.bins, np.nan) for n in self.names}
        self._hi = {n: np.full(self.bins, np.nan) for n in self.names}
        for t_block, cols in raw:
            self._reduce(t_block, cols)

    def _reduce(self, t: np.ndarray, columns: dict[str, np.ndarray]) -> None:
        k = self._spans(t)
        while k.max() >= self.bins:
            self._halve()
            k = self._spans(t)
        # runs of one span (one run per span in time order, more if t went back)
        starts = np.flatnonzero(np.r_[True, k[1:] != k[:-1]])
        ks = k[starts]
        with np.errstate(invalid="ignore"):
            np.fmin.at(self._t_lo, ks, np.fmin.reduceat(t, starts))
            np.fmax.at(self._t_hi, ks, np.fmax.reduceat(t, starts))
            for n in self.names:
                y = columns[n]
                np.fmin.at(self._lo[n], ks, np.fmin.reduceat(y, starts))
                np.fmax.at(self._hi[n], ks, np.fmax.reduceat(y, starts))

    def _spans(self, t: np.ndarray) -> np.ndarray:
        k = np.floor((t - self._t0) / self._width_s)
        spans: np.ndarray = np.clip(np.nan_to_num(k), 0, None).astype(np.int64)
        return spans

    def _halve(self) -> None:
        """Twice the span: each pair of spans becomes one."""
        self._width_s *= 2.0

        def pairs(a: np.ndarray, fn: Any) -> np.ndarray:
            with np.errstate(invalid="ignore"):
                merged = fn(a[0::2], a[1::2])
            return np.concatenate([merged, np.full(self.bins - len(merged), np.nan)])

        self._t_lo, self._t_hi = pairs(self._t_lo, np.fmin), pairs(self._t_hi, np.fmax)
        self._lo = {n: pairs(a, np.fmin) for n, a in self._lo.items()}
        self._hi = {n: pairs(a, np.fmax) for n, a in self._hi.items()}

    @property
    def decimated(self) -> bool:
        return bool(self._width_s)

    def result(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        if not self._width_s:
            if not self._raw:
                return np.empty(0), {n: np.empty(0) for n in self.names}
            t = np.concatenate([b[0] for b in self._raw])
            return t, {n: np.concatenate([b[1][n] for b in self._raw]) for n in self.names}
        used = ~np.isnan(self._t_lo)
        t_out = np.empty(2 * int(used.sum()))
        t_out[0::2], t_out[1::2] = self._t_lo[used], self._t_hi[used]
        out = {}
        for n in self.names:
            pair = np.empty(len(t_out))
            pair[0::2], pair[1::2] = self._lo[n][used], self._hi[n][used]
            out[n] = pair
        return t_out, out


def envelope(
    t: np.ndarray, columns: dict[str, np.ndarray], bins: int = BINS
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Columns already in memory, as the page draws them."""
    env = Envelope(tuple(columns), bins=bins)
    env.add(np.asarray(t, dtype=float), {n: np.asarray(c, dtype=float) for n, c in columns.items()})
    return env.result()


class PageSeries:
    """What the run's page draws, fed each cycle record and each event as the
    summary reads them: the envelope of :data:`SCALES`'s columns, and the events
    (never decimated)."""

    def __init__(self, raw_max: int = RAW_MAX, bins: int = BINS) -> None:
        self.env = Envelope(tuple(SCALES), raw_max, bins)
        self.events: list[dict[str, Any]] = []
        self._values = array("d")  # the rows not yet reduced, flat
        self._scales = np.array(list(SCALES.values()))

    def cycle(self, c: CycleRecord) -> None:
        # Made C doubles at once, while the record is fresh in the cache: holding
        # the records, or tuples of their floats, made the page's share of the
        # pass 2 to 5 times this. It runs 1.8 M times for an hour's page.
        values, n = self._values, len(self._values)
        try:
            values.extend(_ROW(c))
        except (KeyError, TypeError):  # a column missing (an older log) or None
            del values[n:]
            got = cast(dict[str, Any], c).get
            values.extend(math.nan if (v := got(k)) is None else v for k in _COLUMNS)
        if n >= BLOCK * len(_COLUMNS):
            self._flush()

    def event(self, e: LogEvent) -> None:
        self.events.append({k: v if _scalar(v) else orjson.dumps(v).decode() for k, v in e.items()})

    def _flush(self) -> None:
        if not self._values:
            return
        # a view of the doubles, not a copy: the array is replaced, never grown again
        block = np.frombuffer(self._values, dtype=float).reshape(-1, len(_COLUMNS))
        self._values = array("d")
        values = block[:, 1:] * self._scales
        self.env.add(block[:, 0], {n: values[:, k] for k, n in enumerate(SCALES)})

    @property
    def rows(self) -> int:
        """The cycles seen."""
        return self.env.rows + len(self._values) // len(_COLUMNS)

    def result(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        self._flush()
        return self.env.result()


def _scalar(v: object) -> bool:
    return v is None or isinstance(v, (bool, int, float, str))
