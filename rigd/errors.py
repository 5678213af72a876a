"""rigd's error tree. Each class also subclasses the stdlib type a caller would catch."""

from __future__ import annotations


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
