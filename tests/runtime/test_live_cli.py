"""``foreco live --duration 3`` from the command line: report files and counts that add up."""

from __future__ import annotations

import json

import pytest

from foreco.cli import main
from tests.runtime.live_helpers import model_file  # noqa: F401


@pytest.mark.parametrize("transport", ["udp", "zenoh"])
def test_foreco_live_cli_short_run(tmp_path, model_file, capsys, transport):
    out = tmp_path / "live"
    code = main(["live", "--duration", "3", "--scenarios", "bursts5", "--model-file",
                 str(model_file), "--source", "synthetic:inexperienced:900:1", "--start", "600",
                 "--output-dir", str(out), "--transport", transport])
    assert code == 0
    data = json.loads((out / "live.json").read_text())
    assert transport in (out / "live.md").read_text().lower()
    assert data["seed"] == 0 and data["foreco_version"] and data["config"]["transport"] == transport
    assert [r["variant"] for r in data["runs"]] == ["hold", "foreco"]
    for run in data["runs"]:
        counts = run["counts"]
        assert counts["ticks"] == sum(counts[k] for k in ("on_time", "forecast", "hold",
                                                          "stopped", "rejoin"))
        assert run["rmse_robot_mm"] is not None and run["rmse_commands_mm"] is not None
        assert (out / f"joint_states-bursts5-{run['variant']}.npz").is_file()
        added = run["agent_added_latency"]  # one value per tick the robot received
        assert added["n"] == run["agent"]["robot_sent"] and added["p50_us"] > 0
        assert run["transport"] == run["agent"]["transport"] == transport
    hold, foreco = data["runs"]
    assert hold["counts"]["forecast"] == 0 and foreco["counts"]["forecast"] > 0
    assert "report" in capsys.readouterr().out
