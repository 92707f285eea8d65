"""foreco: forecast-based recovery of remote-control commands for robot arms (FoReCo).

The top-level import is light: it loads numpy and the package's own modules only.
Optional heavy dependencies (matplotlib, torch, statsmodels, ...) are imported inside the
functions that need them.
"""

from __future__ import annotations

from foreco._version import __version__
from foreco.errors import ConfigError, DataError, ForecoError, NotFittedError, ProtocolError

__all__ = [
    "__version__",
    "ConfigError",
    "DataError",
    "ForecoError",
    "NotFittedError",
    "ProtocolError",
]
