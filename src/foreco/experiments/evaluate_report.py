"""The outputs of ``foreco evaluate``: report.md, results.json, figures and the model file."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable

import numpy as np

from foreco.experiments.accuracy import accuracy_table
from foreco.experiments.report import atomic_write_text, markdown_table


def mean_rmse_by(rows: list[dict[str, Any]], key: str,
                 column: str = "rmse_mm") -> dict[tuple[str, str], float]:
    """Mean of ``column`` (default the command RMSE; e.g. ``"arm_rmse_mm"``) per
    ``(row[key], policy)``, NaN where the rows lack it."""
    out: dict[tuple[str, str], list[float]] = {}
    for r in rows:
        out.setdefault((str(r[key]), r["policy"]), []).append(r.get(column, np.nan))
    return {k: float(np.mean(v)) for k, v in out.items()}


def _policy_json(variant: Any) -> dict[str, Any]:
    """The ``--policy`` table of ``foreco agent`` for a variant's switches."""
    from dataclasses import asdict

    policy = variant.policy
    out = {}
    for name in ("fade", "limits", "resync", "rejoin", "piggyback"):
        value = getattr(policy, name, None)
        if value is None or value is False:
            continue
        out[name] = asdict(value) if hasattr(value, "__dataclass_fields__") else value
    return json.loads(json.dumps(out, default=lambda v: list(v) if isinstance(v, tuple) else str(v)))


def _scenario_tables(evaluation: Any) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    ctl_rows = []
    for r in evaluation.controlled:
        hold = next(h["rmse_mm_mean"] for h in evaluation.controlled
                    if h["burst_len"] == r["burst_len"] and h["policy"] == "hold")
        ctl_rows.append({"K": r["burst_len"], "policy": r["policy"], "runs": r["runs"],
                         "RMSE mm": r["rmse_mm_mean"], "p95 mm": r["rmse_mm_p95"],
                         "max dev mm": r["max_dev_mm_max"],
                         "/ hold": r["rmse_mm_mean"] / hold if hold > 0 else 1.0,
                         "violations": r["violations"],
                         "arm RMSE mm": r.get("arm_rmse_mm_mean", np.nan),
                         "arm max dev mm": r.get("arm_max_dev_mm_max", np.nan),
                         "arm peak accel": r.get("arm_peak_accel", np.nan),
                         "cmd peak accel": r.get("command_peak_accel", np.nan)})
    means = mean_rmse_by(evaluation.wifi, "level")
    arm = {column: mean_rmse_by(evaluation.wifi, "level", column)
           for column in ("arm_rmse_mm", "arm_max_dev_mm", "arm_peak_accel",
                          "command_peak_accel")}
    wifi_rows = []
    for level in dict.fromkeys(r["level"] for r in evaluation.wifi):
        missed = float(np.mean([r["missed_share"] for r in evaluation.wifi
                                if r["level"] == level]))
        hold = means[(level, "hold")]
        for (name, policy), value in means.items():
            if name == level:
                wifi_rows.append({"level": level, "missed": missed, "policy": policy,
                                  "RMSE mm": value, "/ hold": value / hold if hold > 0 else 1.0,
                                  "arm RMSE mm": arm["arm_rmse_mm"][(name, policy)],
                                  "arm max dev mm": arm["arm_max_dev_mm"][(name, policy)],
                                  "arm peak accel": arm["arm_peak_accel"][(name, policy)],
                                  "cmd peak accel": arm["command_peak_accel"][(name, policy)]})
    return ctl_rows, wifi_rows


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(float(value)) if isinstance(value, float) else str(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return json.dumps(str(value))                   # a TOML basic string is a JSON string


def _toml_tables(name: str, table: dict[str, Any]) -> list[str]:
    """``[name]`` with its plain values, then its sub-tables (enough for the agent's config)."""
    lines = [f"[{name}]"]
    lines += [f"{k} = {_toml_value(v)}" for k, v in table.items()
              if v is not None and not isinstance(v, dict)]
    for key, value in table.items():
        if isinstance(value, dict):
            lines += [""] + _toml_tables(f"{name}.{key}", value)
    return lines


def agent_toml(model_file: Path, period_s: float, robot: str, policy_json: dict[str, Any],
               limits: Any) -> str:
    """The ``[agent]`` table that runs the recommendation: model, period, policy, and the
    robot and data-derived limits the decoder and the policy bound commands by."""
    agent = {"model_file": str(model_file.resolve()), "period_s": float(period_s),
             "limits_robot": robot, "limits": limits.to_mapping(),
             "policy": policy_json or None}
    return "\n".join(["# written by foreco evaluate: foreco agent --config THIS_FILE ..."]
                      + _toml_tables("agent", agent)) + "\n"


def _recommendation_text(evaluation: Any, policy_json: dict[str, Any], model_file: str,
                         agent_file: str) -> str:
    rec = evaluation.recommended
    row = next(r for r in evaluation.scores if r["policy"] == rec)
    hold_violations = next(r["violations"] for r in evaluation.scores if r["policy"] == "hold")
    gains = [f"{k[:-6]}: x{1.0 / v:.2f}" for k, v in row.items()
             if k.endswith(" /hold") and k not in ("geomean /hold", "worst /hold") and v > 0]
    if rec == "hold":
        lines = ["**Recommended: Hold** (the stock robot). No forecaster and policy was at "
                 "least as good as Hold in every scenario with no more limit violations, so "
                 "none is recommended for this operator."]
    else:
        lines = [f"**Recommended: `{rec}`**, the lowest geometric mean of RMSE / Hold "
                 f"({row['geomean /hold']:.3f}, i.e. x{1.0 / row['geomean /hold']:.2f} better "
                 f"than Hold) among the variants never worse than Hold in any scenario "
                 f"(worst ratio {row['worst /hold']:.3f}) and with no more limit violations "
                 f"than Hold ({row['violations']} slots against {hold_violations}). Gain over Hold per scenario: {', '.join(gains)}."]
    best = next((r for r in evaluation.scores if r["policy"] != "hold"), None)
    if best is not None and best["policy"] != rec and best["geomean /hold"] < row["geomean /hold"]:
        why = []
        if best["worst /hold"] > 1.0 + 1e-9:
            worst = max((k for k in best if k.endswith(" /hold")
                         and k not in ("geomean /hold", "worst /hold")), key=lambda k: best[k])
            why.append(f"it is worse than Hold at {worst[:-6]} (x{best[worst]:.3f})")
        hold = next(r for r in evaluation.scores if r["policy"] == "hold")
        if best["violations"] > hold["violations"]:
            why.append(f"it breaks the limits in {best['violations']} slots against "
                       f"Hold's {hold['violations']}")
        lines.append(f"\nLowest error overall: `{best['policy']}` (geometric mean "
                     f"{best['geomean /hold']:.3f} of Hold's), not recommended because "
                     f"{' and '.join(why)}.")
    lines.append(f"\nRun it: `foreco agent --config {agent_file} --listen HOST:PORT --robot "
                 f"HOST:PORT` ({Path(agent_file).name} holds the model file {model_file}, its "
                 f"period, the policy and the limits taken from this recording).")
    if "piggyback" in policy_json:
        lines.append("The policy uses piggybacked forecasts: the controller must send them, "
                     f"`foreco controller --model-file {model_file} --forecast-steps "
                     f"{policy_json['piggyback'].get('steps', 10)} ...`; without them the "
                     "agent behaves as the same model without piggyback.")
    if evaluation.config.quick:
        lines.append("\n**Quick preset**: few runs, origins and 802.11 levels. A first look, "
                     "not a deployment decision: run without `--quick` before using it.")
    lines.append("\nThe recommendation and its gains are measured on the same test runs that "
                 "chose it among the variants, so the gains are slightly optimistic; R and the "
                 "most accurate forecaster were chosen on the validation segments.\n")
    return "\n".join(lines)


def _operator_table(evaluation: Any, test: list[Any]) -> str:
    """The recording's movement statistics beside the synthetic operators' (at its period)."""
    from foreco.data import synthetic_operator
    from foreco.data.operator_stats import STATISTIC_NAMES, operator_statistics

    period = test[0].period_s
    rows = {"this recording (test segments)": operator_statistics(test)}
    for profile in ("experienced", "inexperienced"):
        synthetic = synthetic_operator(profile, n_commands=30_000, seed=1)
        rows[f"synthetic {profile}"] = operator_statistics(synthetic, period_s=period)
    table = [{"statistic": name, **{k: v[name] for k, v in rows.items()}}
             for name in STATISTIC_NAMES]
    return markdown_table(table, digits=3)


def _shown(evaluation: Any, top: int = 7) -> list[dict[str, Any]]:
    """The controlled rows of Hold and the ``top`` best variants (more bars are unreadable)."""
    best = [r["policy"] for r in evaluation.scores if r["policy"] != "hold"][:top]
    keep = {"hold", *best}
    return [r for r in evaluation.controlled if r["policy"] in keep]


def _figures(run_dir: Path, evaluation: Any, caption: str, period_s: float) -> dict[str, str]:
    from foreco.experiments import plots

    out = {"accuracy": plots.plot_accuracy(evaluation.accuracy, run_dir / "accuracy.png",
                                           caption, period_s=period_s).name,
           "controlled": plots.plot_controlled(_shown(evaluation), run_dir / "controlled.png",
                                               caption + " - Hold and the 7 best variants",
                                               run_label="per run").name,
           "gains": plots.plot_gains(evaluation.scores, run_dir / "gains.png", caption).name}
    return out


def write_outputs(run_dir: Path, evaluation: Any, variants: dict[str, Any], test: list[Any],
                  forward_kinematics: Callable[[np.ndarray], np.ndarray], meta: dict[str, Any],
                  elapsed: float, controlled: Any, limits: Any) -> Path:
    """Write the model file, figures, results.json and report.md; return the report path."""
    import importlib.util

    rec = evaluation.recommended
    variant = variants[rec]
    model_path = variant.forecaster.save(run_dir / "model.npz")
    policy_json = _policy_json(variant)
    atomic_write_text(run_dir / "policy.json", json.dumps(policy_json, indent=1))
    agent_file = atomic_write_text(run_dir / "agent.toml", agent_toml(
        model_path, test[0].period_s, evaluation.config.robot, policy_json, limits))
    caption = (f"foreco {meta['foreco_version']}, seed {evaluation.config.seed}, "
               f"config {meta['config_hash']}")
    if evaluation.config.figures and importlib.util.find_spec("matplotlib") is not None:
        evaluation.figures = _figures(run_dir, evaluation, caption, test[0].period_s)
    elif evaluation.config.figures:
        evaluation.notes.append("matplotlib is not installed, so the report has no figures "
                                "(pip install 'foreco[plot]')")
    ctl_rows, wifi_rows = _scenario_tables(evaluation)
    payload = {**meta, "summary": evaluation.summary, "notes": evaluation.notes,
               "best_lags": evaluation.validation.best_lags,
               "accuracy": accuracy_table(evaluation.accuracy),
               "synthetic_accuracy": (accuracy_table(evaluation.synthetic_accuracy)
                                      if evaluation.synthetic_accuracy is not None else None),
               "controlled": {"summary": evaluation.controlled, "rows": controlled.rows},
               "wifi": evaluation.wifi, "scores": evaluation.scores, "recommended": rec,
               "policy": policy_json, "model_file": model_path.name}
    atomic_write_text(run_dir / "results.json", json.dumps(payload, indent=1, default=str))
    text = _report(evaluation, meta, elapsed, ctl_rows, wifi_rows, test, policy_json,
                   str(model_path), str(agent_file))
    return atomic_write_text(run_dir / "report.md", text)


#: what the arm columns of the scenario tables are
_ARM_TEXT = ("RMSE, max dev and violations are the executed *commands'* (through forward "
             "kinematics); the arm columns drive the servo model (`foreco.robot.servo`: a PID "
             "with the robot's URDF velocity limits and 2 rad/s^2) with the executed commands "
             "and compare its end effector with the servo-driven arm following the sent "
             "commands (`foreco.robot.arm`): arm RMSE and max dev in mm, arm peak accel the "
             "arm's largest joint acceleration and cmd peak accel the commands' (rad/s^2).")


def _report(evaluation: Any, meta: dict[str, Any], elapsed: float, ctl_rows: list,
            wifi_rows: list, test: list[Any], policy_json: dict[str, Any],
            model_file: str, agent_file: str) -> str:
    c, s = evaluation.config, evaluation.summary
    fig = evaluation.figures
    parts = [
        "# foreco evaluate report\n",
        f"foreco {meta['foreco_version']} · numpy {meta['numpy_version']} · Python "
        f"{meta['python']} · config hash `{meta['config_hash']}` · seed {c.seed} · "
        f"{meta['created_utc']} · {elapsed:.1f} s\n",
        "## Recommendation\n",
        _recommendation_text(evaluation, policy_json, model_file, agent_file),
        "## Data\n",
        f"`{c.data}`: {s['text']}. Split by segment: training {s['train']['n_segments']} "
        f"segments ({s['train']['n_commands']:,} commands; R chosen on the last "
        f"{s['validation']['n_segments']} of them, {s['validation']['n_commands']:,} commands), "
        f"test {s['test']['n_segments']} segments ({s['test']['n_commands']:,} commands). "
        f"Pauses: {c.pauses}. Period: "
        f"{'the data' + chr(39) + 's own' if c.period_s is None else 'resampled'} "
        f"({s['recording']['period_s'] * 1e3:.4g} ms). Robot: {c.robot}.\n",
    ]
    if evaluation.notes:
        parts += ["Notes:\n", *[f"- {n}" for n in evaluation.notes], ""]
    parts += [
        "## Forecast accuracy (test segments)\n",
        "Each model at the R chosen on the validation segments; RMSE over the first w "
        "forecast commands from the true history, fed back, end effector in mm.\n",
        markdown_table(accuracy_table(evaluation.accuracy), digits=4),
    ]
    if evaluation.synthetic_accuracy is not None:
        row = accuracy_table(evaluation.synthetic_accuracy)[0]
        var = next(r for r in accuracy_table(evaluation.accuracy) if r["model"] == "var")
        row["model"] = "var@synthetic"
        ratios = ", ".join(f"w={w}: x{row[f'w={w} mm'] / var[f'w={w} mm']:.2f}"
                           for w in (1, 5, 10, 25) if f"w={w} mm" in row and var[f"w={w} mm"] > 0)
        parts += ["\nThe same VAR trained on the synthetic experienced operator instead "
                  f"(error over the VAR trained on this recording: {ratios}):\n",
                  markdown_table([row], digits=4)]
    if "accuracy" in fig:
        parts.append(f"\n![accuracy]({fig['accuracy']})\n")
    parts += [
        "## Controlled bursts (test segments)\n",
        f"{c.runs} runs per K, up to {c.bursts_per_run} bursts of exactly K consecutive lost "
        f"commands per run (fewer where a segment has no room: see the notes), at the data's "
        f"period; every policy sees the same runs. Violations: slots whose executed command "
        f"breaks the position, velocity or acceleration limits (the robot's URDF limits "
        f"widened to this recording's envelope), as finite differences at the period. "
        f"{_ARM_TEXT} Here: mean arm RMSE, largest arm deviation and peak accelerations over "
        f"the runs.\n",
        markdown_table(ctl_rows, digits=3),
    ]
    if "controlled" in fig:
        parts.append(f"\n![controlled]({fig['controlled']})\n")
    parts += [
        "## 802.11 under interference (test segments)\n",
        f"{c.wifi_repetitions} delay draws per level through the 802.11g model and the AP queue "
        f"(Q = {c.queue_size}) at the data's period; deadline "
        f"{'one period' if c.deadline_s is None else f'{c.deadline_s * 1e3:g} ms'}; RMSE pools "
        "every test segment. The arm columns as above, means over the draws.\n",
        markdown_table(wifi_rows, digits=3),
        "## Every variant against Hold\n",
        "Ratio of mean RMSE to Hold's per scenario (below 1 is better than the stock robot); "
        "eligible = never above 1 and no more limit violations than Hold (controlled runs and "
        "802.11 draws together).\n",
        markdown_table(evaluation.scores, digits=3),
    ]
    if "gains" in fig:
        parts.append(f"\n![gains]({fig['gains']})\n")
    parts += ["## This operator and the synthetic ones\n",
              "Movement statistics at this recording's period (definitions and units in "
              "`foreco.data.operator_stats`: speeds rad/s, accelerations rad/s^2, pauses s; "
              "`nan`: not defined, e.g. no gap between segments in a one-segment stream).\n",
              _operator_table(evaluation, test),
              "## Config\n", "```json", json.dumps(meta["config"], indent=2, default=str),
              "```\n"]
    return "\n".join(parts)
