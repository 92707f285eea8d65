"""The package version, at the bottom layer so that any module can record it in its outputs
(``from foreco._version import __version__``) without importing the top-level package."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("foreco")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
