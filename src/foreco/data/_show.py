"""Re-export of :mod:`foreco._show` (the helper moved below the data and forecast layers)."""

from foreco._show import _plain, positive_number, show

__all__ = ["positive_number", "show"]
