"""Bad or unusual input files at the data boundary (issue 14): each a clear error naming the file
(and the row where there is one) before any work, or, where the file is fine, loaded.

Through the command line: ``.npy`` files with ``--period-ms``, a CSV with a UTF-8 byte order
mark, binary or undecodable ``.csv`` and ``.toml`` files, pickled ``.npz``/``.npy`` files, and a
bad value deep in a Niryo log blamed on its own row.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from foreco.cli import main
from foreco.data import load_niryo_log, load_recording
from foreco.errors import DataError

from .test_data_loaders import NIRYO_HEADER


def _error(capsys, argv) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("foreco: error: "), err
    return err.splitlines()[0]


def _npy(tmp_path: Path, n: int = 60) -> Path:
    rng = np.random.default_rng(1)
    path = tmp_path / "q.npy"
    np.save(path, np.cumsum(rng.normal(0, 0.01, (n, 6)), axis=0))
    return path


# -- .npy: --period-ms gives the period it lacks ---------------------------------------------
def test_npy_without_period_names_the_flag(tmp_path, capsys):
    path = _npy(tmp_path)
    line = _error(capsys, ["data", "check", str(path)])
    assert str(path) in line and "--period-ms" in line and "no time stamps" in line
    line = _error(capsys, ["train", str(path), "-o", str(tmp_path / "m.npz")])
    assert "--period-ms" in line


def test_npy_with_period_ms_loads_at_that_period(tmp_path, capsys):
    path = _npy(tmp_path)
    assert main(["data", "check", str(path), "--period-ms", "20", "--max-lags", "2"]) == 0
    assert "60 in 1 segment(s), period 20 ms" in capsys.readouterr().out
    model = tmp_path / "m.npz"
    assert main(["train", str(path), "--period-ms", "20", "--model", "var", "--lags", "2",
                 "--no-calibrate", "-o", str(model)]) == 0
    assert "60 commands at 20 ms" in capsys.readouterr().out and model.exists()
    segments = load_recording(path, period_s=0.05)                       # the library too
    assert segments[0].period_s == 0.05 and len(segments[0]) == 60


def test_npy_period_for_a_caller_that_resamples_itself(tmp_path):
    segments = load_recording(_npy(tmp_path), array_period_s=0.02)
    assert segments[0].period_s == 0.02 and len(segments[0]) == 60
    csv = tmp_path / "t.csv"
    csv.write_text("time,a\n0,1\n0.1,2\n0.2,3\n")
    assert load_recording(csv, array_period_s=0.02)[0].period_s == 0.1     # has its own


# -- CSV encodings and binary files -----------------------------------------------------------
def test_csv_with_a_utf8_byte_order_mark_loads(tmp_path, capsys):
    path = tmp_path / "bom.csv"
    rows = "".join(f"{0.02 * k:.2f},{0.01 * k},{0.5 - 0.01 * k}\n" for k in range(40))
    path.write_bytes(b"\xef\xbb\xbf" + f"time,a,b\n{rows}".encode())
    assert main(["data", "check", str(path), "--max-lags", "2"]) == 0
    assert "40 in 1 segment(s), period 20 ms" in capsys.readouterr().out
    assert load_recording(path)[0].joint_names == ("a", "b")


def test_niryo_log_with_a_byte_order_mark_is_still_a_niryo_log(tmp_path):
    path = _niryo(tmp_path, n=30)
    path.write_bytes(b"\xef\xbb\xbf" + path.read_bytes())
    segments = load_recording(path)
    assert segments[0].metadata["format"] == "niryo_log" and len(segments[0]) == 30


@pytest.mark.parametrize("content, fragment", [
    (bytes(range(256)) * 8, "not UTF-8 text"),
    ("time,a\n0,1\n0.02,é\n".encode("latin-1"), "not UTF-8 text"),
    (b"time,a\n0,1\x00\n", "line 2 holds NUL bytes"),
])
def test_undecodable_csv_names_the_file(tmp_path, capsys, content, fragment):
    path = tmp_path / "bad.csv"
    path.write_bytes(content)
    line = _error(capsys, ["data", "check", str(path)])
    assert str(path) in line and fragment in line
    with pytest.raises(DataError, match="bad.csv"):
        load_recording(path)


@pytest.mark.parametrize("content, fragment", [
    (b"\xff\xfe\x00\x81 binary", "is not UTF-8 text"),
    (b"\x00\x01\x02", "is not valid TOML"),
])
def test_undecodable_toml_names_the_file(tmp_path, capsys, content, fragment):
    path = tmp_path / "bad.toml"
    path.write_bytes(content)
    line = _error(capsys, ["demo", "--config", str(path), "--quick"])
    assert "bad.toml" in line and fragment in line


def test_toml_with_a_byte_order_mark_loads(tmp_path):
    from foreco.config import load_toml_config
    from foreco.experiments.demo import DemoConfig

    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbfoutput_dir = \"elsewhere\"\n")
    assert load_toml_config(DemoConfig, path).output_dir == "elsewhere"


# -- NumPy files that are not plain arrays ----------------------------------------------------
def test_pickled_npz_says_python_objects_not_allow_pickle(tmp_path, capsys):
    path = tmp_path / "objects.npz"
    np.savez(path, q=np.array([{"joint": 1.0}, None], dtype=object), period_s=0.02)
    line = _error(capsys, ["data", "check", str(path)])
    assert str(path) in line and "Python objects" in line and "not numeric arrays" in line
    assert "allow_pickle" not in line
    npy = tmp_path / "objects.npy"
    np.save(npy, np.array([{"joint": 1.0}], dtype=object))
    line = _error(capsys, ["data", "check", str(npy), "--period-ms", "20"])
    assert str(npy) in line and "Python objects" in line and "allow_pickle" not in line


@pytest.mark.parametrize("name, content, fragment", [
    ("junk.npy", b"just text", "not a NumPy .npy file"),
    ("junk.npz", b"just text", "not a NumPy .npz archive"),
    ("empty.npz", b"", "the file is empty"),
    ("cut.npz", None, "a damaged NumPy .npz file"),
])
def test_damaged_numpy_files_name_the_file(tmp_path, capsys, name, content, fragment):
    path = tmp_path / name
    if content is None:
        np.savez(tmp_path / "whole.npz", q=np.zeros((50, 3)), period_s=0.02)
        content = (tmp_path / "whole.npz").read_bytes()[:200]
    path.write_bytes(content)
    line = _error(capsys, ["data", "check", str(path), "--period-ms", "20"])
    assert str(path) in line and fragment in line and "pickle" not in line


# -- a bad value deep in a Niryo log: its own row -----------------------------------------------
def _niryo(tmp_path: Path, n: int = 80, bad_row: int | None = None, column: str = "gripper_state",
           value: str = "half", words: bool = True) -> Path:
    names = NIRYO_HEADER.split(",")
    lines = [NIRYO_HEADER]
    for i in range(n):
        cells = {"timestamp": str(1_700_000_000_000_000_000 + i * 150_000_000), "event": "jog",
                 "hw_timestamp": "0", "cmd_speed(s)": "0.15",
                 **{f"joint_{j}": f"{0.01 * i * j:.6f}" for j in range(1, 7)},
                 "gripper_state": ("closed" if 20 <= i < 40 else "open") if words else
                 ("1" if 20 <= i < 40 else "0")}
        if bad_row is not None and i == bad_row - 1:        # bad_row: 1-based data row
            cells[column] = value
        lines.append(",".join(cells[c] for c in names))
    path = tmp_path / "niryo.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("column, value, words", [
    ("gripper_state", "half", True),          # a word column: not one of the words
    ("gripper_state", "half", False),         # a 0/1 column: not a number
    ("gripper_state", "2", True),             # a number among words
    ("gripper_state", "open", False),         # a word among numbers
    ("joint_3", "x", True),
    ("timestamp", "soon", True),
])
def test_a_bad_value_at_row_51_of_a_niryo_log_is_blamed_on_row_51(tmp_path, capsys, column,
                                                                   value, words):
    path = _niryo(tmp_path, bad_row=51, column=column, value=value, words=words)
    want = f"{path}: row 51 (line 52), column '{column}': '{value}'"
    with pytest.raises(DataError) as info:
        load_niryo_log(path)
    assert str(info.value).startswith(want), str(info.value)
    line = _error(capsys, ["data", "check", str(path)])
    assert line.startswith(f"foreco: error: {want}"), line


def test_a_clean_niryo_log_with_gripper_words_loads(tmp_path):
    segments = load_niryo_log(_niryo(tmp_path))
    gripper = np.concatenate([s.gripper for s in segments])
    assert gripper[19] == 0.0 and gripper[20] == 1.0 and gripper[40] == 0.0
