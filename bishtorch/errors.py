"""The project's exceptions: every error that bad input can cause is one of these, named and explained.

``BishtorchError`` is the base; the input errors are also ``ValueError`` / ``TypeError`` so that code written
against the standard exceptions keeps working. The command line turns any of them into one line on stderr and
exit code 2 (a traceback only with ``--debug`` or ``HYDRA_FULL_ERROR=1``).
"""

__all__ = ["BishtorchError", "InputError", "InputTypeError", "FileFormatError", "ChecksumError", "ConfigError"]


class BishtorchError(Exception):
    """Base of the project's errors."""


class InputError(BishtorchError, ValueError):
    """An argument has the wrong shape, range or value; the message names the argument, expected and found."""


class InputTypeError(BishtorchError, TypeError):
    """An argument has the wrong type, dtype or device; the message names the argument, expected and found."""


class FileFormatError(InputError):
    """A file cannot be read faithfully (truncated, inconsistent header, non-finite data, ...); the message
    names the file and what is wrong."""


class ChecksumError(FileFormatError):
    """A saved file's payload does not match the checksum (or schema version) written with it: torn, edited or
    written by another version; the message names the file and what to do (rebuild or delete it)."""


class ConfigError(InputError):
    """A setting does not fit its settings dataclass (unknown key, wrong type, out of range); the message names
    the key path. ``key`` / ``detail``: the key (relative to the dataclass that raised it) and the rest of the
    message, so that :func:`bishtorch.config.convert.build` can prefix the path of the enclosing settings."""

    def __init__(self, message: str, key: str | None = None, detail: str | None = None):
        super().__init__(message)
        self.key, self.detail = key, detail
