"""``foreco channel``: an offered load above capacity names the CLI flag, and the flag works."""

from __future__ import annotations

import json

from foreco.cli import main

OVERLOADED = ["channel", "--stations", "25", "--load", "3", "--p-if", "0.9", "--t-if-ms", "50",
              "--n-commands", "2000", "--no-figure"]


def test_overload_is_one_line_naming_the_flag(tmp_path, capsys):
    assert main([*OVERLOADED, "-o", str(tmp_path / "out")]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("foreco: error: ")
    assert "--allow-overload" in lines[0]
    assert "allow_overload=True" not in lines[0]      # the Python keyword is not the CLI's
    assert "exceeds capacity" in lines[0]
    assert not (tmp_path / "out" / "channel.json").exists()


def test_with_the_flag_it_runs_the_saturated_solution(tmp_path, capsys):
    out = tmp_path / "out"
    assert main([*OVERLOADED, "--allow-overload", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "lost" in text and "results:" in text
    payload = json.loads((out / "channel.json").read_text())
    assert payload["scenario"]["allow_overload"] is True
    assert 0.0 < payload["lost_fraction"] <= 1.0


def test_a_feasible_load_is_unchanged_by_the_flag(tmp_path):
    base = ["channel", "--stations", "5", "--p-if", "0.1", "--t-if-ms", "1", "--n-commands",
            "2000", "--no-figure"]
    assert main([*base, "-o", str(tmp_path / "a")]) == 0
    assert main([*base, "--allow-overload", "-o", str(tmp_path / "b")]) == 0
    a = json.loads((tmp_path / "a" / "channel.json").read_text())
    b = json.loads((tmp_path / "b" / "channel.json").read_text())
    assert a["lost_fraction"] == b["lost_fraction"] and a["a"] == b["a"]
