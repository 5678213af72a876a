"""A busy bench PC, on purpose: processes that spin at nice 0, one per core, as a
build or a browser would take them, beside whatever is being judged.

    python tests/hostload.py -- bash .ci/run           # the whole CI beside two busy processes
    python tests/hostload.py --procs 1 -- python -m pytest -q -m realtime -n 0
    python tests/hostload.py --seconds 300             # just the load, for five minutes

The tests use :func:`busy` around what they judge. The spinners are ordinary
tasks (SCHED_OTHER, nice 0) in the caller's session, so they compete with the
daemon and its log writer directly, not as another session's group (with the
kernel's autogroups on, a process of another session weighs as its whole
session: a gentler load). Each spinner has a lifeline: it ends when its parent
does, however that ends.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager, suppress

# Spins until its stdin closes (the lifeline), checking it between bursts of work.
SPIN = """
import os, select, sys
fd = sys.stdin.fileno()
while not select.select([fd], [], [], 0)[0]:
    for _ in range(20000):
        pass
"""


def default_procs() -> int:
    return len(os.sched_getaffinity(0))


@contextmanager
def busy(procs: int | None = None, nice: int = 0) -> Iterator[list[int]]:
    """``procs`` spinning processes (default: one per usable CPU) at ``nice``
    while the block runs; their pids."""
    n = default_procs() if procs is None else procs
    spinners = [
        subprocess.Popen(
            [sys.executable, "-c", SPIN],
            stdin=subprocess.PIPE,
            preexec_fn=(lambda: os.nice(nice)) if nice else None,
        )
        for _ in range(n)
    ]
    try:
        yield [p.pid for p in spinners]
    finally:
        for p in spinners:
            assert p.stdin is not None
            p.stdin.close()
        for p in spinners:
            p.wait(10)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--procs", type=int, default=None, help="spinners (default: one per CPU)")
    p.add_argument("--nice", type=int, default=0, help="their nice (default 0)")
    p.add_argument("--seconds", type=float, default=None, help="without a command: how long")
    p.add_argument("command", nargs=argparse.REMAINDER, help="-- COMMAND: run it beside them")
    args = p.parse_args(argv)
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    with busy(args.procs, args.nice) as pids:
        print(f"hostload: {len(pids)} busy processes at nice {args.nice}", file=sys.stderr)
        if command:
            return subprocess.call(command)
        with suppress(KeyboardInterrupt):
            threading.Event().wait(args.seconds)  # None: until interrupted
    return 0


if __name__ == "__main__":
    sys.exit(main())
