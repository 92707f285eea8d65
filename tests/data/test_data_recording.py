"""Recordings as lists of segments: loading, pauses, splits by segment, summaries."""

from __future__ import annotations

import numpy as np
import pytest

from foreco.data import Trajectory
from foreco.data.recording import (as_segments, describe_recording, load_recording,
                                   recording_summary, split_segments, usable_segments)
from foreco.errors import ConfigError, DataError


def _segment(n: int, k: int, start_s: float = 0.0, gap_s: float = 0.0, period: float = 0.05):
    q = np.column_stack([np.linspace(0, 1, n) + k, np.full(n, float(k))])
    return Trajectory(q, period, ("a", "b"), None,
                      {"segment": k, "start_time_s": start_s, "gap_before_s": gap_s})


def _csv_with_pauses(path, lengths=(30, 12, 50), period=0.05, pause=2.0):
    rows, t = [], 0.0
    for k, n in enumerate(lengths):
        for i in range(n):
            rows.append(f"{t:.6f},{k + i * 0.01:.6f},{-k - i * 0.02:.6f}")
            t += period
        t += pause
    path.write_text("time,j1,j2\n" + "\n".join(rows) + "\n")
    return path


def test_load_recording_keeps_every_segment_of_a_paused_csv(tmp_path):
    segments = load_recording(_csv_with_pauses(tmp_path / "log.csv"))
    assert [len(s) for s in segments] == [30, 12, 50]          # not only the longest
    assert all(s.period_s == pytest.approx(0.05) for s in segments)
    summary = recording_summary(segments)
    assert summary["n_commands"] == 92
    assert summary["motion_s"] == pytest.approx(92 * 0.05)
    assert summary["span_s"] > summary["motion_s"] + 3.9       # two 2 s pauses
    assert "3 segments, 92 commands at 50 ms" in describe_recording(segments)


def test_pauses_hold_fills_each_pause_with_the_held_pose(tmp_path):
    path = _csv_with_pauses(tmp_path / "log.csv", lengths=(10, 10), pause=1.0)
    split = load_recording(path)
    [held] = load_recording(path, pauses="hold")
    gap = split[1].metadata["gap_before_s"]
    n_held = int(round(gap / 0.05)) - 1
    assert len(held) == 20 + n_held
    np.testing.assert_array_equal(held.q[10:10 + n_held], np.repeat(split[0].q[-1:], n_held, 0))
    np.testing.assert_array_equal(held.q[10 + n_held:], split[1].q)
    assert held.metadata["held_commands_added"] == n_held


def test_resampling_is_explicit_and_applies_to_every_segment(tmp_path):
    path = _csv_with_pauses(tmp_path / "log.csv")
    segments = load_recording(path, period_s=0.025)
    assert len(segments) == 3
    assert all(s.period_s == 0.025 for s in segments)
    assert [len(s) for s in segments] == [59, 23, 99]


def test_unknown_pause_rule_and_missing_file_are_clear_errors(tmp_path):
    with pytest.raises(ConfigError, match="pauses"):
        load_recording(_csv_with_pauses(tmp_path / "log.csv"), pauses="drop")
    with pytest.raises(FileNotFoundError, match="nope.csv"):
        load_recording(tmp_path / "nope.csv")


def test_split_is_by_whole_segments_nearest_the_alpha_share():
    segments = [_segment(n, k) for k, n in enumerate((40, 40, 10, 10))]
    train, test = split_segments(segments, 0.8)
    assert [s.metadata["segment"] for s in train] == [0, 1]
    assert [s.metadata["segment"] for s in test] == [2, 3]
    train, test = split_segments(segments, 0.05)              # at least one segment each side
    assert len(train) == 1 and len(test) == 3


def test_a_single_segment_is_split_inside_it():
    train, test = split_segments([_segment(100, 0)], 0.8)
    assert [len(train[0]), len(test[0])] == [80, 20]


def test_usable_segments_names_what_it_leaves_out():
    segments = [_segment(n, k) for k, n in enumerate((40, 3, 50, 2))]
    kept, note = usable_segments(segments, 7, "fit")
    assert [len(s) for s in kept] == [40, 50]
    assert "2 of 4 segment(s) (5 commands)" in note and "segment(s) 1, 3" in note
    assert usable_segments(segments, 1, "fit")[1] == ""


def test_as_segments_rejects_what_is_not_a_recording():
    with pytest.raises(DataError, match="'y'"):
        as_segments([np.zeros((3, 2))], "y")
    with pytest.raises(DataError):
        as_segments([], "y")


def test_describe_says_when_segments_were_resampled_on_their_stamps(tmp_path):
    times = [0.0, 0.05, 0.10, 0.30, 0.35, 0.40, 0.45]      # one 0.2 s interval, off the grid
    rows = "\n".join(f"{t:.2f},{k * 0.01:.3f}" for k, t in enumerate(times))
    path = tmp_path / "log.csv"
    path.write_text("time,j1\n" + rows + "\n")
    segments = load_recording(path)
    text = describe_recording(segments)
    assert "1 of 1 segment(s) resampled on their time stamps (1 intervals off" in text
    assert "7 rows -> 10 commands" in text
