"""Exception hierarchy: every error foreco raises derives from :class:`ForecoError`."""

from __future__ import annotations


class ForecoError(Exception):
    """Base class of every error raised by foreco."""


class ConfigError(ForecoError, ValueError):
    """A configuration value or file is invalid; the message names the field and the value."""


class DataError(ForecoError, ValueError):
    """A data file or array is malformed; the message names the file, row and column."""


class NotFittedError(ForecoError, RuntimeError):
    """A forecaster was used before ``fit``."""


class ProtocolError(ForecoError, ValueError):
    """A wire packet could not be decoded."""
