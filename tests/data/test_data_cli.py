"""``foreco data check`` on recordings and ``foreco data import-lerobot``."""

from __future__ import annotations

import numpy as np
import pytest

from foreco.cli import main
from foreco.data import load_lerobot, load_recording

from .lerobot_folder import write_lerobot
from .test_lerobot import REAL, needs_real
from .test_stamps import stick_log


def test_check_a_lerobot_folder(tmp_path, capsys):
    folder = write_lerobot(tmp_path / "ds")
    assert main(["data", "check", str(folder), "--max-lags", "3"]) == 0
    out = capsys.readouterr().out
    for fragment in ("155 in 4 segment(s), period 66.7 ms", "motion 10.3 s", "span 10.3 s",
                     "shortest 25, longest 60 commands", "operator envelope", "joint_3.pos",
                     "joint limits     not checked", "VAR sample       pooled lagged rows of 4 of 4"):
        assert fragment in out
    assert "limits: robot" not in out             # not Niryo joints: no robot by default


def test_check_a_niryo_log_against_the_niryo_one(tmp_path, capsys):
    path, stamps, _ = stick_log(tmp_path)
    assert main(["data", "check", str(path), "--max-lags", "2", "--acceleration", "0.5"]) == 0
    out = capsys.readouterr().out
    assert "limits: robot 'niryo_one' (URDF positions and velocities, acceleration 0.5 rad/s^2)" \
        in out
    assert "in 2 segment(s), period 150 ms" in out
    span = float(out.split("span ")[1].split(" s")[0])
    assert span == pytest.approx(stamps[-1] + 0.15, abs=0.2)          # the log's real span
    assert "above the acceleration limit 0.5 rad/s^2" in out
    # resampled, and with the pause filled by the held pose: one segment at 50 ms
    assert main(["data", "check", str(path), "--max-lags", "2", "--period-ms", "50",
                 "--pauses", "hold"]) == 0
    out = capsys.readouterr().out
    assert "in 1 segment(s), period 50 ms" in out


def test_import_lerobot_writes_every_episode(tmp_path, capsys):
    folder = write_lerobot(tmp_path / "ds", lengths=(40, 1, 25))
    out_path = tmp_path / "out" / "rec.parquet"
    assert main(["data", "import-lerobot", str(folder), "-o", str(out_path)]) == 0
    printed = capsys.readouterr().out
    assert "read 3 episode(s)" in printed and "in deg (range: max |joint value|" in printed
    assert "gripper gripper.pos" in printed
    assert "wrote 3 segments, 66 commands at 66.67 ms, 4.4 s of motion; units deg inferred" \
        in printed and f"to {out_path}" in printed
    back, source = load_recording(out_path), load_lerobot(folder)
    assert [len(s) for s in back] == [40, 1, 25]
    for got, want in zip(back, source):
        np.testing.assert_allclose(got.q, want.q, rtol=0, atol=1e-12)
        np.testing.assert_allclose(got.gripper, want.gripper, rtol=0, atol=1e-12)
    csv_path = tmp_path / "rec.csv"
    assert main(["data", "import-lerobot", str(folder), "--joints", "joint_2.pos,joint_1.pos",
                 "--units", "rad", "--gripper", "none", "--period-ms", "20",
                 "-o", str(csv_path)]) == 0
    picked = load_recording(csv_path)
    assert picked[0].joint_names == ("joint_2.pos", "joint_1.pos") and picked[0].gripper is None
    assert picked[0].period_s == pytest.approx(0.02) and len(picked) == 3


def test_import_lerobot_errors_are_readable(tmp_path, capsys):
    assert main(["data", "import-lerobot", str(tmp_path / "nope"), "-o",
                 str(tmp_path / "o.parquet")]) == 2
    assert "nope: no such file or folder" in capsys.readouterr().err
    folder = write_lerobot(tmp_path / "ds", info_changes={"fps": 30})
    assert main(["data", "import-lerobot", str(folder), "-o", str(tmp_path / "o.parquet")]) == 2
    assert "frame_index / fps gives" in capsys.readouterr().err
    assert not (tmp_path / "o.parquet").exists()


@needs_real
def test_check_the_piper_recording_on_the_piper(capsys):
    assert main(["data", "check", str(REAL), "--robot", "piper", "--max-lags", "5"]) == 0
    out = capsys.readouterr().out
    assert "limits: robot 'piper' (mapped by its joint map" in out
    assert "13331 in 55 segment(s), period 66.7 ms" in out
    assert "motion 888.7 s" in out and "joint1" in out
