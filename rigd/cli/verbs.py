"""The verbs of ``rigd``: each its own module, listed here once with its purpose.

The table is what ``rigd --help`` prints and what a misspelt verb is matched
against; a verb's module is imported only when the verb runs, so ``rigd --help``
and a short ``rigd ctl`` do not pay for numpy, scipy or the tuner.
"""

from __future__ import annotations

import difflib
import importlib
from collections.abc import Callable, Sequence
from typing import NamedTuple


class Verb(NamedTuple):
    module: str  # under rigd.cli, with a ``main(argv) -> int``
    purpose: str


VERBS: dict[str, Verb] = {
    "run": Verb("run", "fly the beam: calibrate, climb, hold, log to MCAP (the default)"),
    "sim": Verb("sim", "the simulated rig on a pseudo-terminal"),
    "replay": Verb("replay", "explain a run, re-execute it (--verify), salvage a cut log"),
    "runs": Verb("runs", "every run in the log directories, newest first, one line each"),
    "export": Verb("export", "a run's cycles and events as Parquet or CSV tables"),
    "experiment": Verb("experiment", "fly an identification run (free-swing, steps, ...)"),
    "identify": Verb("identify", "the beam's physics from an experiment's log"),
    "tune": Verb("tune", "choose the gains on the model; --fly tries them on the stand"),
    "ctl": Verb("ctl", "watch and steer a running daemon through its socket"),
    "clear-fault": Verb("clearfault", "show why the rig is latched, then clear the latch"),
    "disarm": Verb("disarm", "send disarm commands to the port (systemd's ExecStopPost)"),
    "device-check": Verb("devicecheck", "check that a device keeps protocol v1"),
}


def entry(name: str) -> Callable[[Sequence[str]], int]:
    """The verb's ``main``, its module imported now."""
    module = importlib.import_module(f"rigd.cli.{VERBS[name].module}")
    main: Callable[[Sequence[str]], int] = module.main
    return main


def listing() -> str:
    """The verbs and their purposes, for the end of ``rigd --help``."""
    width = max(map(len, VERBS))
    rows = [f"  {name:<{width}}  {verb.purpose}" for name, verb in VERBS.items()]
    return "\n".join(
        [
            "verbs (rigd VERB --help for each; plain `rigd [options]` is `rigd run`):",
            *rows,
        ]
    )


def did_you_mean(word: str) -> str:
    """One line for a first argument that is no verb: the nearest verbs, if any."""
    near = difflib.get_close_matches(word, VERBS, n=3, cutoff=0.6)
    if near:
        return f"rigd: {word!r} is not a verb; did you mean {' or '.join(map(repr, near))}?"
    return f"rigd: {word!r} is not a verb (rigd --help lists them)"
