"""The runtime on another arm (issue 12): a recording mapped into the robot's joints where it
enters, the agent's decoder bounded by the limits the policy uses (never below the recording),
and ``foreco live`` scoring end-effector errors with that arm's kinematics.

The Piper recording maps joint5's clipped -100..100 onto the firmware's +-70 degrees = 1.2217
rad, 1.73 mrad above the URDF's rounded 1.22 rad: over a perfect link every one of those
commands must still run as sent. The wire path (encode, the agent's Decoder, RecoveryCore) is
driven in process, without sockets.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np
import pytest

from foreco.errors import ConfigError
from foreco.recovery import RecoveryCore
from foreco.robot import load_robot
from foreco.runtime.agent_config import AgentConfig, prepare_agent
from foreco.runtime.live import LiveConfig, live_agent_config, resolve_live
from foreco.runtime.protocol import Command, encode

from ..data.lerobot_folder import write_lerobot

PIPER_COLUMNS = tuple(f"joint_{k}.pos" for k in range(1, 7)) + ("gripper.pos",)
REAL = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "real" / \
    "piper-leader-follower" / "dataset"
POLICIES = {"plain": None, "limits": {"limits": {}},
            "fade+limits+rejoin": {"fade": {"after": 5}, "limits": {}, "rejoin": {}}}


def _piper_values(length: int, episode: int) -> np.ndarray:
    """-100 .. 100 per joint as the LeRobot follower records it; joint_5 rests clipped at 100
    (the firmware's 70 degrees) in the middle of each episode."""
    t = np.arange(length) / 15.0
    cols = [60.0 * np.sin(0.4 * (j + 1) * t + episode) for j in range(6)]
    cols[4] = np.clip(130.0 * np.sin(np.pi * np.arange(length) / (length - 1)), -100, 100)
    cols.append(50.0 + 50.0 * np.sin(0.2 * t))
    return np.column_stack(cols).astype(np.float32)


@pytest.fixture
def piper_folder(tmp_path) -> Path:
    lengths = (60, 45, 50)
    return write_lerobot(tmp_path / "piper", lengths, files=1, fps=15, names=PIPER_COLUMNS,
                         values=[_piper_values(n, e) for e, n in enumerate(lengths)])


def perfect_link(setup, commands: np.ndarray, period_s: float):
    """Every command through the agent's wire gate and recovery core, arriving at its send
    time: encoded, decoded by ``setup.decoder``, offered to the core, ticked."""
    core = RecoveryCore(setup.forecaster, period_s, setup.config.deadline_s,
                        initial=commands[0], policy=setup.policy)
    t0 = time.time_ns()
    executed, status = [], []
    for seq, q in enumerate(commands):
        sent_ns = t0 + int(round(seq * period_s * 1e9))
        command = setup.decoder.decode(encode(Command(seq, sent_ns, q, 0.0)))
        if command is not None:
            core.on_command(seq, command.joints, seq * period_s)
        x, st = core.tick(seq)
        executed.append(x)
        status.append(st.name)
    return np.array(executed), status


def _live(source: Path, robot: str = "piper"):
    config, replay = resolve_live(LiveConfig(source=str(source), robot=robot,
                                             scenarios=("perfect",), duration_s=1.0))
    return config, replay, load_robot(robot)


def test_the_live_agent_executes_every_piper_command_as_sent(piper_folder):
    from foreco.forecast import VAR

    config, replay, robot = _live(piper_folder)
    assert replay.joint_names == robot.joint_names and "mapped into the joints" in replay.note
    above = int(np.sum(replay.commands[:, 4] > robot.upper[4]))
    assert above > 20                         # joint5 at the firmware's 70 degrees
    assert replay.commands[:, 4].max() == pytest.approx(np.radians(70.0), abs=1e-6)
    base = live_agent_config(config, replay, robot)
    assert base.limits_robot == "piper" and base.limits["upper"][4] > np.radians(70.0)
    segments = [replay.commands[replay.segment == k] for k in range(replay.n_segments)]
    var = VAR(lags=3).fit(segments)
    for name, policy in POLICIES.items():
        setup = prepare_agent(dataclasses.replace(base, policy=policy))
        for forecaster in (setup.forecaster, var):
            setup.decoder.guard.reset()  # a fresh controller each run, as run_live does
            setup.decoder.reset_counters()
            executed, status = perfect_link(dataclasses.replace(setup, forecaster=forecaster),
                                            replay.commands, replay.period_s)
            assert setup.decoder.rejected == 0, name
            np.testing.assert_array_equal(executed, replay.commands, err_msg=name)
            assert set(status) == {"ON_TIME"}, name


def test_decoder_bounds_are_the_limits_the_policy_uses(piper_folder):
    config, replay, robot = _live(piper_folder)
    base = live_agent_config(config, replay, robot)
    over = int(np.sum(replay.commands[:, 4] > robot.upper[4] + 1e-6))
    # the URDF alone at the former 1e-6 rad slack refuses the operator's commands at the stop
    urdf = prepare_agent(AgentConfig(period_s=replay.period_s, limits_robot="piper",
                                     limits_tolerance=1e-6))
    perfect_link(urdf, replay.commands, replay.period_s)
    assert urdf.decoder.rejected == urdf.decoder.rejections["out_of_limits"] == over > 0
    # the default slack (5 mrad: URDF limits are written rounded) takes them
    rounded = prepare_agent(AgentConfig(period_s=replay.period_s, limits_robot="piper"))
    assert rounded.config.limits_tolerance == 0.005 == rounded.decoder.tolerance
    executed, _ = perfect_link(rounded, replay.commands, replay.period_s)
    assert rounded.decoder.rejected == 0
    np.testing.assert_array_equal(executed, replay.commands)
    # bounds: the policy's limits, else agent.limits, else the URDF
    np.testing.assert_array_equal(rounded.decoder.limits[1], robot.upper)
    data = prepare_agent(base)
    np.testing.assert_array_equal(data.decoder.limits[1], base.limits["upper"])
    tight = dict(base.limits, upper=[u - 0.1 for u in base.limits["upper"]])
    own = prepare_agent(dataclasses.replace(base, policy={"limits": tight}))
    np.testing.assert_array_equal(own.decoder.limits[1], tight["upper"])
    np.testing.assert_array_equal(own.policy.limits.upper, tight["upper"])
    # a limits switch without values starts from agent.limits (not the Niryo One's URDF)
    assert prepare_agent(dataclasses.replace(base, policy={"limits": {}})).policy.limits.upper \
        == tuple(base.limits["upper"])


def test_agent_limits_settings_are_checked():
    good = {"lower": [-1.0] * 6, "upper": [1.0] * 6, "velocity": [2.0] * 6,
            "acceleration": [9.0] * 6}
    with pytest.raises(ConfigError, match="'agent.limits' must be a table of exactly"):
        prepare_agent(AgentConfig(limits={"lower": [-1.0] * 6, "upper": [1.0] * 6}))
    with pytest.raises(ConfigError, match="'agent.limits' are for 3 joints"):
        prepare_agent(AgentConfig(limits={k: v[:3] for k, v in good.items()}))
    with pytest.raises(ConfigError, match="'agent.limits': 'limits.lower' must be finite"):
        prepare_agent(AgentConfig(limits=dict(good, lower=[2.0] * 6)))
    with pytest.raises(ConfigError, match="'agent.limits_tolerance' must be a number >= 0"):
        AgentConfig(limits_tolerance=-1e-3)
    with pytest.raises(ConfigError, match="'agent.limits' must be a table"):
        AgentConfig(limits=[1, 2])
    assert prepare_agent(AgentConfig(limits=good, limits_tolerance=0.0)).decoder.limits[0] \
        .tolist() == good["lower"]


def test_live_metrics_use_the_robots_kinematics():
    from foreco.experiments.metrics import rmse_mm
    from foreco.runtime.live_report import run_metrics
    from foreco.runtime.servo import ServoConfig

    rng = np.random.default_rng(3)
    commands = np.cumsum(rng.normal(0, 0.01, (40, 6)), axis=0) + [0, 1.5, -1.5, 0, 0.5, 0]
    executed = commands + rng.normal(0, 0.02, commands.shape)
    servo = ServoConfig(n_joints=6, period_s=0.05, initial_position=tuple(commands[0]))
    result = {"robot": {"q": executed, "arrivals": np.zeros((0, 2), dtype=np.int64)},
              "executed": executed, "status": ["ON_TIME"] * 40,
              "agent": {"late": 0, "agent_deadline_misses": 0, "tick_lateness": {},
                        "events": [], "ticks": 40}}
    piper, niryo = load_robot("piper"), load_robot("niryo_one")
    got = run_metrics(commands, result, servo, piper)["rmse_commands_mm"]
    assert got == pytest.approx(rmse_mm(piper.forward_kinematics(commands),
                                        piper.forward_kinematics(executed)))
    assert got != pytest.approx(run_metrics(commands, result, servo)["rmse_commands_mm"])
    assert run_metrics(commands, result, servo, "piper")["rmse_commands_mm"] == got
    assert niryo.name != piper.name


def test_foreco_live_on_a_piper_recording(piper_folder, tmp_path):
    from foreco.cli import main
    from foreco.data.lerobot import load_lerobot
    from foreco.forecast import VAR

    robot = load_robot("piper")
    model = VAR(lags=3).fit(robot.map_recording(load_lerobot(piper_folder)))
    path = model.save(tmp_path / "var3.npz")
    out = tmp_path / "live"
    assert main(["live", "--duration", "1.4", "--scenarios", "perfect", "--source",
                 str(piper_folder), "--robot", "piper", "--start", "20", "--model-file",
                 str(path), "--output-dir", str(out), "--no-figure"]) == 0
    (out,) = out.glob("live-*")  # each run writes into a new live-<timestamp> folder
    data = json.loads((out / "live.json").read_text())
    assert data["config"]["robot"] == "piper" and "mapped into the joints" in data["notes"][0]
    assert "kinematics of `piper`" in (out / "live.md").read_text()
    for run in data["runs"]:
        assert run["agent"]["rejected"] == 0 and run["rmse_commands_mm"] is not None
    with pytest.raises(ConfigError, match="'live.robot'"):
        LiveConfig(robot="")


def test_controller_sends_the_recording_in_the_robots_joints(piper_folder, capsys):
    import socket

    from foreco.cli import main
    from foreco.data.lerobot import load_lerobot
    from foreco.runtime.protocol import peek

    mapped = load_robot("piper").map_recording(load_lerobot(piper_folder))[0].q
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.settimeout(5.0)
    try:
        assert main(["controller", "--source", str(piper_folder), "--robot", "piper",
                     "--duration", "0.2", "--target", f"127.0.0.1:{sink.getsockname()[1]}"]) == 0
        got = [peek(sink.recv(4096)) for _ in range(3)]  # 0.2 s at 66.7 ms
    finally:
        sink.close()
    np.testing.assert_array_equal([c.joints for c in got], mapped[:3])
    assert "mapped into the joints" in capsys.readouterr().out


# -- the real Piper recording ------------------------------------------------------------------
@pytest.mark.skipif(not (REAL / "meta" / "info.json").is_file(),
                    reason=f"the Piper recording is not at {REAL} (a shared data set)")
def test_the_real_piper_recording_runs_as_sent_over_a_perfect_link():
    """All 55 episodes as ``foreco live`` replays them (joins held 1 s), every command through
    the live agent's decoder and core, for the plain policy and every switch at once."""
    from foreco.data.lerobot import load_lerobot

    config, replay, robot = _live(REAL)
    recorded = np.vstack([s.q for s in robot.map_recording(load_lerobot(REAL))])
    above = recorded[:, 4] > robot.upper[4]
    assert int(above.sum()) == 1109
    assert (recorded[:, 4].max() - robot.upper[4]) * 1e3 == pytest.approx(1.73, abs=0.01)
    base = live_agent_config(config, replay, robot)
    for name in ("plain", "fade+limits+rejoin"):
        setup = prepare_agent(dataclasses.replace(base, policy=POLICIES[name]))
        executed, status = perfect_link(setup, replay.commands, replay.period_s)
        assert setup.decoder.rejected == 0, name
        np.testing.assert_array_equal(executed, replay.commands, err_msg=name)
        assert status.count("ON_TIME") == len(replay.commands), name
