"""The one rule for a model's period (foreco.forecast.check_model_period), which the agent, the
controller, ``foreco live`` and the sweep all apply."""

from __future__ import annotations

import pytest

from foreco.data import Trajectory
from foreco.errors import ConfigError
from foreco.forecast import PERIOD_RTOL, VAR, check_model_period, model_period_s

from ..conftest import smooth_stream


def test_a_model_runs_only_at_the_period_it_was_trained_at():
    model = VAR(lags=2).fit(Trajectory(smooth_stream(200), 0.15))
    assert model_period_s(model) == 0.15
    assert check_model_period(model, 0.15, "model file 'm.npz'") == ""
    assert check_model_period(model, 0.15 * (1 + PERIOD_RTOL / 2)) == ""
    with pytest.raises(ConfigError) as info:
        check_model_period(model, 0.02, "model file 'm.npz'", against="the controller's period")
    message = str(info.value)
    assert message.startswith("model file 'm.npz' was trained at a period of 150 ms")
    assert "the controller's period is 20 ms" in message and "--period-ms 20" in message
    with pytest.raises(ConfigError, match="'period_s' must be a finite number > 0"):
        check_model_period(model, 0.0)


def test_a_model_of_unknown_period_is_a_note():
    bare = VAR(lags=2).fit(smooth_stream(200))          # fitted on an array: no period
    assert model_period_s(bare) is None
    note = check_model_period(bare, 0.05, "model file 'b.npz'")
    assert note.startswith("model file 'b.npz' does not record the period") and "50 ms" in note


def test_the_sweep_and_the_agent_refuse_a_model_of_another_period_alike(tmp_path):
    import dataclasses

    from foreco.experiments import sweep
    from foreco.runtime.agent_config import check_model_period as agent_check

    path = str(VAR(lags=2).fit(Trajectory(smooth_stream(200), 0.15)).save(tmp_path / "m.npz"))
    spec = dataclasses.replace(sweep.SweepSpec(), models=(path,))
    with pytest.raises(ConfigError, match="150 ms") as in_sweep:
        sweep._model_notes(spec, 0.02)
    with pytest.raises(ConfigError, match="150 ms") as in_agent:
        agent_check(VAR(lags=2).fit(Trajectory(smooth_stream(200), 0.15)), 0.02, path)
    # the one rule's wording, whoever asks
    assert "20 ms" in str(in_sweep.value) and "20 ms" in str(in_agent.value)
