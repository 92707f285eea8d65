"""Loaders: round trips, Niryo log segmenting and resampling, and every rejection."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from foreco.data import (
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
