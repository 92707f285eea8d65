"""Progress bars for long work (tqdm on stderr; silent when disabled).

At the bottom layer: the forecasters (a neural model's epochs) and the experiments both use it."""

from __future__ import annotations

from typing import Iterable, TypeVar

T = TypeVar("T")

__all__ = ["progress_bar"]


def progress_bar(items: Iterable[T], description: str, enabled: bool = True,
                 total: int | None = None) -> Iterable[T]:
    """Wrap ``items`` in a tqdm bar labelled ``description`` when ``enabled``."""
    if not enabled:
        return items
    from tqdm.auto import tqdm

    return tqdm(items, desc=description, total=total, leave=False, dynamic_ncols=True)
