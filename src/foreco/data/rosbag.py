"""Loading joint commands from ROS bags: ROS 1 ``.bag``, ROS 2 sqlite3 and MCAP.

One topic of ``sensor_msgs/JointState`` or ``trajectory_msgs/JointTrajectory`` is read with
the `rosbags <https://gitlab.com/ternaris/rosbags>`_ library (no ROS installation needed;
``pip install 'foreco[bag]'``), imported only when a bag is read.

What one message gives
----------------------
* **Time**: the message's ``header.stamp`` when it is nonzero, else the time the bag recorded
  the message (its log time). A zero stamp means "not set" (JointState) or "now"
  (JointTrajectory), so the record time is the best estimate in both cases.
* **JointState**: ``position`` matched to ``name`` element by element; velocities and
  efforts are ignored.
* **JointTrajectory**: the first point only, the command the controller would start on, at
  ``time + points[0].time_from_start``. A message without points (a controller's "stop")
  yields no sample; such messages are skipped and counted (``n_skipped_empty``).

Joints are matched by name in every message, so publishers that list the joints in another
order, or add joints, are read correctly; a message that lacks a wanted joint is an error.

As in :mod:`foreco.data.loaders`, the samples are validated (NaN/inf, time stamps that do not
increase, ragged messages: :class:`~foreco.errors.DataError` naming the bag, topic, message
and joint), split wherever two consecutive stamps are more than ``max_gap_periods`` bag periods
apart (the bag period is the median interval, rounded to 12 significant digits), and each
segment is resampled to a uniform grid (joints linear,
:func:`~foreco.data.resample.resample_times`) unless it already is one.

:func:`~foreco.data.load_trajectory` does not dispatch to bags, which need a ``topic``; call
:func:`load_rosbag` or ``foreco data import-bag``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from foreco.data._show import positive_number, show
from foreco.data.loaders import _check_gap_args
from foreco.data.resample import resample_times
from foreco.data.trajectory import Trajectory
from foreco.errors import ConfigError, DataError

__all__ = ["SUPPORTED_MSGTYPES", "load_rosbag"]

_JOINT_STATE = "sensor_msgs/msg/JointState"
_JOINT_TRAJECTORY = "trajectory_msgs/msg/JointTrajectory"
SUPPORTED_MSGTYPES = (_JOINT_STATE, _JOINT_TRAJECTORY)
_STORAGE_SUFFIXES = (".bag", ".db3", ".mcap")
_NS = 1_000_000_000


class _Sample:
    """One message's contribution: message number (1-based), time (ns), names, positions."""

    __slots__ = ("number", "stamp_ns", "recorded", "names", "positions")

    def __init__(self, number: int, stamp_ns: int, recorded: bool, names: Sequence[str],
                 positions: np.ndarray) -> None:
        self.number, self.stamp_ns, self.recorded = number, stamp_ns, recorded
        self.names, self.positions = tuple(names), positions


def _seconds(ns: int) -> str:
    """``"12.345000000 s"``: integer nanoseconds as exact seconds."""
    sign = "-" if ns < 0 else ""
    return f"{sign}{abs(ns) // _NS}.{abs(ns) % _NS:09d} s"


class _Where:
    """Names places in one bag topic for error messages."""

    def __init__(self, path: Path, topic: str) -> None:
        self.path, self.topic = path, topic

    def __call__(self, sample: _Sample | None = None) -> str:
        where = f"{self.path}: topic '{self.topic}'"
        if sample is not None:
            where += f", message {sample.number} (time {_seconds(sample.stamp_ns)})"
        return where


# -- arguments ------------------------------------------------------------------------------
def _bag_path(path: Any) -> Path:
    if not isinstance(path, (str, os.PathLike)):
        raise ConfigError(f"'path' must be a path to a ROS bag, got {show(path)}")
    path = Path(path)
    if path.name == "metadata.yaml":
        path = path.parent                      # the ROS 2 bag folder it describes
    if not path.exists():
        raise DataError(f"{path}: no such ROS bag (file or folder)")
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        raise DataError(f"{path}: a folder without metadata.yaml is not a ROS 2 bag")
    if path.is_file() and path.suffix not in _STORAGE_SUFFIXES:
        raise DataError(f"{path}: not a ROS bag; expected a ROS 1 .bag file, a ROS 2 bag "
                        f"folder (with metadata.yaml) or a .db3/.mcap file, got suffix "
                        f"{path.suffix!r}")
    return path


def _check_topic(topic: Any) -> str:
    if not isinstance(topic, str) or not topic.strip():
        raise ConfigError(f"'topic' must be a non-empty topic name, got {show(topic)}")
    return topic.strip()


def _check_names(joint_names: Any) -> tuple[str, ...] | None:
    if joint_names is None:
        return None
    if isinstance(joint_names, str) or not all(isinstance(n, str) for n in joint_names):
        raise ConfigError(f"'joint_names' must be a sequence of joint names (str) or None, "
                          f"got {show(joint_names)}")
    names = tuple(joint_names)
    duplicated = sorted({n for n in names if names.count(n) > 1})
    if not names or duplicated:
        raise ConfigError(f"'joint_names' must list distinct joints, got {show(list(names))}")
    return names


# -- reading --------------------------------------------------------------------------------
def _rosbags() -> tuple[Any, tuple[type[BaseException], ...], Any]:
    """``AnyReader``, the errors a damaged bag raises, and a default ROS 2 typestore.

    Besides its own reader errors, rosbags lets low-level errors out of damaged files (a
    truncated chunk, a flipped byte in an index or a string): those are listed too.
    """
    import sqlite3
    import struct

    try:
        from rosbags.highlevel import AnyReader, AnyReaderError
        from rosbags.rosbag1 import ReaderError as ReaderError1
        from rosbags.rosbag2 import ReaderError as ReaderError2
        from rosbags.typesys import Stores, get_typestore
    except ImportError as error:
        raise ConfigError("reading ROS bags needs the 'rosbags' package: "
                          "pip install 'foreco[bag]'") from error
    # a bag without message definitions (ROS 2 before Iron) is decoded with these
    errors = (AnyReaderError, ReaderError1, ReaderError2, sqlite3.DatabaseError, struct.error,
              OSError, EOFError, UnicodeDecodeError, KeyError, IndexError, ValueError,
              OverflowError, AssertionError)
    try:
        import apsw                             # rosbags reads sqlite3 storage through it
    except ImportError:  # pragma: no cover - a rosbags dependency
        pass
    else:
        errors += (apsw.Error,)
    return AnyReader, errors, get_typestore(Stores.LATEST)


def _stamp_ns(stamp: Any) -> int:
    return int(stamp.sec) * _NS + int(stamp.nanosec)


def _joint_state(msg: Any, number: int, record_ns: int) -> _Sample:
    stamp = _stamp_ns(msg.header.stamp)
    return _Sample(number, stamp or record_ns, not stamp, list(msg.name),
                   np.asarray(msg.position, dtype=np.float64))


def _joint_trajectory(msg: Any, number: int, record_ns: int) -> _Sample | None:
    if not msg.points:
        return None
    point = msg.points[0]
    stamp = _stamp_ns(msg.header.stamp)
    return _Sample(number, (stamp or record_ns) + _stamp_ns(point.time_from_start), not stamp,
                   list(msg.joint_names), np.asarray(point.positions, dtype=np.float64))


_EXTRACT: dict[str, Callable[[Any, int, int], _Sample | None]] = {
    _JOINT_STATE: _joint_state, _JOINT_TRAJECTORY: _joint_trajectory}


def _topic_connections(reader: Any, where: _Where) -> tuple[list[Any], str]:
    """The connections of the topic and its message type, or a DataError saying what is there."""
    topics = reader.topics
    if where.topic not in topics:
        found = ", ".join(f"'{name}' ({info.msgtype})" for name, info in sorted(topics.items()))
        raise DataError(f"{where.path}: no topic '{where.topic}' in the bag; its topics are: "
                        f"{found or 'none'}")
    connections = [c for c in reader.connections if c.topic == where.topic]
    msgtypes = sorted({c.msgtype for c in connections})
    if len(msgtypes) != 1 or msgtypes[0] not in _EXTRACT:
        raise DataError(f"{where()}: message type {' and '.join(msgtypes)} is not supported; "
                        f"supported types: {', '.join(SUPPORTED_MSGTYPES)}")
    return connections, msgtypes[0]


def _read_samples(path: Path, where: _Where) -> tuple[list[_Sample], str, int]:
    """Every sample of the topic in bag order, its message type and its message count."""
    any_reader, errors, typestore = _rosbags()
    samples: list[_Sample] = []
    number = 0
    try:
        with any_reader([path], default_typestore=typestore) as reader:
            connections, msgtype = _topic_connections(reader, where)
            extract = _EXTRACT[msgtype]
            for connection, record_ns, raw in reader.messages(connections=connections):
                number += 1
                sample = extract(reader.deserialize(raw, connection.msgtype), number, record_ns)
                if sample is not None:
                    samples.append(sample)
    except DataError:
        raise
    except errors as error:
        at = f" at message {number + 1} of topic '{where.topic}'" if number else ""
        raise DataError(f"{path}: not a readable ROS bag{at} ({type(error).__name__}: "
                        f"{error})") from error
    return samples, msgtype, number


# -- validation -----------------------------------------------------------------------------
def _positions(samples: Sequence[_Sample], wanted: Sequence[str], where: _Where) -> np.ndarray:
    """Joint matrix of shape (T, len(wanted)): every message's positions selected by name."""
    columns: dict[tuple[str, ...], list[int]] = {}
    q = np.empty((len(samples), len(wanted)))
    for row, sample in enumerate(samples):
        index = columns.get(sample.names)
        if index is None:
            names = sample.names
            duplicated = sorted({n for n in names if names.count(n) > 1})
            if duplicated:
                raise DataError(f"{where(sample)}: joint name(s) {duplicated} appear twice")
            missing = [n for n in wanted if n not in names]
            if missing:
                raise DataError(f"{where(sample)}: missing joint(s) {missing} (the message has "
                                f"{list(names)})")
            index = columns[names] = [names.index(n) for n in wanted]
        if sample.positions.shape != (len(sample.names),):
            raise DataError(f"{where(sample)}: {len(sample.names)} joint names but "
                            f"{sample.positions.size} positions")
        q[row] = sample.positions[index]
    bad = np.argwhere(~np.isfinite(q))
    if bad.size:
        row, col = (int(i) for i in bad[0])
        raise DataError(f"{where(samples[row])}: joint '{wanted[col]}' position is "
                        f"{show(q[row, col])} (not finite)")
    return q


def _stamps(samples: Sequence[_Sample], where: _Where) -> np.ndarray:
    """Sample times in integer ns, shape (T,), checked to increase strictly."""
    stamps = np.array([s.stamp_ns for s in samples], dtype=np.int64)
    steps = np.diff(stamps)
    if np.any(steps <= 0):
        row = int(np.flatnonzero(steps <= 0)[0]) + 1
        raise DataError(f"{where(samples[row])}: time is not after the previous sample's "
                        f"{_seconds(int(stamps[row - 1]))} (message {samples[row - 1].number}); "
                        "time stamps must increase")
    return stamps


def _segment(times: np.ndarray, q: np.ndarray, period: float, names: Sequence[str],
             metadata: dict[str, Any]) -> Trajectory:
    """Samples at ``times`` (s, from 0) as a Trajectory every ``period`` s (resampled if needed)."""
    intervals = np.diff(times)
    if intervals.size and np.max(np.abs(intervals - period)) > 1e-6 * period:
        q, _ = resample_times(times, q, period)
        metadata["resampled"] = True
    return Trajectory(q, period, tuple(names), None, metadata)


# -- public loader --------------------------------------------------------------------------
def load_rosbag(path: str | os.PathLike, topic: str, joint_names: Sequence[str] | None = None,
                *, period_s: float | None = None,
                max_gap_periods: float = 5.0) -> list[Trajectory]:
    """Load the joint commands of one bag topic as contiguous, uniformly sampled segments.

    See the module documentation for what is read from each message and how time stamps,
    gaps and resampling are handled.

    Parameters
    ----------
    path : path-like
        A ROS 1 ``.bag`` file, a ROS 2 bag folder (with ``metadata.yaml``; sqlite3 or MCAP
        storage), or a single ROS 2 ``.db3``/``.mcap`` file.
    topic : str
        Topic of ``sensor_msgs/JointState`` or ``trajectory_msgs/JointTrajectory`` messages.
    joint_names : sequence of str, optional
        Joints to keep, in this column order. By default the joints of the first message, in
        its order.
    period_s : float, optional
        Resample every segment to this period (s). By default the bag period: the median
        interval between consecutive samples.
    max_gap_periods : float
        Two consecutive samples more than this many bag periods apart enclose a gap; the
        stream is split there.

    Returns
    -------
    list of Trajectory
        Segments in time order, each with ``q`` of shape (T_i, d) and no gripper; metadata
        ``source``, ``format`` (``rosbag1``/``rosbag2``), ``topic``, ``msgtype``,
        ``n_messages`` (on the topic), ``n_skipped_empty``, ``n_record_time`` (samples timed
        by the record time), ``bag_period_s``, ``max_gap_periods``, ``segment``,
        ``n_segments``, ``first_message`` (1-based), ``n_source_messages``, ``start_stamp_ns``
        (absolute), ``start_time_s`` (from the first sample), ``gap_before_s`` and, when the
        segment was not uniform, ``resampled``.

    Raises
    ------
    ConfigError
        An argument is invalid, or ``rosbags`` is not installed.
    DataError
        The bag is missing or unreadable, has no such topic (the message lists its topics),
        holds another message type, or a message lacks a wanted joint, has NaN/inf or a time
        stamp that is not after the previous one.
    """
    topic = _check_topic(topic)
    wanted = _check_names(joint_names)
    period = None if period_s is None else positive_number(period_s, "period_s")
    threshold = _check_gap_args(max_gap_periods)
    path = _bag_path(path)
    where = _Where(path, topic)
    samples, msgtype, n_messages = _read_samples(path, where)
    if not samples:
        what = (f"only trajectories without points ({n_messages})" if n_messages
                else "no messages")
        raise DataError(f"{where()}: {what}; nothing to load")
    if wanted is None:
        wanted = samples[0].names
    q = _positions(samples, wanted, where)
    stamps = _stamps(samples, where)
    intervals = np.diff(stamps) / _NS                  # exact integer ns differences, in s
    if intervals.size == 0 and period is None:
        raise DataError(f"{where()}: a single sample; at least 2 are needed to infer the "
                        "period (or pass 'period_s')")
    bag_period = float(f"{float(np.median(intervals)):.12g}") if intervals.size else period
    cuts = np.flatnonzero(intervals > threshold * bag_period) + 1
    bounds = np.concatenate(([0], cuts, [len(samples)]))
    common = {"source": str(path), "format": "rosbag1" if path.suffix == ".bag" else "rosbag2",
              "topic": topic, "msgtype": msgtype, "n_messages": n_messages,
              "n_skipped_empty": n_messages - len(samples),
              "n_record_time": sum(s.recorded for s in samples), "bag_period_s": bag_period,
              "max_gap_periods": threshold, "n_segments": int(bounds.size - 1)}
    segments = []
    for k, (start, stop) in enumerate(zip(bounds[:-1], bounds[1:])):
        metadata = {**common, "segment": k, "first_message": samples[start].number,
                    "n_source_messages": int(stop - start),
                    "start_stamp_ns": int(stamps[start]),
                    "start_time_s": float((stamps[start] - stamps[0]) / _NS),
                    "gap_before_s": float(intervals[start - 1]) if start else 0.0}
        times = (stamps[start:stop] - stamps[start]) / _NS
        segments.append(_segment(times, q[start:stop], period or bag_period, wanted, metadata))
    return segments
