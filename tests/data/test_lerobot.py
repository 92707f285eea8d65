"""LeRobot v3.0 datasets: episodes as segments, columns, units, every rejection, the real one."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from foreco.data import describe_recording, load_lerobot, load_recording, recording_summary
from foreco.errors import ConfigError, DataError

from .lerobot_folder import STATE_NAMES, episode_values, rewrite, write_lerobot

REAL = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "real" / \
    "piper-leader-follower" / "dataset"
needs_real = pytest.mark.skipif(not (REAL / "meta" / "info.json").is_file(),
                                reason=f"the Piper recording is not at {REAL} (it is read from "
                                       "the shared folder, never copied into the repository)")


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    return write_lerobot(tmp_path / "ds")


# -- episodes, joints, units ----------------------------------------------------------------
def test_episodes_over_two_files_become_segments_in_radians(folder):
    segments = load_lerobot(folder)
    assert [len(s) for s in segments] == [40, 25, 60, 30]
    for e, seg in enumerate(segments):
        expected = episode_values(len(seg), e).astype(np.float64)
        np.testing.assert_allclose(seg.q, np.deg2rad(expected[:, :3]), rtol=0, atol=1e-12)
        np.testing.assert_array_equal(seg.gripper, expected[:, 3])      # as recorded
        assert seg.period_s == 1 / 15 and seg.joint_names == STATE_NAMES[:3]
        meta = seg.metadata
        assert meta["format"] == "lerobot" and meta["segment"] == e and meta["n_segments"] == 4
        assert meta["episode_index"] == e and meta["fps"] == 15.0
        assert meta["units"] == "deg" and meta["units_source"] == "range"
        assert "> 2 pi" in meta["units_evidence"]
        assert meta["columns"] == ["observation.state"]
        assert meta["gripper_column"] == "gripper.pos" and meta["source"] == str(folder)
    starts = [s.metadata["start_time_s"] for s in segments]
    assert starts == pytest.approx([0.0, 40 / 15, 65 / 15, 125 / 15], abs=1e-12)
    assert [s.metadata["gap_before_s"] for s in segments] == [0.0, 1 / 15, 1 / 15, 1 / 15]
    assert segments[0].metadata["data_files"] == ["data/chunk-000/file-000.parquet"]
    assert segments[3].metadata["data_files"] == ["data/chunk-000/file-001.parquet"]
    summary = recording_summary(segments)                  # nominal time: span == motion
    assert summary["span_s"] == pytest.approx(summary["motion_s"]) == pytest.approx(155 / 15)


def test_frames_are_ordered_by_frame_index_and_episodes_may_span_files(tmp_path):
    folder = write_lerobot(tmp_path / "ds", lengths=(30, 20), files=1)
    path = folder / "data" / "chunk-000" / "file-000.parquet"

    def shuffle(columns):
        order = np.random.default_rng(0).permutation(len(columns["frame_index"]))
        return {k: [v[i] for i in order] for k, v in columns.items()}

    rewrite(path, shuffle)
    segments = load_lerobot(folder)
    np.testing.assert_allclose(segments[0].q, np.deg2rad(episode_values(30, 0)[:, :3]
                                                         .astype(np.float64)), atol=1e-12)
    # episode 1 split over two files, its second half in a file of its own
    rewrite(path, lambda c: {k: [v[i] for i in range(len(v)) if not (
        c["episode_index"][i] == 1 and c["frame_index"][i] >= 10)] for k, v in c.items()})
    full = write_lerobot(tmp_path / "full", lengths=(30, 20), files=1)
    second = full / "data" / "chunk-000" / "file-000.parquet"
    rewrite(second, lambda c: {k: [v[i] for i in range(len(v)) if
                                   c["episode_index"][i] == 1 and c["frame_index"][i] >= 10]
                               for k, v in c.items()})
    second.rename(folder / "data" / "chunk-000" / "file-001.parquet")
    split = load_lerobot(folder)
    assert [len(s) for s in split] == [30, 20]
    assert split[1].metadata["data_files"] == ["data/chunk-000/file-000.parquet",
                                               "data/chunk-000/file-001.parquet"]
    np.testing.assert_allclose(split[1].q, segments[1].q, atol=0)


def test_joints_gripper_and_units_chosen_explicitly(folder):
    picked = load_lerobot(folder, joints="joint_3.pos, joint_1.pos", gripper=False, units="rad")
    raw = episode_values(40, 0).astype(np.float64)
    np.testing.assert_array_equal(picked[0].q, raw[:, [2, 0]])          # rad: not converted
    assert picked[0].joint_names == ("joint_3.pos", "joint_1.pos") and picked[0].gripper is None
    assert picked[0].metadata["units_source"] == "argument"
    assert picked[0].metadata["left_out_columns"] == ["joint_2.pos", "gripper.pos"]
    # the gripper may be a joint when asked for by name, and another column the gripper
    as_joint = load_lerobot(folder, joints=["gripper.pos"], gripper="joint_1.pos", units="deg")
    np.testing.assert_allclose(as_joint[0].q[:, 0], np.deg2rad(raw[:, 3]), atol=1e-12)
    np.testing.assert_array_equal(as_joint[0].gripper, raw[:, 0])
    action = load_lerobot(folder, columns="action", units="rad")
    assert action[0].joint_names == ("a.pos", "b.pos") and action[0].gripper is None


def test_units_from_info_json_and_from_a_small_range(tmp_path):
    small = [episode_values(20, e) / 40.0 for e in range(2)]      # |value| <= 1.25 plus gripper
    small = [np.column_stack([v[:, :3], np.zeros(20)]) for v in small]
    folder = write_lerobot(tmp_path / "rad", lengths=(20, 20), values=small)
    segments = load_lerobot(folder)
    assert segments[0].metadata["units"] == "rad" and segments[0].metadata["units_source"] == "range"
    assert "<= 2 pi" in segments[0].metadata["units_evidence"]
    np.testing.assert_array_equal(segments[0].q, small[0][:, :3].astype(np.float32))
    stated = write_lerobot(tmp_path / "stated", lengths=(20, 20), values=small,
                           state_unit="degrees")
    converted = load_lerobot(stated)
    assert converted[0].metadata["units"] == "deg"
    assert converted[0].metadata["units_source"] == "info.json"
    np.testing.assert_allclose(converted[0].q, np.deg2rad(small[0][:, :3].astype(np.float32)),
                               atol=1e-15)
    bad = write_lerobot(tmp_path / "bad", lengths=(20, 20), values=small, state_unit="furlongs")
    with pytest.raises(DataError, match=r"info\.json: feature 'observation.state' has unit"):
        load_lerobot(bad)


def test_a_short_episode_is_kept(tmp_path):
    segments = load_lerobot(write_lerobot(tmp_path / "ds", lengths=(30, 1, 2)))
    assert [len(s) for s in segments] == [30, 1, 2]


def test_load_recording_reads_a_folder_and_resamples_on_request(folder):
    segments = load_recording(folder)
    assert describe_recording(segments) == ("4 segments, 155 commands at 66.67 ms, 10.3 s of "
                                            "motion; units deg inferred from the values' range "
                                            "(give them explicitly if that is wrong)")
    fast = load_recording(folder, period_s=0.02, joints=["joint_1.pos"])
    assert all(s.period_s == 0.02 and s.n_joints == 1 for s in fast)
    assert len(fast) == 4 and len(fast[0]) == 131       # 0 .. 2.6 s (39 periods of 1/15 s)
    assert fast[0].metadata["resampled_from_period_s"] == 1 / 15
    with pytest.raises(ConfigError, match=r"pauses='hold'.*episodes of a LeRobot dataset are "
                                          r"separate recordings"):
        load_recording(folder, pauses="hold")


# -- rejections -----------------------------------------------------------------------------
def test_missing_folder_info_and_data(tmp_path, folder):
    with pytest.raises(FileNotFoundError, match="nope: no such folder"):
        load_lerobot(tmp_path / "nope")
    (folder / "meta" / "info.json").unlink()
    with pytest.raises(DataError, match=r"ds: missing meta/info\.json"):
        load_lerobot(folder)
    with pytest.raises(DataError, match="a LeRobot dataset is a folder"):
        load_lerobot(folder / "data" / "chunk-000" / "file-000.parquet")
    empty = write_lerobot(tmp_path / "empty")
    for path in (empty / "data" / "chunk-000").iterdir():
        path.unlink()
    with pytest.raises(DataError, match=r"empty: no data files data/chunk-\*/file-\*\.parquet"):
        load_lerobot(empty)


@pytest.mark.parametrize("changes, pattern", [
    ({"codebase_version": "v2.1"}, r"'codebase_version' is 'v2.1'; only LeRobot v3.x"),
    ({"fps": 0}, r"'fps' must be a number > 0, got 0"),
    ({"fps": "15"}, r"'fps' must be a number > 0, got '15'"),
    ({"total_episodes": 5}, r"'total_episodes' is 5, but the data files hold 4 episode\(s\); "
                            r"missing episode_index \[4\]"),
    ({"total_frames": 150}, r"'total_frames' is 150, but the data files hold 155 frames"),
])
def test_info_json_rejections(tmp_path, changes, pattern):
    with pytest.raises(DataError, match=pattern):
        load_lerobot(write_lerobot(tmp_path / "ds", info_changes=changes))


def test_feature_and_column_rejections(folder):
    with pytest.raises(DataError, match=r"no feature 'observation.velocity'.*numeric features: "
                                        r"\['action', 'observation.state'\]"):
        load_lerobot(folder, columns="observation.velocity")
    with pytest.raises(DataError, match=r"feature 'observation.images.front' has dtype 'video'"):
        load_lerobot(folder, columns="observation.images.front")
    with pytest.raises(DataError, match=r"no joint column 'joint_9.pos'"):
        load_lerobot(folder, joints=["joint_9.pos"])
    with pytest.raises(ConfigError, match=r"'units' must be one of \('deg', 'rad'\)"):
        load_lerobot(folder, units="degrees")
    with pytest.raises(ConfigError, match=r"'joints' must name distinct columns"):
        load_lerobot(folder, joints=["joint_1.pos", "joint_1.pos"])
    with pytest.raises(ConfigError, match=r"'gripper' column 'joint_1.pos' is also one of"):
        load_lerobot(folder, joints=["joint_1.pos"], gripper="joint_1.pos")
    path = folder / "data" / "chunk-000" / "file-001.parquet"
    rewrite(path, lambda c: {k: v for k, v in c.items() if k != "observation.state"})
    with pytest.raises(DataError, match=r"file-001\.parquet: missing column 'observation.state'"):
        load_lerobot(folder)


def test_several_gripper_columns_need_a_choice(tmp_path):
    names = ("joint_1.pos", "left_gripper.pos", "right_gripper.pos")
    values = [np.column_stack([episode_values(10, 0)[:, :1], np.zeros((10, 2))])]
    folder = write_lerobot(tmp_path / "ds", lengths=(10,), files=1, names=names, values=values)
    with pytest.raises(DataError, match=r"several gripper columns \['left_gripper.pos', "
                                        r"'right_gripper.pos'\]; pass gripper=NAME or False"):
        load_lerobot(folder)
    assert load_lerobot(folder, gripper="left_gripper.pos", units="deg")[0].n_joints == 1


def test_non_contiguous_and_repeated_frames_name_file_episode_and_row(tmp_path):
    folder = write_lerobot(tmp_path / "ds")
    path = folder / "data" / "chunk-000" / "file-001.parquet"      # episodes 2 and 3
    rewrite(path, lambda c: {k: [v[i] for i in range(len(v)) if i != 17] for k, v in c.items()})
    with pytest.raises(DataError, match=r"file-001\.parquet: episode 2, row 18 \(frame_index "
                                        r"18\): frame_index 18 follows 16: frame\(s\) 17..17 are "
                                        r"missing"):
        load_lerobot(folder)
    again = write_lerobot(tmp_path / "again")
    path = again / "data" / "chunk-000" / "file-000.parquet"

    def repeat(columns):
        columns["frame_index"][5] = 4
        return columns

    rewrite(path, repeat)
    with pytest.raises(DataError, match=r"file-000\.parquet: episode 0, row 6 \(frame_index 4\): "
                                        r"frame_index 4 appears twice"):
        load_lerobot(again)


def test_wrong_fps_is_reported_not_resampled(tmp_path):
    folder = write_lerobot(tmp_path / "ds", fps=15, info_changes={"fps": 30})
    with pytest.raises(DataError, match=r"file-000\.parquet: episode 0, row 2 \(frame_index 1\): "
                                        r"timestamp 0.0666667 s, but frame_index / fps gives "
                                        r"0.0333333 s at fps 30"):
        load_lerobot(folder)
    # a tolerance wide enough accepts the stamps (and the period comes from info.json)
    assert load_lerobot(folder, timestamp_tolerance_s=10.0)[0].period_s == 1 / 30
    with pytest.raises(ConfigError, match="'timestamp_tolerance_s'"):
        load_lerobot(folder, timestamp_tolerance_s=-1)


def test_nan_and_ragged_rows_name_the_place(tmp_path):
    values = [episode_values(n, e) for e, n in enumerate((40, 25, 60, 30))]
    values[2][7, 1] = np.nan
    folder = write_lerobot(tmp_path / "ds", values=values)
    with pytest.raises(DataError, match=r"file-001\.parquet: episode 2, row 8 \(frame_index 7\), "
                                        r"column 'joint_2.pos': value nan is not finite"):
        load_lerobot(folder)
    # a NaN in a column that is not read does no harm
    assert len(load_lerobot(folder, joints=["joint_1.pos"], gripper=False)) == 4
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = folder / "data" / "chunk-000" / "file-000.parquet"
    table = pq.read_table(path)
    rows = table.column("observation.state").to_pylist()
    rows[3] = rows[3][:2]
    table = table.set_column(table.column_names.index("observation.state"), "observation.state",
                             pa.array(rows, type=pa.list_(pa.float32())))
    pq.write_table(table, path)
    with pytest.raises(DataError, match=r"file-000\.parquet: row 4, column 'observation.state' "
                                        r"has 2 values, meta/info.json says 4"):
        load_lerobot(folder)


# -- the real recording ---------------------------------------------------------------------
@needs_real
def test_the_piper_recording():
    info = json.loads((REAL / "meta" / "info.json").read_text())
    segments = load_lerobot(REAL)
    assert len(segments) == 55 == info["total_episodes"]
    assert sum(len(s) for s in segments) == 13_331 == info["total_frames"]
    assert all(s.period_s == 1 / 15 and s.metadata["fps"] == 15.0 for s in segments)
    assert [s.metadata["episode_index"] for s in segments] == list(range(55))
    assert segments[0].joint_names == tuple(f"joint_{k}.pos" for k in range(1, 7))
    assert segments[0].metadata["gripper_column"] == "gripper.pos"
    meta = segments[0].metadata
    assert meta["units"] == "deg" and meta["units_source"] == "range"
    # joint_2.pos reaches -100 (as recorded) and joint 4 barely moves (README)
    q = np.vstack([s.q for s in segments])
    assert math.degrees(q[:, 1].min()) == pytest.approx(-100.0, abs=1e-3)
    assert math.degrees(np.ptp(q[:, 3])) < 3.0
    summary = recording_summary(segments)
    assert summary["motion_s"] == pytest.approx(13_331 / 15)
    assert summary["span_s"] == pytest.approx(summary["motion_s"])
    assert min(len(s) for s in segments) == 150 and max(len(s) for s in segments) == 381
    assert len(load_recording(REAL)) == 55
