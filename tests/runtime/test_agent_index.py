"""The agent's growing index (``agent.grow_index``): what a session received on time is added
to MotionMatch's index when it ends, and the next session plans from it."""

from __future__ import annotations

import numpy as np
import pytest

from foreco.data import Trajectory
from foreco.errors import ConfigError
from foreco.forecast import VAR, MotionMatch
from foreco.runtime.agent import Agent, IndexGrowth
from foreco.runtime.agent_config import AgentConfig
from foreco.runtime.wire import Command
from tests.conftest import smooth_stream
from tests.forecast.test_motion_match import pick_and_place

PERIOD = 0.02


@pytest.fixture(scope="module")
def mm_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("index") / "mm.npz"
    train = [Trajectory(s, PERIOD) for s in pick_and_place(6, seed=30)]
    MotionMatch(k=4, lead=0).fit(train).save(path)
    return path


def _agent(model_file, grow: bool, executed: list) -> Agent:
    config = AgentConfig(model_file=str(model_file), joint_count=3, period_s=PERIOD,
                         limits_robot="", grow_index=grow)
    return Agent(config, sink=lambda slot, q, status: executed.append((np.array(q), status.name)))


def _session(agent: Agent, q: np.ndarray, missed: np.ndarray) -> None:
    """Drive one session slot by slot on the agent's own clock: each command that is not
    missed arrives 1 ms after its send time, then its slot ticks at its due time."""
    from time import thread_time_ns

    agent._cpu_marks.append((0, thread_time_ns()))   # what the loop samples before a tick
    per = int(round(PERIOD * 1e9))
    sent0 = 1_000_000_000_000 + agent.ticks * per
    for slot in range(len(q)):
        if not missed[slot]:
            command = Command(seq=slot, sent_ns=sent0 + slot * per, joints=q[slot], gripper=0.0)
            agent._accept(command, sent0 + slot * per - agent._offset_ns + 1_000_000)
        due = agent._schedule.time_ns(slot)
        agent._tick(due, due)
    agent._end_session("idle")


def _motion() -> np.ndarray:
    """A motion the training data never showed (the task mirrored and run backwards)."""
    return np.ascontiguousarray(-pick_and_place(1, seed=31, noise=0.0)[0][::-1])


@pytest.mark.parametrize("grow", [True, False])
def test_the_next_session_plans_from_what_the_last_one_received(mm_file, grow):
    q = _motion()
    executed: list = []
    agent = _agent(mm_file, grow, executed)
    try:
        before = len(agent.forecaster.last_)
        _session(agent, q, np.zeros(len(q), dtype=bool))        # the operator, once, clean
        if grow:
            assert agent.index.wait(10.0)
        executed.clear()
        missed = np.zeros(len(q), dtype=bool)
        missed[100:140] = True                                   # then the same motion, lost
        _session(agent, q, missed)
    finally:
        agent._close_boxes()
    x = np.array([e[0] for e in executed])
    status = [e[1] for e in executed]
    assert status[100:140] == ["FORECAST"] * 40
    error = float(np.sqrt(np.mean((x[100:140] - q[100:140]) ** 2)))
    summary = agent.summary()
    if grow:
        # the first session's commands are one run in the index: an exact repetition
        assert summary["index"]["growths"] == 1 and summary["index"]["segments_added"] == 1
        assert summary["index"]["commands_added"] == len(q)
        assert summary["index"]["windows_in_use"] == before + len(q) - 5
        assert any(e["event"] == "index grown" for e in summary["events"])
        assert error < 1e-9, error
    else:
        assert summary["index"] is None and len(agent.forecaster.last_) == before
        assert error > 0.01, error       # the fit's index alone does not know this motion


def test_runs_split_at_misses_and_short_runs_are_left_out():
    model = MotionMatch(k=4, lead=0).fit(pick_and_place(3, seed=32))
    growth = IndexGrowth(model)
    q = np.arange(60.0)[:, None] * np.ones((1, 3)) * 1e-3
    on_time = np.ones(60, dtype=bool)
    on_time[[20, 24]] = False           # runs 0-19 (20), 21-23 (3: too short), 25-59 (35)
    for slot in range(60):
        if on_time[slot]:
            growth.arrived(slot, q[slot])
        growth.ticked(slot, bool(on_time[slot]))
    growth.session_ended(model)
    assert growth.wait(10.0)
    grown = growth.take()
    assert growth.take() is None                     # taken once
    assert growth.segments_added == 2 and growth.commands_added == 55
    added = grown.indexed_segments()[-2:]
    np.testing.assert_array_equal(added[0], q[:20])
    np.testing.assert_array_equal(added[1], q[25:])
    assert len(model.indexed_segments()) == 3       # the running model is not touched


def test_grow_index_needs_a_growing_model_and_a_bool(tmp_path):
    var_file = tmp_path / "var.npz"
    VAR(lags=2).fit(pick_and_place(2, seed=33)).save(var_file)
    with pytest.raises(ConfigError, match=r"'agent.grow_index' is true but the model \(VAR"):
        Agent(AgentConfig(model_file=str(var_file), joint_count=3, period_s=PERIOD,
                          limits_robot="", grow_index=True))
    with pytest.raises(ConfigError, match="'agent.grow_index' must be true or false, got 'yes'"):
        AgentConfig(grow_index="yes")


def test_cli_grow_index_with_a_var_model_fails_before_any_work(tmp_path, capsys):
    from foreco.cli import main

    var_file = tmp_path / "var.npz"
    VAR(lags=2).fit(Trajectory(smooth_stream(300), PERIOD)).save(var_file)   # 6 joints
    assert main(["agent", "--model-file", str(var_file), "--grow-index"]) == 2
    assert "'agent.grow_index' is true but the model (VAR" in capsys.readouterr().err


def test_the_running_agent_prepares_plans_between_ticks(mm_file, monkeypatch, tmp_path):
    from foreco.recovery import RecoveryCore
    from foreco.runtime.link import LinkConfig
    from tests.runtime.live_helpers import Pipeline, status_total

    calls = []
    original = RecoveryCore.prepare
    monkeypatch.setattr(RecoveryCore, "prepare",
                        lambda self: calls.append(original(self)) or calls[-1])
    q = np.ascontiguousarray(pick_and_place(1, seed=35, noise=0.0)[0][:120])
    link = LinkConfig(mode="bursts", n_commands=len(q), burst_len=10, n_bursts=2, min_gap=30,
                      margin=20, seed=6)
    pipe = Pipeline(q, link, model_file=str(mm_file), joint_count=3, period_s=PERIOD,
                    deadline_s=0.1, limits_robot="")
    summary = pipe.run()
    assert summary["ticks"] == status_total(summary) and summary["forecast"] >= 20
    # a plan made ahead once per on-time slot from R = 5 commands on (measured: 96 of 100;
    # a loop running behind would skip a few), never twice for one slot
    made = sum(calls)
    assert summary["on_time"] - 4 - 5 <= made <= summary["on_time"] - 4 and False in calls
