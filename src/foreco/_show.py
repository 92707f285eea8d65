"""Values in error messages: NumPy scalars and arrays shown as plain Python numbers and lists.

A bottom-layer helper (DESIGN.md "Layers"): the Trajectory type (:mod:`foreco.trajectory`) and
the data package use it; :mod:`foreco.data._show` re-exports it.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def show(value: Any) -> str:
    """``repr(value)`` with NumPy scalars as Python numbers (``nan``, not ``np.float64(nan)``).

    Arrays become lists and tuples/lists are converted element by element, so messages read
    ``got [1.0, 2.0]`` rather than ``got array([1., 2.])``.
    """
    return repr(_plain(value))


def _plain(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return type(value)(_plain(v) for v in value)
    return value


def positive_number(value: Any, name: str) -> float:
    """``value`` as a finite float > 0, or a ConfigError naming ``name`` and the value."""
    import math

    from foreco.errors import ConfigError

    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"'{name}' must be a finite number > 0, got {show(value)}") from None
    if not math.isfinite(number) or number <= 0:
        raise ConfigError(f"'{name}' must be a finite number > 0, got {show(value)}")
    return number
