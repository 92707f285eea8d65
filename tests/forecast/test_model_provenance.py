"""Model files carry the training data's hash and the limits the data were checked against;
the loader refuses a damaged record and the agent warns when it bounds commands otherwise."""

from __future__ import annotations

import json

import numpy as np
import pytest

from foreco.cli import main
from foreco.data import Trajectory
from foreco.errors import DataError
from foreco.forecast import VAR, load_forecaster
from foreco.trajectory import commands_sha256

from ..conftest import smooth_stream


def _rewrite_header(path, **changes):
    with np.load(path, allow_pickle=False) as archive:
        arrays = {k: archive[k] for k in archive.files}
    header = json.loads(bytes(arrays["header"]).decode())
    header.update(changes)
    arrays["header"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    np.savez(path, **arrays)


def test_the_data_hash_and_limits_round_trip(tmp_path):
    q = smooth_stream(500)
    model = VAR(lags=2).fit(Trajectory(q, 0.02))
    assert model.data_sha256_ == commands_sha256([q], 0.02)
    assert model.data_sha256_ != VAR(lags=2).fit(Trajectory(q[:-1], 0.02)).data_sha256_
    model.limits_ = {"robot": "x", "lower": [-1.0] * 6, "upper": [1.0] * 6}
    loaded = load_forecaster(model.save(tmp_path / "m.npz"))
    assert loaded.data_sha256_ == model.data_sha256_ and loaded.limits_ == model.limits_


@pytest.mark.parametrize("field, value, match", [
    ("data_sha256", "not hex!", "'data_sha256' must be hex"),
    ("limits", {"lower": [0.0] * 6, "upper": [1.0] * 5}, "'limits' must be a table"),
    ("limits", {"lower": [1.0] * 6, "upper": [0.0] * 6}, "'limits' must be a table"),
])
def test_a_damaged_record_is_refused_naming_the_file(tmp_path, field, value, match):
    path = VAR(lags=2).fit(smooth_stream(300)).save(tmp_path / "m.npz")
    _rewrite_header(path, **{field: value})
    with pytest.raises(DataError, match=f"m.npz.*{match}"):
        load_forecaster(path)


def test_train_with_a_robot_stores_its_limits_and_the_agent_checks_them(tmp_path, capsys):
    from foreco.data import save_trajectory
    from foreco.robot import load_robot
    from foreco.runtime.agent_config import AgentConfig, prepare_agent

    niryo = load_robot("niryo_one")
    q = 0.2 * smooth_stream(1500) / np.abs(smooth_stream(1500)).max()
    data = save_trajectory(Trajectory(q, 0.02), tmp_path / "d.npz")
    out = tmp_path / "m.npz"
    assert main(["train", str(data), "--robot", "niryo_one", "--no-calibrate",
                 "-o", str(out)]) == 0
    assert "data hash " in capsys.readouterr().out
    model = load_forecaster(out)
    assert model.limits_["lower"] == pytest.approx(list(niryo.lower))
    same = prepare_agent(AgentConfig(model_file=str(out), joint_count=6))
    assert not [n for n in same.warnings if "trained on data checked against" in n]
    wide = prepare_agent(AgentConfig(model_file=str(out), joint_count=6,
                                     limits={"lower": [-9.0] * 6, "upper": [9.0] * 6,
                                             "velocity": [2.0] * 6,
                                             "acceleration": [5.0] * 6}))
    assert [n for n in wide.warnings if "trained on data checked against" in n
            and "outside those" in n]
