"""The runtime's bounded sample store for tick lateness."""

from __future__ import annotations

import pytest


def test_recent_samples_keep_the_newest_and_the_overall_max():
    from foreco.runtime.clock import RecentSamples, lateness_percentiles_us

    samples = RecentSamples(capacity=4)
    assert len(samples) == 0 and lateness_percentiles_us(samples)["p50_us"] is None
    for value in [5_000, 90_000, 1_000, 2_000, 3_000, 4_000]:
        samples.append(value)
    assert samples.count == 6 and list(samples) == [1_000, 2_000, 3_000, 4_000]
    stats = lateness_percentiles_us(samples)
    assert stats["max_us"] == 90.0  # the overall max, though its sample left the ring
    assert stats["p50_us"] == 2.5
    with pytest.raises(ValueError, match="'capacity'"):
        RecentSamples(0)
