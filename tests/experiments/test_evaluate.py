"""``foreco evaluate``: scoring rule, and the whole command on small real-like recordings."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from foreco.errors import ConfigError
from foreco.experiments.evaluate import EvaluateConfig, score_variants, variant_labels


def _ctl(k: int, policy: str, rmse: float, violations: int = 0) -> dict:
    return {"burst_len": k, "policy": policy, "rmse_mm_mean": rmse, "violations": violations}


def _wifi(level: str, policy: str, rmse: float) -> dict:
    return {"level": level, "policy": policy, "rmse_mm": rmse, "repetition": 0}


def test_a_variant_worse_than_hold_in_one_scenario_is_not_recommended():
    controlled = [_ctl(5, "hold", 1.0), _ctl(5, "var", 0.1), _ctl(5, "ma", 0.8),
                  _ctl(25, "hold", 2.0), _ctl(25, "var", 2.5), _ctl(25, "ma", 1.9)]
    wifi = [_wifi("w", "hold", 1.0), _wifi("w", "var", 0.2), _wifi("w", "ma", 0.9)]
    rows, best = score_variants(controlled, wifi)
    by = {r["policy"]: r for r in rows}
    assert not by["var"]["eligible"]              # best geomean, but worse than Hold at K=25
    assert by["var"]["worst /hold"] == pytest.approx(1.25)
    assert best == "ma"
    assert by["ma"]["K=25 /hold"] == pytest.approx(0.95)


def test_more_limit_violations_than_hold_is_not_eligible_and_hold_is_the_fallback():
    controlled = [_ctl(5, "hold", 1.0, 2), _ctl(5, "var", 0.5, 3)]
    rows, best = score_variants(controlled, [])
    assert best == "hold"
    assert not next(r for r in rows if r["policy"] == "var")["eligible"]


def test_variant_labels_put_every_switch_set_on_var_and_the_best_model():
    labels = variant_labels(("hold", "ma", "var", "cv"), "cv")
    assert labels[:4] == ("hold", "ma", "var", "cv")
    assert "var+fade+limits" in labels and "cv+fade+limits" in labels
    assert "hold+fade" not in labels


@pytest.mark.parametrize("field, value", [("alpha", 1.0), ("validation", 0.0), ("runs", 0),
                                          ("pauses", "drop"), ("data", "")])
def test_bad_config_values_name_the_field(field, value):
    values = {"data": "x.csv", field: value}
    with pytest.raises(ConfigError, match=field):
        EvaluateConfig(**values)


def test_models_must_include_hold():
    with pytest.raises(ConfigError, match="hold"):
        EvaluateConfig(data="x.csv", models=("var",))


def _small(tmp_path, **changes):
    from foreco.experiments.evaluate import quick_config

    from .recordings import write_csv

    data = write_csv(tmp_path / "rec.csv", (160, 120, 200, 90, 150, 140), period_s=0.15)
    base = EvaluateConfig(data=str(data), output_dir=str(tmp_path / "out"), figures=False,
                          models=("hold", "var", "cv"), wifi_repetitions=2, runs=3)
    return dataclass_replace(quick_config(base), **changes)


def dataclass_replace(config, **changes):
    import dataclasses

    return dataclasses.replace(config, **changes)


def test_evaluate_uses_every_segment_at_the_data_period_and_writes_a_usable_model(tmp_path):
    from foreco.experiments.evaluate import run_evaluate
    from foreco.forecast.base import load_forecaster

    report = run_evaluate(_small(tmp_path), show_progress=False, out=open("/dev/null", "w"))
    results = json.loads((report.parent / "results.json").read_text())
    summary = results["summary"]
    assert summary["recording"]["n_segments"] == 6
    assert summary["recording"]["n_commands"] == 860
    assert summary["recording"]["period_s"] == pytest.approx(0.15)
    assert summary["train"]["n_segments"] + summary["test"]["n_segments"] == 6
    assert summary["train"]["n_commands"] + summary["test"]["n_commands"] == 860
    # the scores follow the rule the report states, and the recommendation is their argmin
    rec = results["recommended"]
    scores = results["scores"]
    hold = next(r for r in scores if r["policy"] == "hold")
    for row in scores:
        ratios = [v for k, v in row.items() if k.endswith(" /hold")
                  and k not in ("geomean /hold", "worst /hold")]
        assert len(ratios) == 3 + 2                 # K = 5, 10, 25 and two 802.11 levels
        assert row["worst /hold"] == pytest.approx(max(ratios))
        assert row["eligible"] == (max(ratios) <= 1 + 1e-9
                                   and row["violations"] <= hold["violations"])
    eligible = [r for r in scores if r["eligible"] and r["policy"] != "hold"]
    expected = min(eligible, key=lambda r: r["geomean /hold"])["policy"] if eligible else "hold"
    assert rec == expected
    model = load_forecaster(report.parent / "model.npz")
    assert model.period_s_ == pytest.approx(0.15)
    assert rec.split("+")[0] == model.name
    text = report.read_text()
    assert "6 segments, 860 commands at 150 ms" in text
    assert results["config_hash"] in text and results["foreco_version"] in text
    # the arm error (servo model) next to the command error, in every scenario
    arm = ("arm_rmse_mm", "arm_max_dev_mm", "arm_peak_accel", "command_peak_accel")
    for row in results["controlled"]["rows"] + results["wifi"]:
        assert all(math.isfinite(row[k]) for k in arm)
    assert all(r["arm_rmse_mm"] > 0 for r in results["controlled"]["rows"]
               if r["policy"] == "hold")
    for row in results["controlled"]["summary"]:
        assert math.isfinite(row["arm_rmse_mm_mean"]) and math.isfinite(row["arm_peak_accel"])
    for header in ("arm RMSE mm", "arm max dev mm", "arm peak accel", "cmd peak accel"):
        assert text.count(f" {header} |") == 2        # the controlled and the 802.11 table


def test_evaluate_is_reproducible_for_a_seed(tmp_path):
    from foreco.experiments.evaluate import run_evaluate

    sink = open("/dev/null", "w")
    first = run_evaluate(_small(tmp_path), show_progress=False, out=sink)
    second = run_evaluate(_small(tmp_path), show_progress=False, out=sink)
    a, b = (json.loads((p.parent / "results.json").read_text()) for p in (first, second))
    assert a["scores"] == b["scores"] and a["controlled"] == b["controlled"]


def test_an_unwritable_output_dir_fails_before_any_work(tmp_path):
    from foreco.experiments.evaluate import run_evaluate

    blocker = tmp_path / "file"
    blocker.write_text("x")
    config = _small(tmp_path, output_dir=str(blocker / "sub"))
    with pytest.raises(ConfigError, match="not a writable folder"):
        run_evaluate(config, show_progress=False, out=open("/dev/null", "w"))


def test_the_cli_runs_evaluate_with_a_config_file_and_flags(tmp_path, capsys):
    from foreco.cli import main

    from .recordings import write_csv

    data = write_csv(tmp_path / "rec.csv", (160, 120, 200, 90, 150, 140), period_s=0.15)
    config = tmp_path / "eval.toml"
    config.write_text('models = ["hold", "var"]\nfigures = false\nruns = 2\n'
                      'wifi_repetitions = 1\nsynthetic_baseline = false\n')
    code = main(["evaluate", str(data), "--config", str(config), "--quick", "--no-progress",
                 "--output-dir", str(tmp_path / "out"), "--seed", "3"])
    assert code == 0
    printed = capsys.readouterr().out
    assert "6 segments, 860 commands at 150 ms" in printed and "recommended:" in printed
    [run] = list((tmp_path / "out").glob("evaluate-*"))
    results = json.loads((run / "results.json").read_text())
    assert results["config"]["seed"] == 3 and results["config"]["models"] == ["hold", "var"]


def test_the_cli_names_a_bad_evaluate_flag(tmp_path, capsys):
    from foreco.cli import main

    from .recordings import write_csv

    data = write_csv(tmp_path / "rec.csv", (60, 60), period_s=0.15)
    assert main(["evaluate", str(data), "--alpha", "1.5", "--output-dir",
                 str(tmp_path / "out")]) == 2
    assert "alpha" in capsys.readouterr().err


def test_demo_runs_the_paper_experiment_on_a_recording(tmp_path):
    import dataclasses

    from foreco.experiments.demo import DemoConfig, quick_config, run_demo

    from .recordings import write_csv

    data = write_csv(tmp_path / "rec.csv", (400, 300, 500, 350, 450), period_s=0.0667)
    base = quick_config(DemoConfig())
    config = dataclasses.replace(
        base, recording=str(data), output_dir=str(tmp_path / "out"), figures=False,
        quick_sweep=False, policies=("hold", "var", "var+fade+limits"),
        accuracy=dataclasses.replace(base.accuracy, models=("hold", "var"), lags=(2, 5)))
    report = run_demo(config, show_progress=False, out=open("/dev/null", "w"))
    text = report.read_text()
    assert "5 segments, 2,000 commands at 66.7 ms" in text
    resampled = run_demo(dataclasses.replace(config, recording_period_s=0.1),
                         show_progress=False, out=open("/dev/null", "w"))
    assert "5 segments, 1,333 commands at 100 ms" in resampled.read_text()
    results = json.loads((report.parent / "results.json").read_text())
    rows = results["controlled"]["rows"]
    assert rows and all(r["n_commands"] <= 500 for r in rows)     # inside one segment


def test_the_agent_config_it_writes_runs_the_recommendation_within_the_data_limits(tmp_path):
    from foreco.data.recording import load_recording
    from foreco.experiments.evaluate import run_evaluate
    from foreco.runtime.agent_config import load_agent_config, prepare_agent

    # joint 2 moved up by 1 rad: far beyond the Niryo One's URDF upper limit (0.628 rad)
    config = _small(tmp_path)
    lines = Path(config.data).read_text().splitlines()
    rows = [lines[0]] + [",".join(f"{float(v) + (1.0 if k == 2 else 0.0):.9f}"
                                  for k, v in enumerate(line.split(","))) for line in lines[1:]]
    Path(config.data).write_text("\n".join(rows) + "\n")
    report = run_evaluate(config, show_progress=False, out=open("/dev/null", "w"))
    agent = load_agent_config(report.parent / "agent.toml")
    assert agent.period_s == pytest.approx(0.15) and agent.limits_robot == "niryo_one"
    setup = prepare_agent(agent)
    results = json.loads((report.parent / "results.json").read_text())
    assert setup.forecaster.name == results["recommended"].split("+")[0].split("@")[0]
    lower, upper = setup.decoder.limits
    # every command of the recording is inside the bounds the agent's decoder applies
    q = np.vstack([s.q for s in load_recording(config.data)])
    assert q[:, 1].max() > 0.628 + 0.3               # outside the URDF's range, yet inside:
    assert np.all(q >= np.asarray(lower) - 1e-12) and np.all(q <= np.asarray(upper) + 1e-12)
