"""Small LeRobot v3.0 dataset folders written with pyarrow, for tests that must always run."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Sequence

import numpy as np

STATE_NAMES = ("joint_1.pos", "joint_2.pos", "joint_3.pos", "gripper.pos")


def episode_values(length: int, episode: int, width: int = len(STATE_NAMES),
                   scale_deg: float = 40.0) -> np.ndarray:
    """Smooth joint values in degrees (|value| up to ``scale_deg``), gripper 0..100 last."""
    t = np.arange(length) / 15.0
    cols = [scale_deg * np.sin(0.3 * (j + 1) * t + episode) for j in range(width - 1)]
    cols.append(50.0 + 50.0 * np.sin(0.2 * t + episode))
    return np.column_stack(cols).astype(np.float32)


def write_lerobot(root: Path, lengths: Sequence[int] = (40, 25, 60, 30), files: int = 2,
                  fps: float = 15, names: Sequence[str] = STATE_NAMES,
                  values: Sequence[np.ndarray] | None = None,
                  info_changes: dict[str, Any] | None = None,
                  state_unit: Any = None) -> Path:
    """A LeRobot v3.0 folder: episodes ``0 .. len(lengths)-1`` spread over ``files`` files.

    ``values[e]`` (T_e, len(names)) are the ``observation.state`` rows of episode ``e``
    (default :func:`episode_values`); an ``action`` feature of 2 values is written too. The
    timestamps are ``frame_index / fps`` as float32, like LeRobot's recorder writes them.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    root = Path(root)
    (root / "meta").mkdir(parents=True, exist_ok=True)
    values = [episode_values(n, e, len(names)) for e, n in enumerate(lengths)] \
        if values is None else [np.asarray(v, dtype=np.float32) for v in values]
    state: dict[str, Any] = {"dtype": "float32", "shape": [len(names)], "names": list(names)}
    if state_unit is not None:
        state["unit"] = state_unit
    info: dict[str, Any] = {
        "codebase_version": "v3.0", "fps": fps, "robot_type": "test",
        "total_episodes": len(lengths), "total_frames": int(sum(lengths)),
        "features": {
            "action": {"dtype": "float32", "shape": [2], "names": ["a.pos", "b.pos"]},
            "observation.state": state,
            "observation.images.front": {"dtype": "video", "shape": [4, 4, 3],
                                         "names": ["height", "width", "channels"]},
            "timestamp": {"dtype": "float32", "shape": [1], "names": None},
            "frame_index": {"dtype": "int64", "shape": [1], "names": None},
            "episode_index": {"dtype": "int64", "shape": [1], "names": None},
            "index": {"dtype": "int64", "shape": [1], "names": None},
            "task_index": {"dtype": "int64", "shape": [1], "names": None},
        },
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
    }
    info.update(info_changes or {})
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=2))
    groups = np.array_split(np.arange(len(lengths)), files)
    index = 0
    for number, episodes in enumerate(groups):
        rows: dict[str, list] = {k: [] for k in ("action", "observation.state", "timestamp",
                                                 "frame_index", "episode_index", "index",
                                                 "task_index")}
        for e in episodes:
            for f in range(lengths[e]):
                rows["observation.state"].append(values[e][f].tolist())
                rows["action"].append([0.0, 1.0])
                rows["timestamp"].append(np.float32(f / fps))
                rows["frame_index"].append(f)
                rows["episode_index"].append(int(e))
                rows["index"].append(index)
                rows["task_index"].append(0)
                index += 1
        table = pa.table({
            "action": pa.array(rows["action"], type=pa.list_(pa.float32(), 2)),
            "observation.state": pa.array(rows["observation.state"],
                                          type=pa.list_(pa.float32(), len(names))),
            "timestamp": pa.array(rows["timestamp"], type=pa.float32()),
            **{k: pa.array(rows[k], type=pa.int64()) for k in ("frame_index", "episode_index",
                                                               "index", "task_index")},
        })
        target = root / "data" / "chunk-000" / f"file-{number:03d}.parquet"
        target.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(table, target)
    return root


def rewrite(path: Path, change) -> None:
    """Apply ``change(dict of column lists) -> dict`` to one data file and write it back."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    columns = change({name: table.column(name).to_pylist() for name in table.column_names})
    types = {name: table.schema.field(name).type for name in table.column_names}
    pq.write_table(pa.table({name: pa.array(v, type=types.get(name)) for name, v
                             in columns.items()}), path)
