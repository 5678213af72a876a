"""Where ``rigd@NAME.service`` keeps one rig's files, for ``--rig NAME``.

One daemon per stand on a bench PC with several (systemd/rigd@.service); each
path below is the template's, with the rig's name for ``%i``. A name is letters,
digits and ``_``: systemd reads ``-`` in an instance name as an escaped ``/``,
which would break the device unit the template binds to.
"""

from __future__ import annotations

import argparse
import re

SOCKET = "/run/rigd/{}.sock"
STATE_DIR = "/var/lib/rigd/{}"
CONFIG = "/etc/rigd/{}.toml"
_NAME = re.compile(r"[A-Za-z0-9_]{1,64}")


def rig_name(text: str) -> str:
    """argparse's type for ``--rig``: a name the template unit can carry."""
    if not _NAME.fullmatch(text):
        raise argparse.ArgumentTypeError(
            f"{text!r}: a rig's name is letters, digits and _ (as in rigd@NAME.service)"
        )
    return text


def add_rig_option(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument(
        "--rig",
        type=rig_name,
        metavar="NAME",
        help=f"the rig run by rigd@NAME.service: {what}",
    )
