"""foreco: forecast-based recovery of remote-control commands for robot arms (FoReCo).

The top-level import is light: it loads numpy and the package's own modules only.
Optional heavy dependencies (matplotlib, torch, statsmodels, ...) are imported inside the
functions that need them.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("foreco")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

from foreco.errors import ConfigError, DataError, ForecoError, NotFittedError, ProtocolError

__all__ = [
    "__version__",
    "ConfigError",
    "DataError",
    "ForecoError",
    "NotFittedError",
    "ProtocolError",
]
