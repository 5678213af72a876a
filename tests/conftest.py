"""Shared test settings."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))
# The reference firmware's package (firmware/rigfw), for its tests under CPython.
sys.path.insert(0, str(ROOT / "firmware"))  # rigfw and simrig

settings.register_profile(
    "ci", max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile("dev", max_examples=100, deadline=None)
settings.load_profile("ci" if os.environ.get("CI") else "dev")


def _seconds(item: pytest.Item) -> float:
    mark = item.get_closest_marker("long")
    return 0.0 if mark is None else float(mark.args[0])


@pytest.hookimpl(trylast=True)  # after -m has deselected
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """The long tests first, the longest first (``@pytest.mark.long(seconds)``): with
    ``--maxschedchunk=1`` xdist hands a worker its next test as it nears the end of
    its queue, so no long search starts last while the other core idles.

    The real-time tier judges real time: two of its runs side by side on two cores
    would measure each other. Under xdist's workers it refuses to start."""
    items.sort(key=_seconds, reverse=True)  # stable: the rest keep their order
    if os.environ.get("PYTEST_XDIST_WORKER") and any(
        item.get_closest_marker("realtime") for item in items
    ):
        raise pytest.UsageError("the real-time tier runs one test at a time: add -n 0")


TS = ROOT / "tests" / "ts"


def mcap_core() -> Path:
    """tests/ts with @mcap/core (the independent MCAP reader), installed on first
    use with `npm ci` from its lock file; one line naming what to install where
    Node.js is missing. Never a skip: a suite that skips it looks green without it."""
    import fcntl
    import shutil
    import subprocess

    if not shutil.which("node") or not shutil.which("npm"):
        pytest.fail("tests/ts needs Node.js and npm: apt-get install nodejs npm", pytrace=False)
    with (TS / ".install.lock").open("w") as lock:  # xdist's workers: one installs
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (TS / "node_modules" / "@mcap" / "core").is_dir():
            r = subprocess.run(
                ["npm", "ci", "--no-audit", "--no-fund", "--silent"],
                cwd=TS,
                capture_output=True,
                text=True,
                timeout=600,
            )
            if r.returncode != 0:
                pytest.fail(f"cd tests/ts && npm ci failed: {r.stderr[-500:]}", pytrace=False)
    return TS
