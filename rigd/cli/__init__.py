"""``rigd`` command line: one module per verb, each with ``main(argv) -> int``."""

from __future__ import annotations

import sys
from collections.abc import Sequence

from rigd.cli.verbs import VERBS, did_you_mean, entry
from rigd.errors import EXIT_USAGE


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0] in VERBS:
        return entry(args[0])(args[1:])
    if args and args[0] in ("-V", "--version"):
        from rigd import __version__

        print(f"rigd {__version__}")
        return 0
    if args and not args[0].startswith("-"):
        # `rigd run` takes no positional argument: a bare word first is a verb misspelt.
        print(did_you_mean(args[0]), file=sys.stderr)
        return EXIT_USAGE
    # `rigd --config rig.toml` is `rigd run --config rig.toml`.
    return entry("run")(args)
