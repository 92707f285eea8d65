"""Shared fixtures: small, smooth, seeded joint streams; a private cache folder."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile

import numpy as np
import pytest

# The dataset cache defaults to the user's cache folder ($XDG_CACHE_HOME/foreco or
# ~/.cache/foreco, resolved when used): point it at a folder of this test session, before any
# test (or subprocess a test starts, which inherits the environment) runs, so the tests never
# write to the real home. Removed when the session ends.
_TEST_CACHE = tempfile.mkdtemp(prefix="foreco-test-cache-")
os.environ["XDG_CACHE_HOME"] = _TEST_CACHE
atexit.register(shutil.rmtree, _TEST_CACHE, ignore_errors=True)


def smooth_stream(n: int = 3000, d: int = 6, seed: int = 0) -> np.ndarray:
    """A smooth multi-joint stream (sums of slow sinusoids with random phases)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.02
    freqs = rng.uniform(0.05, 0.5, size=(3, d))
    phases = rng.uniform(0, 2 * np.pi, size=(3, d))
    amps = rng.uniform(0.1, 0.6, size=(3, d))
    return np.sum(amps[:, None, :] * np.sin(2 * np.pi * freqs[:, None, :] * t[None, :, None]
                                            + phases[:, None, :]), axis=0)


@pytest.fixture
def stream() -> np.ndarray:
    return smooth_stream()
