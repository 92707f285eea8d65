"""Bad output paths fail before any work with one line and exit code 2 (issue 14, item 1)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from foreco.cli import main
from foreco.errors import ConfigError, DataError
from foreco.fileio import check_output_file, check_output_folder
from foreco.forecast import VAR


@pytest.fixture
def blocker(tmp_path):
    path = tmp_path / "a-file"
    path.write_text("x")
    return path


def test_output_file_checks(tmp_path, blocker):
    with pytest.raises(ConfigError, match="is a folder"):
        check_output_file(tmp_path, "--output")
    with pytest.raises(ConfigError, match="is a file, not a folder"):
        check_output_file(blocker / "model.npz", "--output")
    with pytest.raises(ConfigError, match="is the input file"):
        check_output_file(blocker, "--output", inputs=(str(blocker),))
    assert check_output_file(tmp_path / "new" / "deeper" / "m.npz") == \
        tmp_path / "new" / "deeper" / "m.npz"
    with pytest.raises(ConfigError, match="is a file, not a folder"):
        check_output_folder(blocker, "--output-dir")


def test_read_only_folder_is_refused(tmp_path, monkeypatch):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o500)
    if os.geteuid() == 0:     # root may write anywhere (CI runs as root): the kernel's answer
        import foreco.fileio  # for a read-only mount, which refuses root too
        real = os.access
        monkeypatch.setattr(foreco.fileio.os, "access",
                            lambda p, mode: False if Path(p) == folder else real(p, mode))
    try:
        with pytest.raises(ConfigError, match="not writable"):
            check_output_file(folder / "m.npz")
    finally:
        folder.chmod(0o700)


@pytest.mark.parametrize("argv", [
    ["train", "{model}", "-o", "{model}"],                                   # input = output
    ["train", "synthetic:experienced:2000", "-o", "{tmp}"],                  # a folder
    ["train", "synthetic:experienced:2000", "-o", "{blocker}/m.npz"],        # under a file
    ["train", "synthetic:experienced:2000", "--alpha", "1.5", "-o", "{tmp}/m.npz"],
    ["data", "generate", "-o", "{blocker}/t.npz"],
    ["sweep", "--quick", "--output-dir", "{blocker}"],
    ["channel", "--output-dir", "{blocker}/x"],
    ["robot", "--duration", "1", "-o", "{blocker}/r.npz"],
    ["agent", "--duration", "1", "--log-file", "{tmp}"],
    ["live", "--duration", "1", "--output-dir", "{blocker}"],
])
def test_cli_fails_before_work(tmp_path, blocker, capsys, argv):
    model = tmp_path / "model.npz"
    VAR(lags=2).fit(np.cumsum(np.ones((50, 6)) * 0.01, axis=0)).save(model)
    before = model.read_bytes()
    args = [a.format(tmp=tmp_path, blocker=blocker, model=model) for a in argv]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("foreco: error: ")
    assert model.read_bytes() == before          # nothing was overwritten


def test_overflowing_training_data_is_refused():
    y = np.cumsum(np.random.default_rng(0).normal(size=(500, 3)), axis=0)
    y[100, 1] = 1e308
    with pytest.raises(DataError, match="row 100 joint 1"):
        VAR(lags=3).fit(y)


def test_agent_warns_when_exposed_without_a_key(tmp_path):
    from foreco.runtime.agent_config import AgentConfig, prepare_agent
    import secrets

    exposed = prepare_agent(AgentConfig(joint_count=6, listen="0.0.0.0:9001"))
    assert any("without a key" in n for n in exposed.warnings)
    local = prepare_agent(AgentConfig(joint_count=6, listen="127.0.0.1:9001"))
    assert not any("without a key" in n for n in local.warnings)
    key = tmp_path / "k.key"
    key.write_text(secrets.token_hex(32))
    keyed = prepare_agent(AgentConfig(joint_count=6, listen="0.0.0.0:9001", key_file=str(key)))
    assert not any("without a key" in n for n in keyed.warnings)


def test_help_shows_defaults(capsys):
    with pytest.raises(SystemExit):
        main(["data", "generate", "--help"])
    out = capsys.readouterr().out
    assert "(default: 187109)" in out and "(default: 0.02)" in out
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    assert "(default: 20)" in capsys.readouterr().out


def test_config_files_refuse_booleans_for_numbers_and_bad_files(tmp_path, capsys):
    from foreco.config import load_toml_config
    from foreco.experiments.controlled import ControlledConfig

    bad = tmp_path / "c.toml"
    bad.write_text("runs = true\n")
    with pytest.raises(ConfigError, match="'runs' must be a number, got True"):
        load_toml_config(ControlledConfig, bad)
    bad.write_text("runs = nan\n")
    with pytest.raises(ConfigError, match="'runs' must be a finite number"):
        load_toml_config(ControlledConfig, bad)
    binary = tmp_path / "b.toml"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ConfigError, match="not UTF-8"):
        load_toml_config(ControlledConfig, binary)
    with pytest.raises(ConfigError, match="is a folder"):
        load_toml_config(ControlledConfig, tmp_path)
    assert main(["demo", "--config", str(tmp_path)]) == 2
    assert "is a folder" in capsys.readouterr().err


def test_train_refuses_implausible_periods_and_data_outside_the_limits(tmp_path, capsys):
    from foreco.data import Trajectory, save_trajectory

    q = np.cumsum(np.full((400, 6), 0.001), axis=0)
    slow = save_trajectory(Trajectory(q, 20.0), tmp_path / "ms.npz")   # 20 "s": ms read as s
    assert main(["train", str(slow), "-o", str(tmp_path / "m.npz")]) == 2
    assert "if the timestamps are in milliseconds, the period is 0.02 s" in capsys.readouterr().err
    far = save_trajectory(Trajectory(q + 100.0, 0.02), tmp_path / "far.npz")
    assert main(["train", str(far), "--robot", "niryo_one", "-o", str(tmp_path / "m.npz")]) == 2
    err = capsys.readouterr().err
    assert "outside the robot's limits" in err and "--accept-outside-limits" in err
    assert main(["train", str(far), "--robot", "niryo_one", "--accept-outside-limits",
                 "--no-calibrate", "-o", str(tmp_path / "m.npz")]) == 0


@pytest.mark.parametrize("argv, match", [
    (["channel", "--deadline-ms", "-5", "--no-figure"], "deadline_s"),
    (["channel", "--t-if-ms", "inf", "--no-figure"], "t_if_s"),
    (["agent", "--duration", "-5"], "--duration"),
])
def test_negative_and_infinite_settings_are_refused(argv, match, capsys):
    assert main(argv) == 2
    assert match in capsys.readouterr().err


@pytest.mark.parametrize("flag", ["--workers", "--dask-workers"])
@pytest.mark.parametrize("value", ["0", "-2"])
def test_sweep_worker_counts_are_checked_before_work(tmp_path, capsys, flag, value):
    assert main(["sweep", "--quick", flag, value, "--output-dir", str(tmp_path / "s")]) == 2
    assert f"'{flag}' must be >= 1, got {value}" in capsys.readouterr().err
    assert not (tmp_path / "s").exists()


def test_quick_composes_with_a_config_file(tmp_path):
    """--quick with --config: the preset first, then the file's values on top."""
    from foreco.config import load_toml_config
    from foreco.experiments import sweep
    from foreco.experiments.demo import DemoConfig, quick_config

    demo_file = tmp_path / "demo.toml"
    demo_file.write_text("[controlled]\nruns = 2\n")
    preset = quick_config(DemoConfig())
    config = load_toml_config(DemoConfig, demo_file, base=preset)
    assert config.controlled.runs == 2                      # the file wins
    assert config.accuracy == preset.accuracy and config.data == preset.data   # the rest: quick
    assert config.controlled.burst_lengths == preset.controlled.burst_lengths
    sweep_file = tmp_path / "sweep.toml"
    sweep_file.write_text("repetitions = 7\n")
    spec = load_toml_config(sweep.SweepSpec, sweep_file, base=sweep.quick_spec())
    assert spec.repetitions == 7 and spec.n_commands == sweep.quick_spec().n_commands
    sweep_file.write_text("repetitions = true\n")
    with pytest.raises(ConfigError, match="'repetitions' must be a number"):
        load_toml_config(sweep.SweepSpec, sweep_file, base=sweep.quick_spec())
