"""The agent and its model file: the period and the joints the model was trained with."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from foreco.data import Trajectory
from foreco.errors import ConfigError
from foreco.forecast import VAR
from foreco.runtime.agent import Agent
from foreco.runtime.agent_config import AgentConfig, check_model_period, prepare_agent

from ..conftest import smooth_stream


@pytest.fixture
def model_150ms(tmp_path):
    """A VAR trained on commands sent every 150 ms (a Niryo joystick log's period)."""
    segments = [Trajectory(smooth_stream(300, seed=k), 0.15) for k in range(2)]
    return str(VAR(lags=3).fit(segments).save(tmp_path / "var3-150ms.npz"))


class Untouchable:
    """A transport that fails the test if the agent gets as far as using it."""

    def __getattr__(self, name):
        raise AssertionError(f"the agent used its transport ({name}) before refusing the model")


def test_agent_refuses_a_model_trained_at_another_period(model_150ms):
    config = AgentConfig(model_file=model_150ms, period_s=0.02)
    with pytest.raises(ConfigError) as info:
        Agent(config, transport=Untouchable())
    message = str(info.value)
    assert model_150ms in message and "150 ms" in message and "20 ms" in message
    assert "trained at a period of" in message


def test_agent_takes_the_model_period_when_given_none(model_150ms):
    setup = prepare_agent(AgentConfig(model_file=model_150ms))
    assert setup.config.period_s == 0.15 and setup.warnings == []
    # the same period, to within the relative tolerance of 1e-6, is accepted
    close = prepare_agent(AgentConfig(model_file=model_150ms, period_s=0.15 * (1 + 5e-7)))
    assert close.config.period_s == pytest.approx(0.15, rel=1e-6)
    with pytest.raises(ConfigError, match="trained at a period"):
        prepare_agent(AgentConfig(model_file=model_150ms, period_s=0.15 * (1 + 2e-6)))


def test_hold_runs_at_the_configured_or_default_period():
    assert prepare_agent(AgentConfig()).config.period_s == 0.02
    assert prepare_agent(AgentConfig(period_s=0.1)).config.period_s == 0.1


def test_model_of_unknown_period_is_accepted_with_a_warning(tmp_path, capsys):
    path = str(VAR(lags=3).fit(smooth_stream(300)).save(tmp_path / "bare.npz"))  # bare array
    setup = prepare_agent(AgentConfig(model_file=path, period_s=0.05))
    assert setup.config.period_s == 0.05
    assert len(setup.warnings) == 1 and "does not record the period" in setup.warnings[0]
    err = capsys.readouterr().err
    assert "warning" in err and path in err and "50 ms" in err
    assert prepare_agent(AgentConfig(model_file=path)).config.period_s == 0.02


def test_agent_refuses_a_model_for_another_number_of_joints(tmp_path):
    path = str(VAR(lags=2).fit(Trajectory(smooth_stream(300, d=4), 0.02)).save(tmp_path / "m4.npz"))
    with pytest.raises(ConfigError, match=r"m4\.npz.*forecasts 4 joints, 'agent.joint_count' "
                                          r"is 6"):
        Agent(AgentConfig(model_file=path), transport=Untouchable())
    assert prepare_agent(AgentConfig(model_file=path, joint_count=4)).config.period_s == 0.02


def test_ros_joint_names_that_differ_from_the_model_are_a_warning(tmp_path):
    names = ("a", "b", "c", "d", "e", "f")
    model = VAR(lags=2).fit(Trajectory(smooth_stream(300), 0.02, names))
    path = str(model.save(tmp_path / "m.npz"))
    setup = prepare_agent(AgentConfig(model_file=path, transport="ros1"))  # Niryo names
    assert len(setup.warnings) == 1 and "matched by position" in setup.warnings[0]
    same = prepare_agent(AgentConfig(model_file=path, transport={"kind": "ros1",
                                                                 "ros_joint_names": names}))
    assert same.warnings == []


def test_check_model_period_is_a_pure_rule():
    class Model:
        period_s_ = 0.1

    assert check_model_period(Model(), None, "m.npz") == (0.1, "")
    assert check_model_period(Model(), 0.1, "m.npz") == (0.1, "")
    with pytest.raises(ConfigError, match="m.npz"):
        check_model_period(Model(), 0.2, "m.npz")
    Model.period_s_ = None
    period, note = check_model_period(Model(), None, "m.npz")
    assert period == 0.02 and "m.npz" in note


def test_cli_agent_refuses_and_runs_at_the_model_period(model_150ms, tmp_path, capsys):
    from foreco.cli import main

    assert main(["agent", "--model-file", model_150ms, "--period-s", "0.02"]) == 2
    err = capsys.readouterr().err
    assert "trained at a period of 150 ms" in err and "'agent.period_s' is 20 ms" in err
    # without --period-s it runs at the model's (a process of its own: 'agent' freezes the gc)
    summary = tmp_path / "summary.json"
    done = subprocess.run([sys.executable, "-c", "import sys; from foreco.cli import main; "
                           "sys.exit(main())", "agent", "--model-file", model_150ms,
                           "--duration", "0.2", "--summary-file", str(summary)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    record = json.loads(summary.read_text())
    assert record["config"]["period_s"] == 0.15 and record["warnings"] == []


def test_a_bad_policy_stored_in_the_model_file_is_refused_naming_the_file(tmp_path):
    """load_forecaster checks only the stored policy's shape; the agent checks its meaning
    before any work and blames the model file, not 'agent.policy'."""
    model = VAR(lags=2).fit(smooth_stream(400))
    model.recovery_policy_ = {"limits": {"lower": [-1.0] * 5, "upper": [1.0] * 5}}
    path = model.save(tmp_path / "bad-policy.npz")
    with pytest.raises(ConfigError, match="policy stored in model file .*bad-policy.npz"):
        prepare_agent(AgentConfig(model_file=str(path), joint_count=6))
