"""The grid rule: real time stamps at the native period and when resampling, never squeezed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from foreco.data import load_csv, load_niryo_log, load_recording, recording_summary
from foreco.data.resample import resample_times, uniform_grid
from foreco.errors import ConfigError

NIRYO_HEADER = ("timestamp,event,hw_timestamp,cmd_speed(s),joint_1,joint_2,joint_3,joint_4,"
                "joint_5,joint_6,gripper_state")
PERIOD = 0.15


def niryo_log(path: Path, intervals: np.ndarray, seed: int = 0) -> tuple[Path, np.ndarray, np.ndarray]:
    """A Niryo log with these intervals (s) between commands; returns stamps (s) and joints."""
    rng = np.random.default_rng(seed)
    n = intervals.size + 1
    stamps_ns = 1_700_000_000_000_000_000 + np.concatenate(
        ([0], np.cumsum(np.round(intervals * 1e9)))).astype(np.int64)
    q = np.cumsum(rng.choice([-0.07, 0.0, 0.07], size=(n, 6)), axis=0)
    lines = [NIRYO_HEADER]
    for i in range(n):
        joints = ",".join(f"{v:.6f}" for v in q[i])
        lines.append(f"{stamps_ns[i]},jog,{stamps_ns[i] + 5000},0.15,{joints},{i // 20 % 2}")
    path.write_text("\n".join(lines) + "\n")
    return path, (stamps_ns - stamps_ns[0]) / 1e9, np.round(q, 6)


def stick_log(tmp_path: Path) -> tuple[Path, np.ndarray, np.ndarray]:
    """150 ms jogs with short rests of 0.2 .. 0.75 s (below the 5-period gap) and one pause."""
    rng = np.random.default_rng(3)
    intervals = PERIOD + rng.uniform(-0.003, 0.003, 119)
    intervals[[10, 25, 33, 70]] = [0.2, 0.45, 0.75, 0.3]     # rests: inside segments
    intervals[50] = 4.0                                       # a pause: splits
    return niryo_log(tmp_path / "stick.csv", intervals)


def test_rests_below_the_gap_keep_their_real_duration(tmp_path):
    path, stamps, q = stick_log(tmp_path)
    segments = load_niryo_log(path)
    assert len(segments) == 2
    for seg, rows in zip(segments, (slice(0, 51), slice(51, None))):
        real = stamps[rows][-1] - stamps[rows][0]
        # the grid runs from the first stamp to the first grid time at or after the last
        assert len(seg) - 1 == int(np.ceil(real / seg.period_s - 1e-9))
        assert seg.metadata["resampled_on_stamps"] is True
        assert seg.metadata["n_source_rows"] == rows.indices(120)[1] - rows.indices(120)[0]
        np.testing.assert_array_equal(seg.q[0], q[rows][0])            # first command as sent
        np.testing.assert_array_equal(seg.q[-1], q[rows][-1])          # last command kept
    assert [s.metadata["off_grid_intervals"] for s in segments] == [3, 1]
    # the motion is no longer squeezed: it is the real time between the stamps
    summary = recording_summary(segments)
    assert summary["motion_s"] > (stamps[50] - stamps[0]) + (stamps[-1] - stamps[51])
    assert summary["span_s"] == pytest.approx(stamps[-1] + PERIOD, abs=PERIOD)


def test_native_and_resampled_periods_agree_on_the_time_base(tmp_path):
    path, stamps, q = stick_log(tmp_path)
    native = load_niryo_log(path)
    fine = load_niryo_log(path, period_s=native[0].period_s / 5)   # 5 fine periods per command
    for coarse, small, rows in zip(native, fine, (slice(0, 51), slice(51, None))):
        every_fifth = small.q[::5]
        assert len(coarse) - 1 <= len(every_fifth) <= len(coarse)
        np.testing.assert_allclose(every_fifth, coarse.q[:len(every_fifth)], rtol=0, atol=1e-9)
        np.testing.assert_array_equal(small.q[-1], q[rows][-1])      # both keep the last command
        np.testing.assert_array_equal(coarse.q[-1], q[rows][-1])
        assert small.metadata["off_grid_intervals"] == coarse.metadata["off_grid_intervals"]
        assert small.metadata["log_period_s"] == coarse.period_s


def test_jitter_within_the_tolerance_keeps_the_commands(tmp_path):
    intervals = PERIOD + np.random.default_rng(0).uniform(-0.03, 0.03, 59)   # up to 20 %
    path, _, q = niryo_log(tmp_path / "j.csv", intervals)
    (seg,) = load_niryo_log(path)
    np.testing.assert_array_equal(seg.q, q)
    assert seg.metadata["off_grid_intervals"] == 0 and "resampled_on_stamps" not in seg.metadata
    # a tighter tolerance calls the same stamps off the grid and resamples on them
    (strict,) = load_niryo_log(path, grid_tolerance=0.01)
    assert strict.metadata["resampled_on_stamps"] and strict.metadata["off_grid_intervals"] > 0
    with pytest.raises(ConfigError, match=r"'grid_tolerance' must be a number in \[0, 1\), got 1"):
        load_niryo_log(path, grid_tolerance=1)


def test_csv_segments_follow_the_same_rule(tmp_path):
    times = [0.0, 0.1, 0.2, 0.45, 0.55, 5.0, 5.1, 5.2]       # a 0.25 s rest, then a 4.45 s gap
    rows = "\n".join(f"{t},{10 * t}" for t in times)
    path = tmp_path / "c.csv"
    path.write_text("time,x\n" + rows + "\n")
    first, second = load_csv(path, split_gaps=True)
    assert first.metadata["off_grid_intervals"] == 1 and first.metadata["resampled_on_stamps"]
    np.testing.assert_allclose(first.q[:, 0], [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 5.5], atol=1e-12)
    assert second.metadata["off_grid_intervals"] == 0 and "resampled_on_stamps" not in second.metadata
    assert [len(s) for s in load_recording(path)] == [7, 3]


def test_include_end_keeps_the_last_sample():
    assert uniform_grid(0.0, 0.35, 0.15).tolist() == pytest.approx([0.0, 0.15, 0.3])
    assert uniform_grid(0.0, 0.35, 0.15, include_end=True).tolist() == \
        pytest.approx([0.0, 0.15, 0.3, 0.45])
    assert uniform_grid(0.0, 0.3, 0.15, include_end=True).size == 3       # on the grid: as is
    q, g = resample_times(np.array([0.0, 0.15, 0.35]), np.array([[0.0], [1.0], [3.0]]), 0.15,
                          np.array([0.0, 1.0, 0.0]), include_end=True)
    np.testing.assert_allclose(q[:, 0], [0.0, 1.0, 2.5, 3.0])
    np.testing.assert_array_equal(g, [0.0, 1.0, 1.0, 0.0])
