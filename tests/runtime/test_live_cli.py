"""``foreco live --duration 3`` from the command line: report files and counts that add up."""

from __future__ import annotations

import json

from foreco.cli import main
from tests.runtime.live_helpers import model_file  # noqa: F401


def test_foreco_live_cli_short_run(tmp_path, model_file, capsys):
    out = tmp_path / "live"
    code = main(["live", "--duration", "3", "--scenarios", "bursts5", "--model-file",
                 str(model_file), "--source", "synthetic:inexperienced:900:1", "--start", "600",
                 "--output-dir", str(out)])
    assert code == 0
    data = json.loads((out / "live.json").read_text())
    assert (out / "live.md").is_file()
    assert data["seed"] == 0 and data["foreco_version"]
    assert [r["variant"] for r in data["runs"]] == ["hold", "foreco"]
    for run in data["runs"]:
        counts = run["counts"]
        assert counts["ticks"] == sum(counts[k] for k in ("on_time", "forecast", "hold",
                                                          "stopped", "rejoin"))
        assert run["rmse_robot_mm"] is not None and run["rmse_commands_mm"] is not None
        assert (out / f"joint_states-bursts5-{run['variant']}.npz").is_file()
    hold, foreco = data["runs"]
    assert hold["counts"]["forecast"] == 0 and foreco["counts"]["forecast"] > 0
    assert "report" in capsys.readouterr().out
