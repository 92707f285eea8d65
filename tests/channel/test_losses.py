"""Loss processes: shapes, exact bursts, statistics, determinism, errors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from foreco.channel import burst_losses, gilbert_elliott, independent_losses
from foreco.errors import ConfigError


def run_lengths(lost: np.ndarray) -> np.ndarray:
    padded = np.concatenate([[False], lost, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return edges[1::2] - edges[::2]


@settings(max_examples=50, deadline=None)
@given(n=st.integers(50, 3000), k=st.integers(1, 30), b=st.integers(0, 20),
       seed=st.integers(0, 2**31))
def test_bursts_have_exactly_k_losses(n, k, b, seed):
    if b * (k + 1) > n:
        with pytest.raises(ConfigError, match="bursts"):
            burst_losses(n, k, b, np.random.default_rng(seed))
        return
    delays = burst_losses(n, k, b, np.random.default_rng(seed))
    runs = run_lengths(np.isinf(delays))
    assert delays.shape == (n,)
    assert len(runs) == b and np.all(runs == k)
    assert np.all(delays[np.isfinite(delays)] == 0.0)


@settings(max_examples=40, deadline=None)
@given(k=st.integers(1, 10), b=st.integers(1, 6), g=st.integers(1, 30), seed=st.integers(0, 2**31))
def test_bursts_keep_the_minimum_gap(k, b, g, seed):
    n = b * (k + g) + 40
    lost = np.isinf(burst_losses(n, k, b, np.random.default_rng(seed), min_gap=g))
    padded = np.concatenate([[False], lost, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    starts, ends = edges[::2], edges[1::2]
    assert len(starts) == b
    assert np.all(starts[1:] - ends[:-1] >= g) and n - ends[-1] >= g


def test_bursts_fill_the_tightest_layout_exactly():
    # with no free slot the only placement is burst, gap, burst, gap, ...
    lost = np.isinf(burst_losses(3 * (4 + 2), 4, 3, np.random.default_rng(0), min_gap=2))
    np.testing.assert_array_equal(lost, np.tile([True] * 4 + [False] * 2, 3))


def test_burst_margin_and_determinism():
    a = burst_losses(1000, 25, 10, np.random.default_rng(3), margin=100)
    b = burst_losses(1000, 25, 10, np.random.default_rng(3), margin=100)
    np.testing.assert_array_equal(a, b)
    assert np.all(np.isfinite(a[:100]))


def test_independent_loss_rate():
    delays = independent_losses(100_000, 0.2, np.random.default_rng(0), delay_s=0.005)
    assert abs(np.isinf(delays).mean() - 0.2) < 0.01
    assert set(np.unique(delays[np.isfinite(delays)])) == {0.005}


def test_gilbert_elliott_rate_and_burst_length():
    p_gb, p_bg = 0.02, 0.25
    lost = np.isinf(gilbert_elliott(200_000, p_gb, p_bg, np.random.default_rng(1)))
    assert abs(lost.mean() - p_gb / (p_gb + p_bg)) < 0.01
    assert abs(run_lengths(lost).mean() - 1 / p_bg) < 0.3


@pytest.mark.parametrize("call, match", [
    (lambda r: independent_losses(10, 1.5, r), "p_loss"),
    (lambda r: independent_losses(-1, 0.1, r), "n_commands"),
    (lambda r: burst_losses(10, 0, 1, r), "burst_len"),
    (lambda r: gilbert_elliott(10, 0, 0, r), "p_good_to_bad"),
    (lambda r: independent_losses(10, 0.1, 42), "rng"),
])
def test_bad_parameters(call, match):
    with pytest.raises(ConfigError, match=match):
        call(np.random.default_rng(0))
