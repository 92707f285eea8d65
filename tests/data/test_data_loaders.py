"""Loaders: round trips, Niryo log segmenting and resampling, and every rejection."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from foreco.data import (
    check_quality,
    Trajectory,
    load_array,
    load_csv,
    load_niryo_log,
    load_parquet,
    load_trajectory,
    save_trajectory,
    synthetic_operator,
)
from foreco.errors import ConfigError, DataError

NIRYO_HEADER = ("timestamp,event,hw_timestamp,cmd_speed(s),joint_1,joint_2,joint_3,joint_4,"
                "joint_5,joint_6,gripper_state")


@pytest.fixture
def traj() -> Trajectory:
    return synthetic_operator("inexperienced", n_commands=600, seed=2)


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def simple_csv(tmp_path: Path, rows: list[str], header: str = "time,a,b") -> Path:
    return write(tmp_path / "bad.csv", header + "\n" + "\n".join(rows) + "\n")


# -- round trips ----------------------------------------------------------------------------
@pytest.mark.parametrize("suffix", [".npz", ".parquet", ".csv"])
def test_round_trip(tmp_path, traj, suffix):
    path = save_trajectory(traj, tmp_path / f"stream{suffix}")
    back = load_trajectory(path)
    np.testing.assert_array_equal(back.q, traj.q)
    np.testing.assert_array_equal(back.gripper, traj.gripper)
    assert back.period_s == traj.period_s
    assert back.joint_names == traj.joint_names
    if suffix != ".csv":
        assert back.metadata["profile"] == "inexperienced"
        assert back.metadata["seed"] == 2
    assert back.metadata["source"] == str(path)
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]


def test_save_replaces_existing_and_failure_keeps_old_file(tmp_path, traj, monkeypatch):
    path = tmp_path / "stream.csv"
    save_trajectory(traj.head(10), path)
    save_trajectory(traj.head(20), path)
    assert len(load_csv(path)) == 20

    def boom(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(np, "savetxt", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        save_trajectory(traj.head(30), path)
    assert len(load_csv(path)) == 20
    assert sorted(os.listdir(tmp_path)) == ["stream.csv"]


def test_save_rejects_unknown_suffix(tmp_path, traj):
    with pytest.raises(DataError, match=r"stream\.txt.*'\.txt'"):
        save_trajectory(traj, tmp_path / "stream.txt")


def test_load_array_npy_needs_period(tmp_path, traj):
    path = tmp_path / "q.npy"
    np.save(path, traj.q)
    with pytest.raises(ConfigError, match=r"q\.npy.*period_s"):
        load_array(path)
    loaded = load_trajectory(path, period_s=0.02)
    np.testing.assert_array_equal(loaded.q, traj.q)
    assert loaded.gripper is None


def test_load_array_rejections(tmp_path):
    np.savez(tmp_path / "noq.npz", x=np.zeros((3, 2)))
    with pytest.raises(DataError, match=r"noq\.npz.*missing key 'q'"):
        load_array(tmp_path / "noq.npz")
    q = np.zeros((4, 3))
    q[2, 1] = np.nan
    np.savez(tmp_path / "nan.npz", q=q, period_s=0.02)
    with pytest.raises(DataError, match=r"nan\.npz: row 3, column 2"):
        load_array(tmp_path / "nan.npz")
    np.savez(tmp_path / "noperiod.npz", q=np.zeros((4, 3)))
    with pytest.raises(DataError, match=r"noperiod\.npz.*'period_s'"):
        load_array(tmp_path / "noperiod.npz")
    np.savez(tmp_path / "flat.npz", q=np.zeros(4), period_s=0.02)
    with pytest.raises(DataError, match=r"flat\.npz.*shape"):
        load_array(tmp_path / "flat.npz")


def test_load_trajectory_unknown_suffix(tmp_path):
    with pytest.raises(DataError, match=r"x\.h5.*'\.h5'"):
        load_trajectory(tmp_path / "x.h5")


# -- generic CSV ----------------------------------------------------------------------------
def test_load_csv_columns_units_and_gripper(tmp_path):
    path = write(tmp_path / "ms.csv", "t_ms,gripper,j1,j2\n0,0,0.0,1.0\n20,1,0.1,1.1\n40,1,0.2,1.2\n")
    traj = load_csv(path, time_column="t_ms", time_unit="ms", n_joints=2)
    assert traj.period_s == 0.02 and traj.joint_names == ("j1", "j2")
    np.testing.assert_array_equal(traj.gripper, [0, 1, 1])
    only = load_csv(path, time_column="t_ms", joint_columns=["j2"], time_unit="ms")
    np.testing.assert_array_equal(only.q[:, 0], [1.0, 1.1, 1.2])
    with pytest.raises(ConfigError, match="time_unit"):
        load_csv(path, time_column="t_ms", time_unit="minutes")


def test_load_csv_resamples_non_uniform_sampling(tmp_path):
    # median interval 0.1 s, one sample late: values are linear in time so resampling is exact
    times = [0.0, 0.1, 0.2, 0.35, 0.4, 0.5]
    rows = "\n".join(f"{t},{2 * t},{-t}" for t in times)
    traj = load_csv(write(tmp_path / "nu.csv", "time,a,b\n" + rows + "\n"))
    assert traj.period_s == 0.1 and len(traj) == 6
    np.testing.assert_allclose(traj.q[:, 0], 2 * np.arange(6) * 0.1, atol=1e-12)
    assert traj.metadata["resampled_to_median_period"] is True


@pytest.mark.parametrize("text, pattern", [
    ("", r"bad\.csv: the file is empty"),
    ("time,a,b\n", r"bad\.csv: no data rows"),
    ("\n\n", r"bad\.csv: the file is empty"),
])
def test_csv_empty_files(tmp_path, text, pattern):
    with pytest.raises(DataError, match=pattern):
        load_csv(write(tmp_path / "bad.csv", text))


def test_csv_missing_time_column(tmp_path):
    path = simple_csv(tmp_path, ["0,1,2", "1,1,2"], header="t,a,b")
    with pytest.raises(DataError, match=r"bad\.csv: missing column 'time'"):
        load_csv(path)
    with pytest.raises(DataError, match=r"bad\.csv: missing column 'c'"):
        load_csv(path, time_column="t", joint_columns=["a", "c"])


def test_csv_wrong_joint_count(tmp_path):
    path = simple_csv(tmp_path, ["0,1,2", "1,1,2"])
    with pytest.raises(DataError, match=r"bad\.csv: expected 6 joint columns, found 2"):
        load_csv(path, n_joints=6)


def test_csv_non_numeric_cell_names_row_line_and_column(tmp_path):
    path = simple_csv(tmp_path, ["0,1,2", "0.02,1,2", "0.04,1,abc"])
    with pytest.raises(DataError, match=r"bad\.csv: row 3 \(line 4\), column 'b': 'abc' is not a number"):
        load_csv(path)
    path = simple_csv(tmp_path, ["0,1,2", "0.02,,2"])
    with pytest.raises(DataError, match=r"bad\.csv: row 2 \(line 3\), column 'a': '' is not a number"):
        load_csv(path)


@pytest.mark.parametrize("cell", ["nan", "inf", "-inf", "NaN"])
def test_csv_non_finite_cell(tmp_path, cell):
    path = simple_csv(tmp_path, ["0,1,2", f"0.02,{cell},2"])
    with pytest.raises(DataError, match=r"bad\.csv: row 2 \(line 3\), column 'a'.*not finite"):
        load_csv(path)


def test_csv_non_finite_time(tmp_path):
    path = simple_csv(tmp_path, ["0,1,2", "nan,1,2"])
    with pytest.raises(DataError, match=r"row 2 \(line 3\), column 'time'.*not finite"):
        load_csv(path)


@pytest.mark.parametrize("second", ["0.0", "-0.02"])
def test_csv_non_increasing_time(tmp_path, second):
    path = simple_csv(tmp_path, ["0.0,1,2", "0.02,1,2", f"{second},1,2"])
    with pytest.raises(DataError, match=r"bad\.csv: row 3 \(line 4\), column 'time'.*not after"):
        load_csv(path)


def test_csv_ragged_row(tmp_path):
    path = simple_csv(tmp_path, ["0,1,2", "0.02,1"])
    with pytest.raises(DataError, match=r"bad\.csv: row 2 \(line 3\) has 2 fields, the header has 3"):
        load_csv(path)


def test_csv_single_row_cannot_give_a_period(tmp_path):
    with pytest.raises(DataError, match=r"bad\.csv: column 'time' has a single row"):
        load_csv(simple_csv(tmp_path, ["0,1,2"]))


def test_csv_gripper_with_three_states(tmp_path):
    path = simple_csv(tmp_path, ["0,1,0", "1,1,1", "2,1,2"], header="time,a,gripper")
    with pytest.raises(DataError, match=r"bad\.csv: column 'gripper' must hold two gripper states"):
        load_csv(path)


# -- Parquet --------------------------------------------------------------------------------
def test_parquet_generic_and_rejections(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    pq.write_table(pa.table({"time": [0.0, 0.5, 1.0], "x": [1.0, 2.0, 3.0]}), tmp_path / "g.parquet")
    traj = load_parquet(tmp_path / "g.parquet")
    assert traj.period_s == 0.5 and traj.joint_names == ("x",)
    pq.write_table(pa.table({"time": [0.0, 0.5, 1.0], "x": [1.0, None, 3.0]}), tmp_path / "n.parquet")
    with pytest.raises(DataError, match=r"n\.parquet: row 2, column 'x': missing value"):
        load_parquet(tmp_path / "n.parquet")
    pq.write_table(pa.table({"time": [0.0, 0.5], "x": ["a", "b"]}), tmp_path / "s.parquet")
    with pytest.raises(DataError, match=r"s\.parquet: column 'x' has type string"):
        load_parquet(tmp_path / "s.parquet")
    pq.write_table(pa.table({"time": [0.0, 0.5, 0.4], "x": [1.0, 2.0, 3.0]}), tmp_path / "d.parquet")
    with pytest.raises(DataError, match=r"d\.parquet: row 3, column 'time'.*not after"):
        load_parquet(tmp_path / "d.parquet")
    pq.write_table(pa.table({"time": [0.0, 0.5], "x": [1.0, float("inf")]}), tmp_path / "i.parquet")
    with pytest.raises(DataError, match=r"i\.parquet: row 2, column 'x'.*not finite"):
        load_parquet(tmp_path / "i.parquet")


# -- Niryo log ------------------------------------------------------------------------------
def niryo_log(tmp_path: Path, gaps_at=(40, 90), n=130, gripper=("0", "1")) -> tuple[Path, np.ndarray]:
    rng = np.random.default_rng(0)
    intervals = 0.15 + rng.uniform(-0.002, 0.002, n - 1)
    for k in gaps_at:
        intervals[k - 1] = 3.0                      # a pause of the stick before row k
    times_ns = 1_700_000_000_000_000_000 + np.concatenate(([0], np.cumsum(np.round(intervals * 1e9)))).astype(np.int64)
    q = np.cumsum(rng.choice([-0.07, 0.0, 0.07], size=(n, 6)), axis=0) * np.array([1, 1, 1, 0.2, 0, 0])
    lines = [NIRYO_HEADER]
    for i in range(n):
        state = gripper[1] if 60 <= i < 100 else gripper[0]
        joints = ",".join(f"{v:.6f}" for v in q[i])
        lines.append(f"{times_ns[i]},jog,{times_ns[i] + 5000},0.15,{joints},{state}")
    path = tmp_path / "niryo.csv"
    path.write_text("\n".join(lines) + "\n")
    return path, np.round(q, 6)


def test_niryo_log_segments_at_gaps(tmp_path):
    path, q = niryo_log(tmp_path)
    segments = load_niryo_log(path)
    assert [len(s) for s in segments] == [40, 50, 40]
    assert all(abs(s.period_s - 0.15) < 0.002 for s in segments)
    np.testing.assert_array_equal(np.vstack([s.q for s in segments]), q)
    assert [s.metadata["gap_before_s"] for s in segments] == [0.0, 3.0, 3.0]
    assert segments[1].metadata["first_row"] == 41
    assert segments[2].metadata["start_time_s"] > segments[1].metadata["start_time_s"] + 3.0
    gripper = np.concatenate([s.gripper for s in segments])
    assert set(gripper) == {0.0, 1.0} and gripper[60] == 1.0 and gripper[59] == 0.0
    # a larger threshold keeps the log in one piece
    assert len(load_niryo_log(path, max_gap_periods=100)) == 1


def test_niryo_log_resampled(tmp_path):
    path, q = niryo_log(tmp_path)
    segments = load_niryo_log(path, period_s=0.02)
    first = segments[0]
    assert first.period_s == 0.02
    span_s = (first.metadata["log_period_s"]) * 39            # roughly; exact length below
    assert abs(len(first) - (span_s / 0.02 + 1)) < 2
    assert first.q[0].tolist() == q[0].tolist()
    # the gripper is held, the joints interpolated between log rows
    assert set(np.unique(first.gripper)) <= {0.0, 1.0}
    assert np.all(first.q.min(axis=0) >= q[:40].min(axis=0) - 1e-12)
    assert np.all(first.q.max(axis=0) <= q[:40].max(axis=0) + 1e-12)


def test_niryo_gripper_words_and_two_state_mapping(tmp_path):
    path, _ = niryo_log(tmp_path, gripper=("open", "closed"))
    gripper = np.concatenate([s.gripper for s in load_niryo_log(path)])
    assert gripper[0] == 0.0 and gripper[70] == 1.0
    path, _ = niryo_log(tmp_path, gripper=("1", "2"))
    segments = load_niryo_log(path)
    assert np.concatenate([s.gripper for s in segments])[70] == 1.0
    assert segments[0].metadata["gripper_mapping"] == {"1.0": 0.0, "2.0": 1.0}


def test_niryo_rejections(tmp_path):
    path, _ = niryo_log(tmp_path)
    lines = path.read_text().splitlines()
    header = lines[0].replace(",gripper_state", "")
    body = [l.rsplit(",", 1)[0] for l in lines[1:]]
    write(path, "\n".join([header, *body]) + "\n")
    with pytest.raises(DataError, match=r"niryo\.csv: missing column 'gripper_state'"):
        load_niryo_log(path)

    path, _ = niryo_log(tmp_path)
    lines = path.read_text().splitlines()
    fields = lines[5].split(",")
    fields[6] = "x"                                   # joint_3 of data row 5
    lines[5] = ",".join(fields)
    write(path, "\n".join(lines) + "\n")
    with pytest.raises(DataError, match=r"niryo\.csv: row 5 \(line 6\), column 'joint_3': 'x'"):
        load_niryo_log(path)

    path, _ = niryo_log(tmp_path)
    lines = path.read_text().splitlines()
    lines[7], lines[8] = lines[8], lines[7]
    write(path, "\n".join(lines) + "\n")
    with pytest.raises(DataError, match=r"niryo\.csv: row 8 \(line 9\), column 'timestamp'.*not after"):
        load_niryo_log(path)
    with pytest.raises(ConfigError, match="max_gap_periods"):
        load_niryo_log(path, max_gap_periods=0)


# -- load_trajectory: Niryo logs and joint counts -------------------------------------------
def test_load_trajectory_sends_niryo_logs_to_the_niryo_loader(tmp_path):
    path, q = niryo_log(tmp_path)
    segments = load_trajectory(path)
    assert isinstance(segments, list) and [len(s) for s in segments] == [40, 50, 40]
    expected = load_niryo_log(path)
    for got, want in zip(segments, expected):
        np.testing.assert_array_equal(got.q, want.q)
        assert got.metadata["format"] == "niryo_log"
    # the Niryo loader's own keywords pass through
    assert len(load_trajectory(path, max_gap_periods=100)) == 1
    assert load_trajectory(path, period_s=0.02)[0].period_s == 0.02
    assert len(load_trajectory(path, n_joints=6)) == 3
    with pytest.raises(DataError, match=r"niryo\.csv: expected 5 joint columns, but a Niryo One log has 6"):
        load_trajectory(path, n_joints=5)


def test_niryo_sniffing_skips_blank_lines_and_respects_csv_keywords(tmp_path):
    path, _ = niryo_log(tmp_path)
    write(path, "\n\n" + path.read_text())
    assert len(load_trajectory(path)) == 3
    # asking for load_csv's columns explicitly reads the log as one generic stream
    joints = [f"joint_{k}" for k in range(1, 7)]
    one = load_trajectory(path, time_column="timestamp", time_unit="ns", joint_columns=joints)
    assert isinstance(one, Trajectory) and one.joint_names == tuple(joints)
    assert one.metadata["gaps"] == 2


def test_generic_csv_with_a_timestamp_column_still_goes_to_load_csv(tmp_path):
    path = write(tmp_path / "ts.csv", "timestamp,a,b\n0,1,2\n1,1,2\n")
    with pytest.raises(DataError, match=r"ts\.csv: missing column 'time'"):
        load_trajectory(path)
    assert len(load_trajectory(path, time_column="timestamp")) == 2


@pytest.mark.parametrize("suffix", [".npz", ".parquet", ".csv"])
def test_load_trajectory_checks_the_joint_count(tmp_path, traj, suffix):
    path = save_trajectory(traj, tmp_path / f"stream{suffix}")
    assert load_trajectory(path, n_joints=6).n_joints == 6
    with pytest.raises(DataError, match=rf"stream\{suffix}: expected 3 joint columns, found 6"):
        load_trajectory(path, n_joints=3)
    with pytest.raises(ConfigError, match="'n_joints' must be an int >= 1 or None, got 0"):
        load_trajectory(path, n_joints=0)


def test_load_array_npy_checks_the_joint_count(tmp_path, traj):
    path = tmp_path / "q.npy"
    np.save(path, traj.q)
    assert load_array(path, period_s=0.02, n_joints=6).n_joints == 6
    with pytest.raises(DataError, match=r"q\.npy: expected 7 joint columns, found 6 \('q' has shape \(600, 6\)\)"):
        load_array(path, period_s=0.02, n_joints=7)


# -- gaps in generic files ------------------------------------------------------------------
def gap_rows(gap_s: float = 3.0, before: int = 50, after: int = 30, period: float = 0.02) -> list[str]:
    times = np.concatenate([np.arange(before) * period,
                            (before - 1) * period + gap_s + np.arange(after) * period])
    return [f"{t:.6f},{np.sin(t):.6f},{np.cos(t):.6f}" for t in times]


def test_csv_gap_is_recorded_not_silently_bridged(tmp_path):
    path = simple_csv(tmp_path, gap_rows())
    traj = load_csv(path)
    assert isinstance(traj, Trajectory) and traj.period_s == 0.02
    meta = traj.metadata
    assert meta["gaps"] == 1 and meta["gap_rows"] == [51]
    assert meta["longest_gap_s"] == pytest.approx(3.0) and meta["total_gap_s"] == pytest.approx(3.0)
    assert meta["gaps_interpolated"] is True and meta["max_gap_periods"] == 5.0
    assert len(traj) == 50 + 149 + 30                 # the 3 s are filled by interpolation ...
    report = check_quality(traj, max_lags=2)            # ... and the quality check says so
    assert report.n_gaps == 1 and report.longest_gap_s == pytest.approx(3.0)
    assert report.total_gap_s == pytest.approx(3.0)
    text = report.to_text()
    assert "gaps             1 (longest 3 s" in text
    assert any("bridged by interpolation" in note and "split_gaps=True" in note for note in report.notes)
    # a threshold above the gap treats it as ordinary (non-uniform) sampling
    assert load_csv(path, max_gap_periods=200).metadata["gaps"] == 0


def test_csv_without_gaps_records_none(tmp_path):
    traj = load_csv(simple_csv(tmp_path, gap_rows(gap_s=0.02)))
    assert traj.metadata["gaps"] == 0 and traj.metadata["gap_rows"] == []
    assert "gaps_interpolated" not in traj.metadata
    assert "resampled_to_median_period" not in traj.metadata
    assert check_quality(traj, max_lags=2).n_gaps == 0


def test_csv_split_gaps_returns_segments(tmp_path):
    rows = gap_rows()
    path = simple_csv(tmp_path, rows)
    segments = load_csv(path, split_gaps=True)
    assert isinstance(segments, list) and [len(s) for s in segments] == [50, 30]
    assert [s.metadata["gap_before_s"] for s in segments] == pytest.approx([0.0, 3.0])
    assert [s.metadata["first_row"] for s in segments] == [1, 51]
    assert segments[1].metadata["start_time_s"] == pytest.approx(0.98 + 3.0)
    assert all(s.period_s == 0.02 for s in segments)
    values = np.array([[float(v) for v in r.split(",")[1:]] for r in rows])
    np.testing.assert_array_equal(np.vstack([s.q for s in segments]), values)
    report = check_quality(segments, max_lags=2)
    assert report.n_gaps == 1 and report.n_segments == 2 and report.n_commands == 80
    assert not any("interpolation" in note for note in report.notes)
    assert len(load_csv(simple_csv(tmp_path, gap_rows(gap_s=0.02)), split_gaps=True)) == 1


def test_parquet_gaps_and_saved_gap_records(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    times = np.concatenate([np.arange(20) * 0.1, 1.9 + 2.0 + np.arange(10) * 0.1])
    pq.write_table(pa.table({"time": times, "x": np.arange(30.0)}), tmp_path / "g.parquet")
    traj = load_parquet(tmp_path / "g.parquet")
    assert traj.metadata["gaps"] == 1 and traj.metadata["longest_gap_s"] == pytest.approx(2.0)
    assert [len(s) for s in load_parquet(tmp_path / "g.parquet", split_gaps=True)] == [20, 10]
    # the record survives saving the bridged stream and loading it again
    for suffix in (".npz", ".parquet"):
        back = load_trajectory(save_trajectory(traj, tmp_path / f"again{suffix}"))
        assert back.metadata["gaps"] == 1 and back.metadata["gap_rows"] == [21]
        assert check_quality(back, max_lags=1).n_gaps == 1


@pytest.mark.parametrize("kwargs, pattern", [
    ({"max_gap_periods": 0}, "'max_gap_periods' must be a finite number > 0, got 0"),
    ({"max_gap_periods": float("nan")}, "'max_gap_periods'.*got nan"),
    ({"max_gap_periods": "x"}, "'max_gap_periods'.*got 'x'"),
    ({"split_gaps": "yes"}, "'split_gaps' must be True or False, got 'yes'"),
])
def test_gap_argument_rejections(tmp_path, kwargs, pattern):
    path = simple_csv(tmp_path, gap_rows())
    with pytest.raises(ConfigError, match=pattern):
        load_csv(path, **kwargs)


# -- messages and saving --------------------------------------------------------------------
@pytest.mark.parametrize("cell, shown", [("nan", "nan"), ("inf", "inf"), ("-inf", "-inf")])
def test_messages_show_plain_numbers(tmp_path, cell, shown):
    with pytest.raises(DataError, match=rf"column 'a': value {shown} is not finite$") as caught:
        load_csv(simple_csv(tmp_path, ["0,1,2", f"0.02,{cell},2"]))
    assert "np." not in str(caught.value)
    q = np.zeros((3, 2))
    q[1, 0] = float(cell)
    np.savez(tmp_path / "bad.npz", q=q, period_s=0.02)
    with pytest.raises(DataError, match=rf"row 2, column 1 of 'q' is {shown} \(not finite\)") as caught:
        load_array(tmp_path / "bad.npz")
    assert "np." not in str(caught.value)


def test_time_message_shows_plain_integers(tmp_path):
    path = write(tmp_path / "ns.csv", "time,a\n0,1\n20,1\n20,1\n")
    with pytest.raises(DataError, match=r"time 20 is not after the previous row's 20 ") as caught:
        load_csv(path, time_unit="ns")
    assert "np." not in str(caught.value)


@pytest.mark.parametrize("suffix", [".npz", ".parquet", ".csv"])
def test_save_creates_folders_with_usual_permissions(tmp_path, traj, suffix):
    path = save_trajectory(traj, tmp_path / "a" / "b" / f"stream{suffix}")
    assert path.is_file()
    mask = os.umask(0)
    os.umask(mask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~mask
    assert len(load_trajectory(path)) == len(traj)
    assert os.listdir(path.parent) == [path.name]


def test_save_under_a_file_is_rejected(tmp_path, traj):
    (tmp_path / "file").write_text("x")
    with pytest.raises(DataError, match=r"file exists and is not a folder"):
        save_trajectory(traj, tmp_path / "file" / "stream.npz")


def test_failed_parquet_write_keeps_the_old_file(tmp_path, traj, monkeypatch):
    import pyarrow.parquet as pq

    path = save_trajectory(traj.head(10), tmp_path / "stream.parquet")

    def boom(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(pq, "write_table", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        save_trajectory(traj.head(30), path)
    monkeypatch.undo()
    assert len(load_parquet(path)) == 10
    assert sorted(os.listdir(tmp_path)) == ["stream.parquet"]
