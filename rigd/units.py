"""Units rigd counts in: times are integer nanoseconds (``t_ns``), as the clocks give them."""

from __future__ import annotations

NS = 1_000_000_000  # nanoseconds in a second
