"""The live runtime over UDP, Zenoh and ROS 1: the same inputs execute the same stream.

Zenoh runs as peers on free TCP ports of 127.0.0.1 with scouting off; ROS 1 under the session's
own ``roscore`` on 127.0.0.1 (``ros_master``, skipped with the reason where ROS is absent).
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from foreco.errors import ConfigError
from foreco.runtime.agent import Agent
from foreco.runtime.agent_config import AgentConfig, prepare_agent
from foreco.runtime.link import LinkConfig
from foreco.runtime.live import run_pipeline
from foreco.runtime.protocol import Command, encode
from foreco.runtime.transport import QueueInbox, TransportConfig, open_transport
from foreco.runtime.net import free_tcp_port
from tests.runtime.live_helpers import KEY, commands, key_file, model_file  # noqa: F401

N = 150
LINK = LinkConfig(mode="bursts", n_commands=N, burst_len=5, n_bursts=3, min_gap=20, margin=20,
                  seed=3)


def _run(kind: str, model_file, key_file=None) -> dict:
    # a generous deadline: equality of streams is about the data path, not this machine's timing
    # (four loops in one interpreter on 2 cores stall now and then by up to ~0.2 s)
    config = AgentConfig(model_file=str(model_file), deadline_s=0.3,
                         key_file=None if key_file is None else str(key_file))
    for attempt in range(3):
        try:
            return run_pipeline(commands(N), LINK, prepare_agent(config),
                                key=None if key_file is None else KEY, transport=kind)
        except ConfigError as error:
            # the free port picked for the Zenoh router can be taken by a test on the other
            # xdist worker before the router binds it (seen in CI): pick another and retry
            if "Address already in use" not in str(error) or attempt == 2:
                raise
    raise AssertionError("unreachable")


@pytest.fixture(scope="module")
def udp_run(model_file):
    return _run("udp", model_file)


def _assert_same_stream(result: dict, reference: dict) -> None:
    np.testing.assert_array_equal(result["executed"][:N], reference["executed"][:N])
    assert result["status"][:N] == reference["status"][:N]


def assert_the_recovery_rule(result: dict, model_file) -> None:
    """The executed stream is the recovery rule's, checked against the model itself (not
    against another live run): every on-time slot executes its command, every lost slot the
    model's own forecast from the R commands executed before it, and the whole stream is what
    ``simulate`` gives for the link's delays (one plain VAR: bit for bit)."""
    from foreco.forecast import load_forecaster
    from foreco.recovery import Status, simulate_detailed

    model, q, delays = load_forecaster(model_file), commands(N), _delays()
    executed, status = result["executed"][:N], result["status"][:N]
    lost = np.flatnonzero(np.isinf(delays))
    assert len(lost) == 15 and lost.min() >= model.history_length
    assert [status[i] for i in lost] == ["FORECAST"] * 15
    on_time = np.setdiff1d(np.arange(N), lost)
    assert [status[i] for i in on_time] == ["ON_TIME"] * len(on_time)
    np.testing.assert_array_equal(executed[on_time], q[on_time])
    lags = model.history_length
    for i in lost:
        np.testing.assert_allclose(executed[i], model.predict(executed[i - lags:i])[0],
                                   rtol=0, atol=1e-12, err_msg=f"slot {i}")
        assert not np.allclose(executed[i], q[i], rtol=0, atol=1e-6)  # not the lost command
    sim = simulate_detailed(q, delays, model, 0.3)
    np.testing.assert_array_equal(executed, sim.executed)
    assert status == [Status(k).name for k in sim.status]


def test_udp_reference_forecasts_the_bursts(udp_run, model_file):
    assert udp_run["link"]["dropped"] == 15
    assert_the_recovery_rule(udp_run, model_file)


def _delays():
    from foreco.runtime.link import link_delays

    return link_delays(LINK)


def test_zenoh_executes_the_udp_stream(udp_run, model_file):
    result = _run("zenoh", model_file)
    assert_the_recovery_rule(result, model_file)
    _assert_same_stream(result, udp_run)
    assert result["agent"]["transport"] == "zenoh"
    assert result["link"]["dropped"] == 15 and result["robot"]["received"] >= N


def test_zenoh_authenticated_executes_the_udp_stream(udp_run, model_file, key_file):
    result = _run("zenoh", model_file, key_file)
    assert_the_recovery_rule(result, model_file)
    _assert_same_stream(result, udp_run)
    assert result["agent"]["authenticated"] and result["agent"]["rejected"] == 0


def test_ros1_executes_the_udp_stream(udp_run, model_file, ros_master):
    result = _run("ros1", model_file)
    assert_the_recovery_rule(result, model_file)
    _assert_same_stream(result, udp_run)
    assert result["agent"]["transport"] == "ros1"
    assert result["agent"]["transport_drops"] == {}
    # the robot got one JointTrajectory per tick (and executed them: its record has the stream)
    assert len(result["robot"]["arrivals"]) == result["agent"]["ticks"]


def test_zenoh_forged_datagrams_are_rejected(model_file, key_file):
    """Zenoh carries the UDP protocol unchanged: an untrusted peer's samples are refused."""
    q = commands(40)
    listen = f"tcp/127.0.0.1:{free_tcp_port()}"
    agent_side = open_transport(TransportConfig(kind="zenoh", zenoh_listen=(listen,)))
    attacker = open_transport(TransportConfig(kind="zenoh", zenoh_connect=(listen,)))
    executed = []
    agent = Agent(AgentConfig(key_file=str(key_file), listen="foreco/test/cmd", deadline_s=0.3,
                              idle_timeout_s=0.4, exit_on_idle=True),
                  sink=lambda s, x, st: executed.append(np.array(x)), transport=agent_side)
    out = attacker.outbox("foreco/test/cmd")
    try:
        assert out.wait_ready(5.0)
        import threading

        summary = {}
        thread = threading.Thread(target=lambda: summary.update(agent.run()))
        thread.start()
        t0, evil = time.time_ns(), np.full(6, 0.5)
        for seq in range(40):
            sent = t0 + seq * 20_000_000
            out.send(encode(Command(seq=seq, sent_ns=sent, joints=q[seq], gripper=0.0), key=KEY))
            out.send(encode(Command(seq=seq + 1, sent_ns=sent, joints=evil, gripper=0.0),
                            key=b"a different key of 32 bytes long"))
            out.send(encode(Command(seq=seq + 1, sent_ns=sent, joints=evil, gripper=0.0)))
            time.sleep(max(0.0, (sent + 20_000_000 - time.time_ns()) / 1e9))  # no drift
        thread.join(timeout=20)
    finally:
        agent_side.close()
        attacker.close()
    assert not any(np.array_equal(x, evil) for x in executed)
    np.testing.assert_array_equal(np.array(executed[:40]), q)
    assert summary["received"] == 120, summary
    assert summary["rejections"] == {"bad_tag": 40, "missing_tag": 40}



# ------------------------------------------------------------------ ROS message translation
def test_ros1_malformed_messages_are_counted_not_executed(ros_master):
    rospy, _ = ros_master
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    names = [f"joint_{j}" for j in range(1, 7)]
    transport = open_transport(TransportConfig(kind="ros1"))
    try:
        inbox = transport.inbox("/foreco_test/malformed", "commands", 0.02)
        executed_in = transport.inbox("/foreco_test/malformed_exec", "executed", 0.02)
        unstamped_in = transport.inbox("/foreco_test/unstamped", "commands", 0.02)
        pub = rospy.Publisher("/foreco_test/malformed", JointState, queue_size=50)
        pub_exec = rospy.Publisher("/foreco_test/malformed_exec", JointTrajectory, queue_size=50)
        pub_unstamped = rospy.Publisher("/foreco_test/unstamped", JointState, queue_size=50)
        _wait_connected(pub, pub_exec, pub_unstamped)
        now = rospy.Time(nsecs=time.time_ns())
        good = JointState(name=list(reversed(names)), position=[0.6, 0.5, 0.4, 0.3, 0.2, 0.1])
        good.header.stamp = now
        pub.publish(good)
        pub.publish(JointState(name=names[:5], position=[0.1] * 5))        # a joint missing
        pub.publish(JointState(name=names, position=[0.1] * 5))            # lengths disagree
        pub.publish(JointState(name=names, position=[0.1, 0.2]))          # too short, unnamed
        for _ in range(3):  # a wholly unstamped stream: numbered by receipt, in order
            pub_unstamped.publish(JointState(name=[], position=[0.1] * 6))  # unnamed: in order
            time.sleep(0.02)
        pub_exec.publish(JointTrajectory(joint_names=names, points=[]))    # no point
        pub_exec.publish(JointTrajectory(joint_names=names, points=[
            JointTrajectoryPoint(positions=[0.0] * 6), JointTrajectoryPoint(positions=[0.2] * 6)]))
        got = _collect(inbox, 1)
        got_exec = _collect(executed_in, 1)
        got_unstamped = _collect(unstamped_in, 3)
    finally:
        transport.close()
    assert inbox.counters["missing_joints"] == 3 and len(got) == 1 and len(got_exec) == 1
    assert unstamped_in.counters["unstamped"] == 3 and len(got_unstamped) == 3
    assert executed_in.counters["no_points"] == 1
    from foreco.runtime.protocol import peek

    first = peek(got[0][0])
    np.testing.assert_array_equal(first.joints, [0.1, 0.2, 0.3, 0.4, 0.5, 0.6])  # by name
    assert first.sent_ns == now.to_nsec() and first.seq == inbox.seq_origin
    np.testing.assert_array_equal(peek(got_exec[0][0]).joints, np.full(6, 0.2))  # last point
    seqs = [peek(data).seq for data, _ in got_unstamped]
    assert seqs[0] == inbox.seq_origin and seqs == sorted(set(seqs))


def _wait_connected(*publishers, timeout=10.0):
    end = time.monotonic() + timeout
    while any(p.get_num_connections() < 1 for p in publishers):
        assert time.monotonic() < end, "ROS subscriber never connected"
        time.sleep(0.01)


def _collect(inbox, count, timeout=10.0):
    got, end = [], time.monotonic() + timeout
    while len(got) < count and time.monotonic() < end:
        if inbox.wait(0.05):
            got += inbox.drain()
    time.sleep(0.2)  # anything else still in flight
    got += inbox.drain()
    return got


def test_ros1_nan_reaches_the_decoder_and_is_rejected(ros_master):
    """Values are checked by the same decoder as on UDP: NaN is rejected as non_finite."""
    from foreco.runtime.protocol import Decoder

    rospy, _ = ros_master
    from sensor_msgs.msg import JointState

    transport = open_transport(TransportConfig(kind="ros1"))
    try:
        inbox = transport.inbox("/foreco_test/nan", "commands", 0.02)
        pub = rospy.Publisher("/foreco_test/nan", JointState, queue_size=10)
        _wait_connected(pub)
        message = JointState(name=[f"joint_{j}" for j in range(1, 7)],
                             position=[0.1, float("nan"), 0.1, 0.1, 0.1, 0.1])
        message.header.stamp = rospy.Time(nsecs=time.time_ns())
        pub.publish(message)
        got = _collect(inbox, 1)
    finally:
        transport.close()
    decoder = Decoder(6)
    assert [decoder.decode(data) for data, _ in got] == [None]
    assert decoder.rejections["non_finite"] == 1


# ------------------------------------------------------------------ pieces without a network
def test_stamp_sequencer_keeps_numbers_under_late_sends():
    from foreco.runtime.ros1 import StampSequencer

    origin, period = StampSequencer.origin, 20_000_000
    base = 1_700_000_000_000_000_000
    rng = np.random.default_rng(0)
    # the first command 3 ms late, then on schedule or up to 13 ms late (one-sided jitter),
    # and a few 1.5 ms early (4.5 ms before the first one's phase: within the quarter period)
    late = np.concatenate([[3_000_000], rng.integers(0, 13_000_000, size=499)])
    late[rng.choice(np.arange(1, 500), size=20, replace=False)] = -1_500_000
    sequencer = StampSequencer(0.02)
    seqs = [sequencer.seq(base + i * period + int(late[i])) for i in range(500)]
    assert seqs == [origin + i for i in range(500)]
    # a command sent before the first one that arrived (delayed on the way): one below
    assert sequencer.seq(base - period) == origin - 1


def test_stamp_sequencer_drops_a_slot_conflict_instead_of_faking_a_restart():
    from foreco.runtime.ros1 import StampSequencer

    origin, period, base = StampSequencer.origin, 20_000_000, 10**18
    sequencer = StampSequencer(0.02)
    assert sequencer.seq(base) == origin
    assert sequencer.seq(base + period + 17_000_000) == origin + 2   # 17 ms late: next slot
    assert sequencer.seq(base + 2 * period) is None                  # its own slot is taken
    assert sequencer.seq(base + 3 * period) == origin + 3            # back on the grid


def test_stamp_sequencer_follows_a_late_first_command_and_a_phase_shift():
    from foreco.runtime.ros1 import StampSequencer

    origin, period, base = StampSequencer.origin, 20_000_000, 10**18
    sequencer = StampSequencer(0.02)
    # the first command 12 ms late, then on the grid: numbered 0, 1, 2, ...
    stamps = [base + 12_000_000] + [base + i * period for i in range(1, 100)]
    assert [sequencer.seq(t) for t in stamps] == [origin + i for i in range(100)]
    # rospy.Rate re-anchors after an overrun: the phase moves 16 ms later for good
    shifted = [base + i * period + 16_000_000 for i in range(100, 300)]
    seqs = [sequencer.seq(t) for t in shifted]
    assert None not in seqs and all(b > a for a, b in zip(seqs, seqs[1:]))
    assert seqs[-1] - seqs[0] == 199 and seqs[0] in (origin + 100, origin + 101)


def test_queue_inbox_drops_the_oldest_when_full_and_counts_it():
    inbox = QueueInbox("test", capacity=3)
    assert not inbox.wait(0.0)
    for i in range(5):
        inbox.put(bytes([i]), received_ns=i)
    assert inbox.wait(0.0)
    assert inbox.drain() == [(bytes([2]), 2), (bytes([3]), 3), (bytes([4]), 4)]
    assert inbox.counters["overflow"] == 2


@pytest.mark.parametrize("kwargs, words", [
    (dict(kind="tcp"), "'transport' must be one of"),
    (dict(kind="zenoh", zenoh_mode="router"), "'zenoh_mode'"),
    (dict(kind="zenoh", zenoh_mode="client"), "names no router"),
    (dict(zenoh_listen="tcp/127.0.0.1:7447"), "'zenoh_listen' must be a list"),
    (dict(ros_joint_names=("a", "a")), "distinct"),
    (dict(ros_input_type="Twist"), "'ros_input_type'"),
])
def test_transport_config_errors_name_the_field(kwargs, words):
    with pytest.raises(ConfigError, match=words):
        TransportConfig(**kwargs)


def test_agent_config_refuses_keys_and_wrong_joint_names_on_ros1(key_file):
    with pytest.raises(ConfigError, match="no authentication"):
        AgentConfig(transport="ros1", key_file=str(key_file))
    with pytest.raises(ConfigError, match="names 2 joints"):
        AgentConfig(transport={"kind": "ros1", "ros_joint_names": ["a", "b"]})
    with pytest.raises(ConfigError, match="unknown key"):
        AgentConfig(transport={"kind": "ros1", "ros_jonts": ["a"]})
    assert AgentConfig(transport="ros1").listen_address == "/foreco/cmd"
    assert AgentConfig(transport="zenoh").listen_address == "foreco/robot0/cmd"


def test_bad_zenoh_key_expression_fails_at_start_up():
    with open_transport(TransportConfig(kind="zenoh")) as transport:
        with pytest.raises(ConfigError, match="key expression"):
            transport.inbox("/foreco/cmd")


def test_bad_ros_topic_fails_at_start_up(ros_master):
    with open_transport(TransportConfig(kind="ros1")) as transport:
        with pytest.raises(ConfigError, match="ROS topic name"):
            transport.outbox("foreco cmd")


def test_agent_toml_transport_table_and_cli_override(tmp_path):
    from foreco.runtime.agent_config import load_agent_config

    path = tmp_path / "agent.toml"
    path.write_text('[agent]\nlisten = "foreco/arm1/cmd"\nrobot = "foreco/arm1/exec"\n'
                    '[agent.transport]\nkind = "zenoh"\nzenoh_listen = ["tcp/127.0.0.1:7447"]\n')
    config = load_agent_config(path)
    assert config.transport == TransportConfig(kind="zenoh", zenoh_listen=("tcp/127.0.0.1:7447",))
    assert config.listen_address == "foreco/arm1/cmd"
    overridden = load_agent_config(path, transport=TransportConfig(kind="zenoh",
                                                                   zenoh_mode="client",
                                                                   zenoh_connect=("tcp/r:7447",)))
    assert overridden.transport.zenoh_mode == "client" and overridden.robot == "foreco/arm1/exec"
    path.write_text('[agent]\ntransport = "ros2"\n')
    with pytest.raises(ConfigError, match="'transport' must be one of"):
        load_agent_config(path)

