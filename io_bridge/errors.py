"""The errors ``hil`` reports as one line and exit code 2, each naming the key, the file or
the value at fault; the command line catches :class:`HilError` in one place."""

from __future__ import annotations


class HilError(Exception):
    """A problem of the user's input or of the machine that ``hil`` reports in one line."""


class ConfigError(HilError, ValueError):
    """Invalid configuration.  ``errors`` is a list of ``(dotted_key, message)``; the
    message of the exception is one ``dotted.key: message`` line per problem."""

    def __init__(self, errors: list[tuple[str, str]] | str):
        if isinstance(errors, str):
            errors = [("", errors)]
        self.errors = list(errors)
        super().__init__("\n".join(f"{k}: {m}" if k else m for k, m in self.errors))

    @property
    def key(self) -> str:
        """Dotted key of the first problem."""
        return self.errors[0][0] if self.errors else ""


class RunSetupError(HilError):
    """The run cannot start: the message names the config key or the file at fault."""


class LogError(HilError, ValueError):
    """A run log that cannot be read or used: the message names the file and why."""


class ExperimentError(HilError):
    """An identification or design experiment that did not produce its result."""
