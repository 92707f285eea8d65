"""The limits switch brings the arm back to the operator after a burst, without swinging."""

from __future__ import annotations

import numpy as np
import pytest

from foreco.data import Trajectory
from foreco.forecast import VAR, Hold
from foreco.recovery import JointLimits, RecoveryCore, parse_variant, simulate_detailed


def _sine(n: int = 200, period: float = 0.15) -> np.ndarray:
    t = np.arange(n) * period
    return np.stack([0.4 * np.sin(2 * np.pi * t / 20 + k) for k in range(6)], axis=1)


@pytest.mark.parametrize("model", ["hold", "var"])
def test_after_a_burst_the_limits_rejoin_the_operator_exactly(model):
    q = _sine()
    period = 0.15
    limits = JointLimits.for_data("niryo_one", [Trajectory(q, period)])
    _, policy = parse_variant(f"{model}+limits", limits=limits)
    forecaster = Hold().fit(q) if model == "hold" else VAR(lags=5).fit(q)
    delays = np.zeros(len(q))
    delays[50:55] = np.inf
    limited = simulate_detailed(q, delays, forecaster, period, policy=policy, period_s=period)
    stock = simulate_detailed(q, delays, Hold().fit(q), period, period_s=period)
    error = np.abs(limited.executed - q).max(axis=1)
    # back on the operator's commands, exactly, well before the end ...
    assert np.array_equal(limited.executed[150:], q[150:])
    # ... without swinging past them: never further from the operator than the stock robot
    assert error[55:].max() <= np.abs(stock.executed - q).max()
    # and every step the policy shaped (the burst and the way back) is inside the limits
    steps = np.diff(limited.executed[48:150], 2, axis=0)
    assert np.all(np.abs(steps) <= np.asarray(limits.acceleration) * period ** 2 + 1e-12)


def test_the_step_wise_core_catches_up_as_the_batch_form_does():
    q = _sine(120)
    period = 0.15
    limits = JointLimits.for_data("niryo_one", [Trajectory(q, period)])
    _, policy = parse_variant("var+limits", limits=limits)
    forecaster = VAR(lags=5).fit(q)
    delays = np.zeros(len(q))
    delays[30:40] = np.inf
    batch = simulate_detailed(q, delays, forecaster, period, policy=policy, period_s=period)
    core = RecoveryCore(forecaster, period, period, initial=q[0], policy=policy)
    out = []
    for i in range(len(q)):
        if np.isfinite(delays[i]):
            core.on_command(i, q[i], i * period)
        out.append(core.tick(i)[0])
    np.testing.assert_allclose(np.array(out), batch.executed, rtol=0, atol=1e-12)
