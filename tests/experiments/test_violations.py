"""The sweep's violation counter (only where a run differs from the sent stream) equals the
full count of :func:`limit_violations` on every run."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from foreco.experiments.variants import ViolationCounter, limit_violations
from foreco.recovery.policy import JointLimits

from ..conftest import smooth_stream

LIMITS = JointLimits.from_robot("niryo_one", acceleration=3.0)


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 10_000), scale=st.floats(0.1, 1.5),
       edits=st.lists(st.tuples(st.integers(0, 299), st.integers(1, 40),
                                st.sampled_from(["hold", "jump", "inf", "nan"])), max_size=6))
def test_counter_equals_the_full_count(seed, scale, edits):
    q = smooth_stream(300, seed=seed) * scale
    counter = ViolationCounter(q, q[0], LIMITS, 0.02)
    executed = q.copy()
    rng = np.random.default_rng(seed)
    for start, length, kind in edits:
        stop = min(300, start + length)
        if kind == "hold":
            executed[start:stop] = executed[start - 1] if start else q[0]
        elif kind == "jump":
            executed[start:stop] += rng.normal(0.0, 0.02, size=(stop - start, 6))
        else:
            executed[start] = np.inf if kind == "inf" else np.nan
    assert counter(executed) == limit_violations(executed, q[0], LIMITS, 0.02)


def test_a_non_finite_command_is_a_violation():
    q = smooth_stream(50, seed=1) * 0.2
    executed = q.copy()
    executed[10, 2] = np.nan
    assert limit_violations(executed, q[0], LIMITS, 0.02) >= 1
    assert ViolationCounter(q, q[0], LIMITS, 0.02)(q) == limit_violations(q, q[0], LIMITS, 0.02)
