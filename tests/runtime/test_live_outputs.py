"""``foreco live`` checks everything ``foreco agent`` checks before the first run, and each run
writes into a folder of its own (issue 14, item 3)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from foreco.cli import main
from foreco.data import synthetic_operator
from foreco.fileio import new_run_dir
from foreco.forecast.var import VAR
from tests.runtime.live_helpers import model_file  # noqa: F401

SOURCE = ["--source", "synthetic:inexperienced:900:1", "--start", "600"]


def _live(out, *extra):
    return main(["live", "--duration", "1", "--scenarios", "perfect", *SOURCE,
                 "--output-dir", str(out), "--no-figure", *extra])


def _refused(out, capsys, *extra) -> str:
    assert _live(out, *extra) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("foreco: error: "), err
    assert "..." not in captured.out  # no run started
    assert not out.exists() or not list(out.glob("live-*"))  # no run folder left
    return err[0]


def test_a_truncated_model_file_is_refused_before_any_run(tmp_path, model_file, capsys):
    bad = tmp_path / "trunc.npz"
    bad.write_bytes(model_file.read_bytes()[:100])
    err = _refused(tmp_path / "out", capsys, "--model-file", str(bad))
    assert str(bad) in err and "cannot be loaded" in err


def test_a_model_for_another_joint_count_is_refused_before_any_run(tmp_path, capsys):
    q = synthetic_operator("experienced", n_commands=600, seed=0).q[:, :3]
    path = VAR(lags=3).fit(q).save(tmp_path / "var3joints.npz")
    err = _refused(tmp_path / "out", capsys, "--model-file", str(path))
    assert "forecasts 3 joints" in err and "is 6" in err


def test_a_missing_model_file_is_refused_before_any_run(tmp_path, capsys):
    err = _refused(tmp_path / "out", capsys, "--model-file", str(tmp_path / "none.npz"))
    assert "does not exist" in err


def test_a_source_outside_the_agents_bounds_is_refused_before_any_run(tmp_path, model_file,
                                                                      capsys):
    narrow = json.dumps({"limits": {"lower": [-0.01] * 6, "upper": [0.01] * 6,
                                    "velocity": [10.0] * 6, "acceleration": [100.0] * 6}})
    err = _refused(tmp_path / "out", capsys, "--model-file", str(model_file),
                   "--policy", narrow)
    assert "'live.source'" in err and "outside the foreco agent's bounds" in err


def test_two_runs_write_two_folders(tmp_path, model_file, capsys):
    out = tmp_path / "results"
    folders = []
    for _ in range(2):
        assert _live(out, "--model-file", str(model_file)) == 0
        printed = capsys.readouterr().out
        (line,) = [s for s in printed.splitlines() if s.startswith("live: results in ")]
        folders.append(line.split("live: results in ", 1)[1])
    assert len(set(folders)) == 2
    assert sorted(str(p) for p in out.glob("live-*")) == sorted(folders)
    for folder in map(type(out), folders):
        assert folder.name.startswith("live-")
        assert {p.name for p in folder.iterdir()} == {
            "live.json", "live.md", "joint_states-perfect-hold.npz",
            "joint_states-perfect-foreco.npz"}
        assert json.loads((folder / "live.json").read_text())["config"]["output_dir"] == str(out)


def test_new_run_dir_never_reuses_a_folder(tmp_path, monkeypatch):
    import datetime as dt

    class Frozen(dt.datetime):
        @classmethod
        def now(cls, tz=None):
            return cls(2026, 1, 2, 3, 4, 5)

    monkeypatch.setattr(dt, "datetime", Frozen)
    made = [new_run_dir(tmp_path / "r", "live-") for _ in range(3)]
    assert [p.name for p in made] == ["live-20260102-030405", "live-20260102-030405-1",
                                      "live-20260102-030405-2"]
    assert all(p.is_dir() for p in made)


def test_live_config_output_dir_is_the_parent_folder():
    from foreco.runtime.live import LiveConfig

    assert LiveConfig().output_dir == "results"
    np.testing.assert_equal(LiveConfig(output_dir="x").output_dir, "x")
