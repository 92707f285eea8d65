"""ROS bag loading: bags written here with rosbags' writers (ROS 1, ROS 2 sqlite3 and MCAP)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags")

from rosbags.rosbag1 import Writer as Writer1  # noqa: E402
from rosbags.rosbag2 import StoragePlugin, Writer as Writer2  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from foreco.data import check_quality, load_rosbag, load_trajectory  # noqa: E402
from foreco.errors import ConfigError, DataError  # noqa: E402

STORES = {"ros1": get_typestore(Stores.ROS1_NOETIC), "sqlite3": get_typestore(Stores.ROS2_HUMBLE),
          "mcap": get_typestore(Stores.ROS2_HUMBLE)}
KINDS = tuple(STORES)
JS = "sensor_msgs/msg/JointState"
JT = "trajectory_msgs/msg/JointTrajectory"
T0 = 1_700_000_000 * 10**9          # an absolute stamp, as a robot would record
MS = 1_000_000


# -- writing bags -----------------------------------------------------------------------------
def _time(ts, cls: str, ns: int):
    return ts.types[cls](sec=ns // 10**9, nanosec=ns % 10**9)


def _header(ts, ns: int):
    header = ts.types["std_msgs/msg/Header"]
    stamp = _time(ts, "builtin_interfaces/msg/Time", ns)
    if "seq" in header.__dataclass_fields__:
        return header(seq=0, stamp=stamp, frame_id="")
    return header(stamp=stamp, frame_id="")


def joint_state(ts, stamp_ns: int, names, positions):
    return ts.types[JS](header=_header(ts, stamp_ns), name=list(names),
                        position=np.asarray(positions, dtype=np.float64),
                        velocity=np.zeros(0), effort=np.zeros(0))


def joint_trajectory(ts, stamp_ns: int, names, points):
    """``points``: (positions, time_from_start_ns) pairs."""
    point = ts.types["trajectory_msgs/msg/JointTrajectoryPoint"]
    empty = np.zeros(0)
    return ts.types[JT](
        header=_header(ts, stamp_ns), joint_names=list(names),
        points=[point(positions=np.asarray(p, dtype=np.float64), velocities=empty,
                      accelerations=empty, effort=empty,
                      time_from_start=_time(ts, "builtin_interfaces/msg/Duration", tfs))
                for p, tfs in points])


def write_bag(tmp_path: Path, kind: str, messages, topic: str = "/joint_states",
              msgtype: str = JS, name: str = "rec") -> Path:
    """Write ``messages`` ((record_ns, message) pairs) on ``topic``; returns the bag path."""
    ts = STORES[kind]
    if kind == "ros1":
        path = tmp_path / f"{name}.bag"
        writer, serialize = Writer1(path), ts.serialize_ros1
    else:
        path = tmp_path / name
        plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
        writer, serialize = Writer2(path, version=9, storage_plugin=plugin), ts.serialize_cdr
    with writer:
        connection = writer.add_connection(topic, msgtype, typestore=ts)
        for record_ns, message in messages:
            writer.write(connection, record_ns, serialize(message, msgtype))
    return path


def motion(n: int, d: int = 3, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.cumsum(rng.normal(0, 0.01, size=(n, d)), axis=0) + rng.uniform(-1, 1, d)


def state_bag(tmp_path, kind, q, stamps_ns, names=("a", "b", "c"), **kwargs) -> Path:
    ts = STORES[kind]
    return write_bag(tmp_path, kind, [(t, joint_state(ts, t, names, row))
                                      for t, row in zip(stamps_ns, q)], **kwargs)


def every(n: int, step_ms: float = 20, start: int = T0) -> list[int]:
    return [start + int(round(k * step_ms * MS)) for k in range(n)]


# -- round trips ------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("msgtype", [JS, JT])
def test_round_trip(tmp_path, kind, msgtype):
    q, stamps, ts = motion(40), every(40), STORES[kind]
    if msgtype == JS:
        messages = [(t, joint_state(ts, t, "abc", row)) for t, row in zip(stamps, q)]
    else:
        messages = [(t, joint_trajectory(ts, t, "abc", [(row, 0), (row + 1.0, 50 * MS)]))
                    for t, row in zip(stamps, q)]
    path = write_bag(tmp_path, kind, messages, msgtype=msgtype)
    (traj,) = load_rosbag(path, "/joint_states")
    np.testing.assert_allclose(traj.q, q, rtol=0, atol=1e-12)
    assert traj.period_s == 0.02
    assert traj.joint_names == ("a", "b", "c")
    meta = traj.metadata
    assert meta["topic"] == "/joint_states" and meta["msgtype"] == msgtype
    assert meta["format"] == ("rosbag1" if kind == "ros1" else "rosbag2")
    assert meta["n_messages"] == 40 and meta["n_record_time"] == 0
    assert meta["start_stamp_ns"] == T0 and meta["n_segments"] == 1
    assert "resampled" not in meta


@pytest.mark.parametrize("kind", ["sqlite3", "mcap"])
def test_ros2_storage_file_and_metadata_yaml_paths(tmp_path, kind):
    q = motion(10)
    folder = state_bag(tmp_path, kind, q, every(10))
    storage = next(folder.glob("*.mcap" if kind == "mcap" else "*.db3"))
    for path in (storage, folder / "metadata.yaml"):
        np.testing.assert_allclose(load_rosbag(path, "/joint_states")[0].q, q, atol=1e-12)


def test_zero_header_stamp_uses_record_time(tmp_path):
    ts, q = STORES["ros1"], motion(10)
    records = every(10, step_ms=10)
    messages = [(t, joint_state(ts, 0, "abc", row)) for t, row in zip(records, q)]
    (traj,) = load_rosbag(write_bag(tmp_path, "ros1", messages), "/joint_states")
    assert traj.period_s == 0.01 and traj.metadata["n_record_time"] == 10
    np.testing.assert_allclose(traj.q, q, atol=1e-12)


def test_header_stamp_wins_over_record_time(tmp_path):
    ts, q = STORES["mcap"], motion(10)
    stamps = every(10)
    messages = [(T0 + 5 * MS * k * k, joint_state(ts, t, "abc", row))    # jittery recording
                for k, (t, row) in enumerate(zip(stamps, q))]
    (traj,) = load_rosbag(write_bag(tmp_path, "mcap", messages), "/joint_states")
    assert traj.period_s == 0.02 and "resampled" not in traj.metadata


def test_trajectory_first_point_time_and_empty_messages_skipped(tmp_path):
    ts, q = STORES["sqlite3"], motion(12)
    messages = []
    for k, row in enumerate(q):
        t = T0 + k * 20 * MS
        messages.append((t, joint_trajectory(ts, t, "abc", [(row, 100 * MS)])))
        if k == 5:
            messages.append((t + MS, joint_trajectory(ts, t + MS, "abc", [])))   # a "stop"
    (traj,) = load_rosbag(write_bag(tmp_path, "sqlite3", messages, msgtype=JT), "/joint_states")
    np.testing.assert_allclose(traj.q, q, atol=1e-12)
    assert traj.metadata["start_stamp_ns"] == T0 + 100 * MS
    assert traj.metadata["n_messages"] == 13 and traj.metadata["n_skipped_empty"] == 1


def test_no_samples_is_an_error(tmp_path):
    ts = STORES["ros1"]
    messages = [(t, joint_trajectory(ts, t, "abc", [])) for t in every(3)]
    with pytest.raises(DataError, match=r"only trajectories without points \(3\)"):
        load_rosbag(write_bag(tmp_path, "ros1", messages, msgtype=JT), "/joint_states")
    with pytest.raises(DataError, match="topic '/joint_states': no messages; nothing to load"):
        load_rosbag(write_bag(tmp_path, "mcap", []), "/joint_states")


# -- segments and resampling ------------------------------------------------------------------
@pytest.mark.parametrize("kind", KINDS)
def test_gap_splits_segments(tmp_path, kind):
    q = motion(50)
    stamps = every(20) + every(30, start=T0 + 19 * 20 * MS + 1000 * MS)
    first, second = load_rosbag(state_bag(tmp_path, kind, q, stamps), "/joint_states")
    np.testing.assert_allclose(first.q, q[:20], atol=1e-12)
    np.testing.assert_allclose(second.q, q[20:], atol=1e-12)
    assert first.period_s == second.period_s == 0.02
    assert second.metadata["gap_before_s"] == pytest.approx(1.0)
    assert second.metadata["start_time_s"] == pytest.approx(19 * 0.02 + 1.0)
    assert second.metadata["first_message"] == 21 and second.metadata["segment"] == 1
    assert check_quality([first, second], max_lags=2).n_segments == 2
    # a higher threshold bridges the 1 s gap (51 periods) by interpolation
    (whole,) = load_rosbag(state_bag(tmp_path, kind, q, stamps, name="again"), "/joint_states",
                           max_gap_periods=60)
    assert len(whole) == 20 + 49 + 30 and whole.metadata["resampled"] is True


def test_period_s_resamples(tmp_path):
    q = np.column_stack([np.arange(21) * 0.1, -np.arange(21) * 0.1])
    path = state_bag(tmp_path, "ros1", q, every(21, step_ms=10), names=("a", "b"))
    (traj,) = load_rosbag(path, "/joint_states", period_s=0.02)
    assert traj.period_s == 0.02 and traj.metadata["bag_period_s"] == 0.01
    np.testing.assert_allclose(traj.q, q[::2], atol=1e-12)


def test_jittered_stamps_resampled_to_median_period(tmp_path):
    n = 41
    stamps = [T0 + k * 20 * MS + (3 * MS if k % 2 else 0) for k in range(n)]
    q = np.column_stack([(np.array(stamps) - T0) / 1e9] * 2)       # q = t: linear in time
    (traj,) = load_rosbag(state_bag(tmp_path, "mcap", q, stamps, names=("a", "b")),
                          "/joint_states")
    assert traj.period_s == 0.02 and traj.metadata["resampled"] is True
    np.testing.assert_allclose(traj.q[:, 0], traj.times_s, atol=1e-12)


# -- joints -----------------------------------------------------------------------------------
def test_joint_selection_reorder_and_changing_name_order(tmp_path):
    ts, q = STORES["sqlite3"], motion(10, d=3)
    messages = []
    for k, (t, row) in enumerate(zip(every(10), q)):
        names, values = ("a", "b", "c"), row
        if k % 2:                                    # another publisher's order, one extra
            names, values = ("x", "c", "a", "b"), np.array([9.0, row[2], row[0], row[1]])
        messages.append((t, joint_state(ts, t, names, values)))
    path = write_bag(tmp_path, "sqlite3", messages)
    (traj,) = load_rosbag(path, "/joint_states", joint_names=["c", "a"])
    assert traj.joint_names == ("c", "a")
    np.testing.assert_allclose(traj.q, q[:, [2, 0]], atol=1e-12)
    (default,) = load_rosbag(path, "/joint_states")
    np.testing.assert_allclose(default.q, q, atol=1e-12)


def test_missing_requested_joint(tmp_path):
    path = state_bag(tmp_path, "ros1", motion(5), every(5))
    with pytest.raises(DataError, match=r"topic '/joint_states', message 1 .*missing joint\(s\) "
                                        r"\['elbow'\]"):
        load_rosbag(path, "/joint_states", joint_names=["a", "elbow"])


@pytest.mark.parametrize("kind", KINDS)
def test_message_missing_a_joint(tmp_path, kind):
    ts, q = STORES[kind], motion(6)
    messages = [(t, joint_state(ts, t, "abc", row)) for t, row in zip(every(6), q)]
    t = messages[3][0]
    messages[3] = (t, joint_state(ts, t, "ac", q[3, [0, 2]]))
    with pytest.raises(DataError) as info:
        load_rosbag(write_bag(tmp_path, kind, messages), "/joint_states")
    text = str(info.value)
    assert "'/joint_states'" in text and "message 4" in text and "missing joint(s) ['b']" in text
    assert "1700000000.060000000 s" in text


def test_ragged_and_duplicated_names(tmp_path):
    ts = STORES["ros1"]
    ragged = [(t, joint_state(ts, t, "abc", [1.0, 2.0])) for t in every(3)]
    with pytest.raises(DataError, match="message 1 .*3 joint names but 2 positions"):
        load_rosbag(write_bag(tmp_path, "ros1", ragged), "/joint_states")
    twice = [(t, joint_state(ts, t, "aba", [1.0, 2.0, 3.0])) for t in every(3)]
    with pytest.raises(DataError, match=r"joint name\(s\) \['a'\] appear twice"):
        load_rosbag(write_bag(tmp_path, "ros1", twice, name="twice"), "/joint_states")


# -- malformed values and stamps --------------------------------------------------------------
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_position(tmp_path, bad):
    q = motion(8)
    q[5, 1] = bad
    with pytest.raises(DataError,
                       match=rf"message 6 .*joint 'b' position is {bad!r} \(not finite\)"):
        load_rosbag(state_bag(tmp_path, "mcap", q, every(8)), "/joint_states")


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("step_back_ms", [0, 5])
def test_non_increasing_stamps(tmp_path, kind, step_back_ms):
    ts, records = STORES[kind], every(6)           # recorded in order, stamped out of order
    stamps = list(records)
    stamps[4] = stamps[3] - step_back_ms * MS
    messages = [(r, joint_state(ts, t, "abc", row))
                for r, t, row in zip(records, stamps, motion(6))]
    with pytest.raises(DataError, match=r"message 5 .*not after the previous sample's "
                                        r"1700000000\.060000000 s \(message 4\); time stamps "
                                        r"must increase"):
        load_rosbag(write_bag(tmp_path, kind, messages), "/joint_states")


def test_single_message_needs_period(tmp_path):
    path = state_bag(tmp_path, "ros1", motion(1), every(1))
    with pytest.raises(DataError, match="a single sample.*'period_s'"):
        load_rosbag(path, "/joint_states")
    (traj,) = load_rosbag(path, "/joint_states", period_s=0.02)
    assert len(traj) == 1


# -- topics, types and files ------------------------------------------------------------------
@pytest.mark.parametrize("kind", KINDS)
def test_unknown_topic_lists_topics(tmp_path, kind):
    path = state_bag(tmp_path, kind, motion(3), every(3))
    with pytest.raises(DataError, match=r"no topic '/js' in the bag; its topics are: "
                                        r"'/joint_states' \(sensor_msgs/msg/JointState\)"):
        load_rosbag(path, "/js")


def test_unsupported_message_type(tmp_path):
    ts = STORES["mcap"]
    messages = [(t, ts.types["std_msgs/msg/String"](data="hi")) for t in every(3)]
    path = write_bag(tmp_path, "mcap", messages, topic="/chatter", msgtype="std_msgs/msg/String")
    with pytest.raises(DataError, match="topic '/chatter': message type std_msgs/msg/String is "
                                        "not supported; supported types: sensor_msgs/msg/"
                                        "JointState, trajectory_msgs/msg/JointTrajectory"):
        load_rosbag(path, "/chatter")


def test_missing_and_damaged_files(tmp_path):
    with pytest.raises(DataError, match="no such ROS bag"):
        load_rosbag(tmp_path / "nope.bag", "/joint_states")
    (tmp_path / "junk.bag").write_bytes(b"not a bag at all" * 8)
    with pytest.raises(DataError, match=r"junk\.bag: not a readable ROS bag \(.+\)"):
        load_rosbag(tmp_path / "junk.bag", "/joint_states")
    good = state_bag(tmp_path, "ros1", motion(50), every(50))
    (tmp_path / "cut.bag").write_bytes(good.read_bytes()[:300])
    with pytest.raises(DataError, match="not a readable ROS bag"):
        load_rosbag(tmp_path / "cut.bag", "/joint_states")
    (tmp_path / "junk.mcap").write_bytes(b"\x00" * 64)
    with pytest.raises(DataError, match="not a readable ROS bag"):
        load_rosbag(tmp_path / "junk.mcap", "/joint_states")
    db3 = next(state_bag(tmp_path, "sqlite3", motion(200), every(200), name="r2").glob("*.db3"))
    db3.write_bytes(db3.read_bytes()[:2000])
    with pytest.raises(DataError, match="r2: not a readable ROS bag"):
        load_rosbag(tmp_path / "r2", "/joint_states")
    (tmp_path / "folder").mkdir()
    with pytest.raises(DataError, match="without metadata.yaml is not a ROS 2 bag"):
        load_rosbag(tmp_path / "folder", "/joint_states")
    (tmp_path / "data.csv").write_text("time,a\n0,1\n")
    with pytest.raises(DataError, match=r"not a ROS bag; expected .* got suffix '\.csv'"):
        load_rosbag(tmp_path / "data.csv", "/joint_states")


@pytest.mark.parametrize("kwargs, words", [
    ({"topic": ""}, "'topic' must be a non-empty topic name"),
    ({"joint_names": "a,b"}, "'joint_names' must be a sequence of joint names"),
    ({"joint_names": ["a", "a"]}, "'joint_names' must list distinct joints"),
    ({"period_s": 0.0}, "'period_s' must be a finite number > 0, got 0.0"),
    ({"max_gap_periods": -1}, "'max_gap_periods' must be a finite number > 0, got -1"),
])
def test_bad_arguments(tmp_path, kwargs, words):
    path = state_bag(tmp_path, "ros1", motion(3), every(3))
    with pytest.raises(ConfigError, match=words.replace("(", r"\(")):
        load_rosbag(path, **{"topic": "/joint_states", **kwargs})


def test_missing_rosbags_says_how_to_install(tmp_path, monkeypatch):
    path = state_bag(tmp_path, "ros1", motion(3), every(3))
    monkeypatch.setitem(sys.modules, "rosbags.highlevel", None)     # import now fails
    with pytest.raises(ConfigError, match=r"pip install 'foreco\[bag\]'"):
        load_rosbag(path, "/joint_states")


def test_import_foreco_does_not_import_rosbags():
    code = "import sys, foreco, foreco.data, foreco.cli; print('rosbags' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


# -- command line -----------------------------------------------------------------------------
def test_cli_import_bag_round_trip(tmp_path, capsys):
    from foreco.cli import main
    from foreco.data import load_recording

    q = motion(30)
    stamps = every(10) + every(20, start=T0 + 2000 * MS)
    path = state_bag(tmp_path, "mcap", q, stamps)
    out = tmp_path / "out" / "ops.parquet"
    assert main(["data", "import-bag", str(path), "--topic", "/joint_states", "--joints", "c,a",
                 "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    # every segment goes into the one file (no longer only the longest)
    assert "wrote 2 segments, 30 commands at 20 ms, 0.6 s of motion over 2.4 s (joints c,a)" \
        in printed
    back = load_recording(out)
    assert [len(s) for s in back] == [10, 20]
    np.testing.assert_allclose(np.vstack([s.q for s in back]), q[:, [2, 0]], atol=1e-12)
    assert all(s.period_s == 0.02 and s.joint_names == ("c", "a") for s in back)
    assert back[1].metadata["topic"] == "/joint_states" and back[1].metadata["segment"] == 1
    assert back[1].metadata["start_time_s"] == pytest.approx(2.0, abs=1e-9)
    assert back[1].metadata["imported_from"] == str(path)

    # the deprecated --all-segments still writes one file per segment, and says so
    assert main(["data", "import-bag", str(path), "--topic", "/joint_states", "--all-segments",
                 "-o", str(tmp_path / "all.npz")]) == 0
    assert "--all-segments is deprecated" in capsys.readouterr().err
    first = load_trajectory(tmp_path / "all-000.npz")
    second = load_trajectory(tmp_path / "all-001.npz")
    np.testing.assert_allclose(first.q, q[:10], atol=1e-12)
    np.testing.assert_allclose(second.q, q[10:], atol=1e-12)


def test_cli_import_bag_errors_are_readable(tmp_path, capsys):
    from foreco.cli import main

    path = state_bag(tmp_path, "ros1", motion(3), every(3))
    assert main(["data", "import-bag", str(path), "--topic", "/nope", "-o",
                 str(tmp_path / "o.parquet")]) == 2
    assert "foreco: error:" in capsys.readouterr().err
    assert not (tmp_path / "o.parquet").exists()
