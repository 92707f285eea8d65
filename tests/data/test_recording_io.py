"""Recording files: every segment in one file (``segment`` column), and back, to 1e-12."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from foreco.data import (Trajectory, load_csv, load_lerobot, load_parquet, load_recording,
                         load_trajectory, save_recording)
from foreco.errors import DataError

from .lerobot_folder import write_lerobot

SUFFIXES = (".npz", ".parquet", ".csv")


def recording(period: float = 0.15, gripper: bool = True) -> list[Trajectory]:
    """Three segments with pauses between them, like a joystick log."""
    rng = np.random.default_rng(1)
    starts, lengths, gaps = [], [12, 30, 7], [0.0, 2.5, 7.25]
    t = 1.0
    out = []
    for k, (n, gap) in enumerate(zip(lengths, gaps)):
        t = t + gap if k else t
        q = np.cumsum(rng.normal(0, 0.05, (n, 3)), axis=0)
        grip = (rng.random(n) > 0.5).astype(float) * 37.5 if gripper else None
        out.append(Trajectory(q, period, ("a", "b", "c"), grip,
                              {"source": "log.csv", "segment": k, "n_segments": 3,
                               "start_time_s": t, "gap_before_s": gap, "format": "niryo_log",
                               "episode": f"e{k}"}))
        starts.append(t)
        t += (n - 1) * period
    return out


def assert_same(back: list[Trajectory], segments: list[Trajectory]) -> None:
    assert len(back) == len(segments)
    for got, want in zip(back, segments):
        np.testing.assert_allclose(got.q, want.q, rtol=0, atol=1e-12)
        assert got.joint_names == want.joint_names
        assert abs(got.period_s - want.period_s) < 1e-12
        if want.gripper is None:
            assert got.gripper is None
        else:
            np.testing.assert_allclose(got.gripper, want.gripper, rtol=0, atol=1e-12)
        for key in ("segment", "n_segments", "start_time_s", "gap_before_s"):
            assert got.metadata[key] == pytest.approx(want.metadata[key], abs=1e-12), key


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_round_trip_keeps_every_segment(tmp_path, suffix):
    segments = recording()
    path = save_recording(segments, tmp_path / f"rec{suffix}")
    back = load_recording(path)
    assert_same(back, segments)
    assert all(s.metadata["source"] == str(path) for s in back)
    if suffix != ".csv":                        # npz and parquet keep each segment's metadata
        assert [s.metadata["episode"] for s in back] == ["e0", "e1", "e2"]
        assert back[0].metadata["imported_from"] == "log.csv"
        assert back[0].metadata["format"] == "niryo_log"
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]
    # the loaders alone give the segments too (no split_gaps needed)
    assert len(load_trajectory(path)) == 3


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_lerobot_round_trip(tmp_path, suffix):
    segments = load_lerobot(write_lerobot(tmp_path / "ds", lengths=(40, 1, 25, 60)))
    path = save_recording(segments, tmp_path / f"rec{suffix}")
    back = load_recording(path)
    assert_same(back, segments)
    assert back[0].period_s == pytest.approx(1 / 15, abs=1e-12)
    if suffix != ".csv":
        assert back[2].metadata["episode_index"] == 2 and back[2].metadata["units"] == "deg"


def test_segments_without_start_times_are_laid_end_to_end(tmp_path):
    segments = [Trajectory(np.arange(5.0)[:, None], 0.02), Trajectory(np.ones((3, 1)), 0.02,
                                                                        metadata={"gap_before_s": 1.0})]
    back = load_recording(save_recording(segments, tmp_path / "r.parquet"))
    assert [s.metadata["start_time_s"] for s in back] == pytest.approx([0.0, 0.08 + 1.0])
    single = load_recording(save_recording(segments[0], tmp_path / "one.csv"))
    assert len(single) == 1 and single[0].metadata["segment"] == 0


def test_save_recording_rejections(tmp_path):
    a, b, c = recording()
    with pytest.raises(DataError, match=r"segment 1 has period_s 0.02, segment 0 has 0.15; "
                                        r"resample them"):
        save_recording([a, Trajectory(b.q, 0.02, b.joint_names, b.gripper, b.metadata)],
                       tmp_path / "r.npz")
    with pytest.raises(DataError, match=r"segment 1 has joints \('x', 'y', 'z'\)"):
        save_recording([a, Trajectory(b.q, 0.15, ("x", "y", "z"), b.gripper, b.metadata)],
                       tmp_path / "r.npz")
    with pytest.raises(DataError, match=r"segment 1 has no gripper, segment 0 has one"):
        save_recording([a, Trajectory(b.q, 0.15, b.joint_names, None, b.metadata)],
                       tmp_path / "r.npz")
    with pytest.raises(DataError, match=r"segment 1 starts at 1 s, not after segment 0 ends"):
        save_recording([a, b.with_metadata(start_time_s=1.0)], tmp_path / "r.npz")
    with pytest.raises(DataError, match=r"segment 1 has no 'start_time_s'"):
        save_recording([a, Trajectory(b.q, 0.15, b.joint_names, b.gripper)], tmp_path / "r.npz")
    with pytest.raises(DataError, match=r"clash with the 'time'/'segment'"):
        save_recording([Trajectory(np.zeros((2, 1)), 0.1, ("segment",))], tmp_path / "r.csv")
    with pytest.raises(DataError, match=r"r\.txt: save_recording writes"):
        save_recording([a], tmp_path / "r.txt")
    with pytest.raises(DataError, match="non-empty list of Trajectory"):
        save_recording([], tmp_path / "r.npz")
    assert not list(tmp_path.iterdir())


def test_failed_write_keeps_the_old_file(tmp_path, monkeypatch):
    path = save_recording(recording(), tmp_path / "r.csv")

    def boom(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(np, "savetxt", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        save_recording(recording()[:1], path)
    monkeypatch.undo()
    assert len(load_recording(path)) == 3 and sorted(os.listdir(tmp_path)) == ["r.csv"]


# -- a segment column written by hand -------------------------------------------------------
def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_segment_column_gives_the_boundaries(tmp_path):
    # two declared segments only 0.1 s apart: no gap would split them, the column does
    rows = [f"{0.1 * i:.1f},{s},{i}.0" for i, s in enumerate([4, 4, 4, 9, 9])]
    path = write(tmp_path / "s.csv", "time,segment,x\n" + "\n".join(rows) + "\n")
    segments = load_csv(path)
    assert [len(s) for s in segments] == [3, 2] and segments[0].joint_names == ("x",)
    assert [s.metadata["declared_segment"] for s in segments] == [4, 9]
    assert [s.metadata["start_time_s"] for s in segments] == pytest.approx([0.0, 0.3])
    assert segments[1].metadata["first_row"] == 4
    # the segment column is a joint only when asked for
    assert load_csv(path, joint_columns=["segment", "x"]).n_joints == 2


def test_segment_rows_must_be_contiguous(tmp_path):
    rows = [f"{0.1 * i:.1f},{s},1" for i, s in enumerate([0, 0, 1, 0])]
    path = write(tmp_path / "s.csv", "time,segment,x\n" + "\n".join(rows) + "\n")
    with pytest.raises(DataError, match=r"s\.csv: row 4 \(line 5\), column 'segment': segment 0 "
                                        r"starts again \(it began at row 1\)"):
        load_csv(path)
    bad = write(tmp_path / "f.csv", "time,segment,x\n0,0.5,1\n1,0.5,1\n")
    with pytest.raises(DataError, match=r"f\.csv: row 1 \(line 2\), column 'segment'"):
        load_csv(bad)


def test_gaps_inside_a_declared_segment(tmp_path):
    times = [0.0, 0.1, 0.2, 3.2, 3.3, 3.4, 3.5]
    rows = [f"{t},0,{t}" for t in times]
    path = write(tmp_path / "g.csv", "time,segment,x\n" + "\n".join(rows) + "\n")
    whole = load_csv(path)                      # recorded, bridged by interpolation
    assert len(whole) == 1 and whole[0].metadata["gaps"] == 1
    assert whole[0].metadata["gap_rows"] == [4] and whole[0].metadata["resampled_on_stamps"]
    assert [len(s) for s in load_csv(path, split_gaps=True)] == [3, 4]
    assert [len(s) for s in load_recording(path)] == [3, 4]         # load_recording splits


def test_parquet_segment_column_without_foreco_metadata(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    pq.write_table(pa.table({"time": [0.0, 0.5, 1.0, 10.0, 10.5], "segment": [0, 0, 0, 1, 1],
                             "j": [1.0, 2.0, 3.0, 4.0, 5.0]}), tmp_path / "p.parquet")
    segments = load_parquet(tmp_path / "p.parquet")
    assert [s.q[:, 0].tolist() for s in segments] == [[1.0, 2.0, 3.0], [4.0, 5.0]]
    assert segments[1].metadata["gap_before_s"] == 9.0 and segments[0].period_s == 0.5
