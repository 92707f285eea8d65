"""Package-level promises: a light import, a public API, a working CLI entry point."""

from __future__ import annotations

import subprocess
import sys

import pytest

HEAVY = ("matplotlib", "torch", "statsmodels", "pandas", "pyarrow", "dask", "zenoh", "numba",
         "tqdm", "rospy", "rosbags")


def test_import_foreco_loads_no_heavy_dependency():
    code = ("import sys, foreco, foreco.data, foreco.forecast, foreco.recovery, foreco.channel, "
            "foreco.robot, foreco.runtime.agent, foreco.runtime.transport, foreco.runtime.live; "
            "print(','.join(m for m in %r if m in sys.modules))" % (HEAVY,))
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            check=True).stdout.strip()
    assert loaded == ""


def test_public_api_names():
    from foreco.channel import burst_losses  # noqa: F401
    from foreco.data import Trajectory, load_csv, load_niryo_log, synthetic_operator  # noqa: F401
    from foreco.forecast import VAR, Hold, MovingAverage  # noqa: F401
    from foreco.recovery import simulate  # noqa: F401
    from foreco.robot import load_robot

    assert load_robot("niryo_one").forward_kinematics([[0.0] * 6]).shape == (1, 3)


def test_cli_version_and_readable_error(tmp_path):
    from foreco.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    missing = tmp_path / "nope.npz"
    assert main(["data", "check", str(missing)]) == 2


def test_readme_library_example_runs():
    from pathlib import Path

    readme = (Path(__file__).parents[1] / "README.md").read_text()
    code = readme.split("```python", 1)[1].split("```", 1)[0]
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)
    assert namespace["xyz"].shape == (5_000, 3)


def test_cli_generate_check_and_train(tmp_path, capsys):
    from foreco.cli import main
    from foreco.forecast import VAR, load_forecaster

    data = tmp_path / "op.npz"
    assert main(["data", "generate", "--profile", "inexperienced", "--n-commands", "3000",
                 "-o", str(data)]) == 0
    assert main(["data", "check", str(data), "--max-lags", "5"]) == 0
    report = capsys.readouterr().out
    assert "3000 in 1 segment" in report and "VAR lag order" in report
    model_path = tmp_path / "m.npz"
    assert main(["train", str(data), "--model", "var", "--lags", "4", "-o", str(model_path)]) == 0
    model = load_forecaster(model_path)
    assert isinstance(model, VAR) and model.coef_.shape == (4, 6, 6)
    assert main(["train", str(data), "--model", "nope", "-o", str(model_path)]) == 2
    assert "unknown forecaster 'nope'" in capsys.readouterr().err
