"""``rigd`` command line: one module per verb, each with ``main(argv) -> int``."""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence

from rigd.cli import (
    clearfault,
    ctl,
    devicecheck,
    disarm,
    experiment,
    identify,
    replay,
    run,
    sim,
    tune,
)

VERBS: dict[str, Callable[[Sequence[str]], int]] = {
    "run": run.main,
    "sim": sim.main,
    "replay": replay.main,
    "tune": tune.main,
    "experiment": experiment.main,
    "identify": identify.main,
    "clear-fault": clearfault.main,
    "disarm": disarm.main,
    "ctl": ctl.main,
    "device-check": devicecheck.main,
}


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0] in VERBS:
        return VERBS[args[0]](args[1:])
    if args and args[0] in ("-V", "--version"):
        from rigd import __version__

        print(f"rigd {__version__}")
        return 0
    # `rigd --config rig.toml` is `rigd run --config rig.toml`.
    return run.main(args)
