"""``foreco agent`` as a real process on Zenoh and on ROS 1, wired the way the README says.

ROS 1: a plain rospy teleoperation node (this test process) publishes ``sensor_msgs/JointState``
at 50 Hz with a burst of lost commands; the agent process publishes one-point
``trajectory_msgs/JointTrajectory`` messages on the Niryo One's command topic, a status and a
telemetry topic. Zenoh: controller, agent and robot emulator are three processes, peers on
free TCP ports of 127.0.0.1 with authentication.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np

from foreco.runtime.net import free_tcp_port
from tests.runtime.live_helpers import (commands, key_file, model_file,  # noqa: F401
                                        read_json)

NIRYO_TOPIC = "/niryo_one_follow_joint_trajectory_controller/command"
NAMES = [f"joint_{j}" for j in range(1, 7)]


def _foreco(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", "import sys; from foreco.cli import main; "
                             "sys.exit(main())", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})


def _wait_for_line(proc: subprocess.Popen, words: str, timeout: float = 30.0) -> str:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        line = proc.stdout.readline()
        if words in line:
            return line
        if not line and proc.poll() is not None:
            break
    proc.kill()
    raise AssertionError(f"no {words!r} from {proc.args[3:]}: {proc.stderr.read()!r}")



def test_agent_process_between_a_ros_teleop_node_and_the_niryo_topic(ros_master, tmp_path,
                                                                     model_file):
    rospy, _ = ros_master
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    from trajectory_msgs.msg import JointTrajectory

    trajectories, statuses, telemetry = [], [], []
    subs = [rospy.Subscriber(NIRYO_TOPIC, JointTrajectory, trajectories.append, queue_size=500),
            rospy.Subscriber("/foreco/status", String, lambda m: statuses.append(m.data),
                             queue_size=500),
            rospy.Subscriber("/foreco/telemetry", String, lambda m: telemetry.append(m.data),
                             queue_size=50)]
    teleop = rospy.Publisher("/teleop/joint_command", JointState, queue_size=100)
    summary_file = tmp_path / "summary.json"
    agent = _foreco("agent", "--transport", "ros1", "--listen", "/teleop/joint_command",
                    "--robot", NIRYO_TOPIC, "--status", "/foreco/status",
                    "--telemetry", "/foreco/telemetry", "--model-file", str(model_file),
                    "--deadline-s", "0.3", "--summary-file", str(summary_file),
                    "--idle-timeout", "0.8", "--exit-on-idle")
    try:
        assert "listening on /teleop/joint_command" in _wait_for_line(agent, "listening on")
        end = time.monotonic() + 20
        while teleop.get_num_connections() < 1 or any(s.get_num_connections() < 1 for s in subs):
            assert time.monotonic() < end, (teleop.get_num_connections(),
                                            [s.get_num_connections() for s in subs],
                                            agent.poll())
            time.sleep(0.02)
        q, lost = commands(100), set(range(40, 45))
        # a teleoperation loop stamping each command with its period's scheduled time (this
        # test process may stall; the stamps, hence the numbers, do not)
        t0 = time.time_ns() + 50_000_000
        for i in range(100):
            due = t0 + i * 20_000_000
            time.sleep(max(0.0, (due - time.time_ns()) / 1e9))
            if i not in lost:
                message = JointState(name=NAMES, position=q[i].tolist())
                message.header.stamp = rospy.Time(nsecs=due)
                teleop.publish(message)
        assert agent.wait(timeout=30) == 0, agent.stderr.read()
        time.sleep(0.3)
    finally:
        if agent.poll() is None:
            agent.kill()
        for sub in subs:
            sub.unregister()
        teleop.unregister()
    summary = read_json(summary_file)
    assert summary["transport"] == "ros1" and summary["accepted"] == 95
    assert summary["robot_sent"] == summary["ticks"] == len(trajectories) == len(statuses)
    assert [statuses[i] for i in sorted(lost)] == ["FORECAST"] * 5
    assert statuses[:40] == ["ON_TIME"] * 40 and statuses[45:100] == ["ON_TIME"] * 55
    from foreco.forecast import load_forecaster
    from foreco.recovery import simulate

    model = load_forecaster(model_file)
    lags = model.history_length
    executed = np.array([message.points[0].positions for message in trajectories[:100]])
    for i, message in enumerate(trajectories[:100]):
        assert list(message.joint_names) == NAMES and len(message.points) == 1
        point = message.points[0]
        assert point.time_from_start.to_sec() == 0.02 and message.header.stamp.to_nsec() == 0
        if i in lost:  # the model's own forecast from the R commands the robot got before
            np.testing.assert_allclose(point.positions, model.predict(executed[i - lags:i])[0],
                                       rtol=0, atol=1e-12, err_msg=f"slot {i}")
            assert not np.allclose(point.positions, q[i], rtol=0, atol=1e-6)
        else:
            np.testing.assert_array_equal(point.positions, q[i])
    # and the stream is the simulator's for those losses
    delays = np.zeros(100)
    delays[sorted(lost)] = np.inf
    np.testing.assert_allclose(executed, simulate(q, delays, model, 0.3), rtol=0, atol=1e-12)
    line = json.loads(telemetry[-1])
    assert line["ticks"] > 0 and line["accepted"] <= 95


def test_controller_agent_robot_processes_over_zenoh(tmp_path, key_file):
    robot_port, agent_port = free_tcp_port(), free_tcp_port()
    robot_at, agent_at = f"tcp/127.0.0.1:{robot_port}", f"tcp/127.0.0.1:{agent_port}"
    states, summary_file = tmp_path / "states.npz", tmp_path / "summary.json"
    robot = _foreco("robot", "--transport", "zenoh", "--zenoh-listen", robot_at,
                    "--key-file", str(key_file), "--idle-timeout", "1.0", "-o", str(states))
    agent = controller = None
    try:
        assert "foreco/robot0/exec" in _wait_for_line(robot, "listening on")
        agent = _foreco("agent", "--transport", "zenoh", "--zenoh-listen", agent_at,
                        "--zenoh-connect", robot_at, "--robot", "foreco/robot0/exec",
                        "--key-file", str(key_file), "--robot-key-file", str(key_file),
                        "--deadline-s", "0.3", "--summary-file", str(summary_file),
                        "--idle-timeout", "0.8", "--exit-on-idle")
        assert "foreco/robot0/cmd" in _wait_for_line(agent, "listening on")
        controller = _foreco("controller", "--transport", "zenoh", "--zenoh-connect", agent_at,
                             "--key-file", str(key_file), "--source",
                             "synthetic:inexperienced:2000:1", "--start", "600",
                             "--duration", "2")
        assert controller.wait(timeout=60) == 0, controller.stderr.read()
        assert agent.wait(timeout=30) == 0, agent.stderr.read()
        assert robot.wait(timeout=30) == 0, robot.stderr.read()
    finally:
        for proc in (controller, agent, robot):
            if proc is not None and proc.poll() is None:
                proc.kill()
    summary = read_json(summary_file)
    assert summary["transport"] == "zenoh" and summary["authenticated"]
    assert summary["accepted"] == 100 and summary["on_time"] == 100 and summary["rejected"] == 0
    record = np.load(states)
    assert record["received"] == summary["robot_sent"] == summary["ticks"]
    assert record["rejected"] == 0
