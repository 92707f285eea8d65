"""`foreco channel`: the printed summary, the JSON and the figure."""

from __future__ import annotations

import json

import numpy as np
import pytest

from foreco.cli import main
from foreco.experiments.channel_report import ChannelScenario, analyse_channel


def test_channel_command_prints_and_saves(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    out = tmp_path / "ch"
    assert main(["channel", "--stations", "25", "--p-if", "0.3", "--t-if-ms", "10",
                 "--n-commands", "5000", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    for needle in ("a_j", "E_j (ms)", "loss", "on time (delay <= 20 ms)", "p99"):
        assert needle in text
    payload = json.loads((out / "channel.json").read_text())
    assert len(payload["a"]) == 8 and abs(sum(payload["a"]) - 1) < 1e-9
    assert payload["scenario"]["n_stations"] == 25 and payload["config_hash"]
    assert 0 < payload["on_time_fraction"] < 1
    assert (out / "channel.png").stat().st_size > 10_000


def test_analysis_is_seeded_and_consistent():
    scenario = ChannelScenario(n_stations=5, p_if=0.2, t_if_s=0.001, n_commands=20_000, seed=3)
    a, b = analyse_channel(scenario), analyse_channel(scenario)
    np.testing.assert_array_equal(a["delays_s"], b["delays_s"])
    # losses come from the retry limit (the buffer is not the bottleneck at this load)
    assert_loss_matches_the_model(a, scenario.n_commands)
    assert a["on_time_fraction"] == pytest.approx(np.mean(a["delays_s"] <= 0.02))


def assert_loss_matches_the_model(analysis: dict, n: int, z: float = 4.0) -> None:
    """The simulated loss share is the model's ``p`` to within ``z`` binomial standard errors
    (n independent Bernoulli(p) commands): a relative bound, not a fixed 0.01 that a loss of
    7e-4 could never fail."""
    p, lost = analysis["model"].loss_probability, analysis["lost_fraction"]
    assert 0 < p < 1
    se = np.sqrt(p * (1 - p) / n)
    assert abs(lost - p) <= z * se, (lost, p, se)


def test_lost_fraction_is_the_model_loss_within_binomial_error():
    """At a load where the retry limit loses ~2.5 % of the commands, 4 standard errors over
    50,000 commands are ~11 % of p: a loss off by a fifth, or none at all, fails."""
    scenario = ChannelScenario(n_stations=25, p_if=0.3, t_if_s=0.01, n_commands=50_000, seed=3)
    a = analyse_channel(scenario)
    assert a["model"].loss_probability > 0.02
    assert_loss_matches_the_model(a, scenario.n_commands)
    np.testing.assert_allclose(a["lost_fraction"], np.mean(np.isinf(a["delays_s"])))


def test_bad_channel_arguments_are_readable(capsys):
    assert main(["channel", "--stations", "0", "--no-figure"]) == 2
    assert "n_stations" in capsys.readouterr().err


def test_channel_trace_summary(tmp_path, capsys):
    trace = tmp_path / "t.csv"
    trace.write_text("send_time,recv_time\n0,1\n20,30\n40,\n60,60.5\n")
    assert main(["channel", "--trace", str(trace), "--trace-unit", "ms"]) == 0
    text = capsys.readouterr().out
    assert "4 packets every 20 ms" in text and "25.0000%" in text and "75.0000%" in text
