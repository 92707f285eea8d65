"""What the compiled kernels share (numba is imported by their callers, lazily)."""

from __future__ import annotations

import functools
import types
from typing import Any

__all__ = ["njit_cached", "rebind"]


@functools.cache
def njit_cached(function: Any) -> Any:
    """``function`` compiled by numba (``njit``, cached on disk, without the GIL), once per
    process; numba is imported here, at the first call (``import foreco`` must not load it)."""
    import numba

    return numba.njit(cache=True, nogil=True)(function)


def rebind(function: Any, **names: Any) -> Any:
    """``function`` with some of its globals replaced, e.g. by the compiled helpers a compiled
    copy must call (numba resolves a function's globals when it compiles it)."""
    scope = dict(function.__globals__)
    scope.update(names)
    copy = types.FunctionType(function.__code__, scope, function.__name__,
                              function.__defaults__, function.__closure__)
    copy.__qualname__ = function.__qualname__
    copy.__module__ = function.__module__
    return copy
