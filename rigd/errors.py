"""rigd's error tree. Each class also subclasses the stdlib type a caller would catch."""

from __future__ import annotations

# The exit statuses, here at the bottom of the layers so that `rigd`'s entry point
# (rigd/cli/__init__.py) can name them without importing the runner.
EXIT_OK = 0
# A start that could not complete for a reason outside the config (the log writer did
# not answer in time): not 2, so that the unit's Restart=on-failure tries again.
EXIT_START_FAILED = 1
EXIT_USAGE = 2
EXIT_FAULT = 3
EXIT_LOG = 4  # landed because the log could not be written
EXIT_NOT_ARMED = 5  # a bounded run ended without ever arming (the pre-arm checks refused)


class RigdError(Exception):
    """Base of every error rigd raises on purpose."""


class ConfigError(RigdError, ValueError):
    """A config file that cannot be read or does not validate.

    ``str()`` is the single line shown to the user: file, key and what is wrong.
    """

    def __init__(self, path: str, key: str, message: str) -> None:
        self.path = path
        self.key = key
        self.message = message
        where = f"{path}: {key}" if key else path
        super().__init__(f"{where}: {message}")


class LinkError(RigdError, OSError):
    """The serial link could not be opened or was lost."""


class LogError(RigdError, OSError):
    """The MCAP log could not be written."""


class WriterStartError(LogError):
    """The log writer process did not answer: the host, not ``log.dir``."""
