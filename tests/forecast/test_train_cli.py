"""``foreco train`` on a recording of several segments: all of them, said out loud."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from foreco.cli import main
from foreco.data.recording import load_recording, split_segments
from foreco.forecast import VAR, load_forecaster

NIRYO_HEADER = ("timestamp,event,hw_timestamp,cmd_speed(s),joint_1,joint_2,joint_3,joint_4,"
                "joint_5,joint_6,gripper_state")


def niryo_log(folder: Path, lengths=(60, 45, 4, 80, 70, 3), period_s=0.15) -> Path:
    """A joystick log: runs of commands every ``period_s``, a 3 s pause of the stick between."""
    rng = np.random.default_rng(1)
    lines, t_ns = [NIRYO_HEADER], 1_700_000_000_000_000_000
    q = np.zeros(6)
    for k, n in enumerate(lengths):
        if k:
            t_ns += 3_000_000_000
        for _ in range(n):
            q = q + rng.choice([-0.07, 0.0, 0.07], size=6) * np.array([1, 1, 1, 0.5, 0.2, 0])
            joints = ",".join(f"{v:.6f}" for v in q)
            lines.append(f"{t_ns},jog,{t_ns + 5000},0.15,{joints},0")
            t_ns += int(round(period_s * 1e9 + rng.uniform(-1e6, 1e6)))
    path = folder / "niryo.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_train_uses_every_segment_of_a_niryo_log(tmp_path, capsys):
    log = niryo_log(tmp_path)
    out = tmp_path / "m.npz"
    assert main(["train", str(log), "--lags", "3", "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    # before: "trained VAR on 80 commands" (the longest segment only)
    # the log's period is the median interval between stamps, 150 ms give or take jitter
    assert re.search(r"data: 6 segments, 262 commands at 150(\.\d)? ms", printed)
    assert re.search(r"on 4 segments, 255 commands \(243 rows\) at 150(\.\d)? ms; 2 segments "
                     r"\(7 commands\) shorter than 5 left out \(segment 2, 5\)", printed)
    model = load_forecaster(out)
    assert model.fit_summary_.segments_used == 4 and model.fit_summary_.commands_used == 255
    assert model.period_s_ == pytest.approx(0.15, rel=1e-2)
    assert model.joint_names_ == tuple(f"joint_{k}" for k in range(1, 7))
    expected = VAR(lags=3).fit(load_recording(log))
    np.testing.assert_array_equal(model.coef_, expected.coef_)


def test_train_alpha_splits_by_segment(tmp_path, capsys):
    log = niryo_log(tmp_path)
    out = tmp_path / "m.npz"
    assert main(["train", str(log), "--lags", "3", "--alpha", "0.5", "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    train, test = split_segments(load_recording(log), 0.5)
    assert len(train) == 3 and len(test) == 3  # 60 + 45 + 4 = 109 of 262 commands train
    assert "alpha 0.5: training on 3 segments, 109 commands" in printed
    assert re.search(r"153 commands at 150(\.\d)? ms.* held out", printed)
    model = load_forecaster(out)
    np.testing.assert_array_equal(model.coef_, VAR(lags=3).fit(train).coef_)
    assert main(["train", str(log), "--alpha", "1.5", "-o", str(out)]) == 2
    assert "'--alpha' must be in (0, 1]" in capsys.readouterr().err


def test_train_resamples_and_fills_pauses_on_request(tmp_path, capsys):
    log = niryo_log(tmp_path)
    out = tmp_path / "m.npz"
    assert main(["train", str(log), "--lags", "3", "--period-ms", "50", "-o", str(out)]) == 0
    assert load_forecaster(out).period_s_ == pytest.approx(0.05, rel=1e-12)
    assert "at 50 ms" in capsys.readouterr().out
    assert main(["train", str(log), "--lags", "3", "--pauses", "hold", "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "data: 1 segment" in printed and "on 1 segment," in printed
    assert load_forecaster(out).fit_summary_.n_segments == 1


def test_train_on_synthetic_data_records_its_period(tmp_path, capsys):
    out = tmp_path / "m.npz"
    assert main(["train", "synthetic:experienced:2000:3", "--lags", "5", "-o", str(out)]) == 0
    assert "on 1 segment, 2,000 commands (1,995 rows) at 20 ms" in capsys.readouterr().out
    assert load_forecaster(out).period_s_ == pytest.approx(0.02)


def test_train_says_why_when_no_segment_is_long_enough(tmp_path, capsys):
    log = niryo_log(tmp_path, lengths=(4, 3))
    assert main(["train", str(log), "--lags", "5", "-o", str(tmp_path / "m.npz")]) == 2
    err = capsys.readouterr().err
    assert "none of the 2 segments is long enough" in err and "at least 7 commands" in err
