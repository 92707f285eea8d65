"""``foreco demo``: the main job on the built-in data.

1. Build (and cache) the experienced and inexperienced synthetic operators.
2. Accuracy experiment: train on alpha of the experienced operator, test on beta of the
   inexperienced one, every model at every R; pick the best R per model.
3. Controlled experiment: bursts of 5, 10 and 25 losses in 30 s runs of the inexperienced
   operator; Hold vs MovingAverage vs VAR at their best R.
4. Write ``results/<timestamp>/report.md`` with tables, figures (PNG), the config, seed and
   package version, plus ``results.json`` with every number; print the summary table.
"""

from __future__ import annotations

import dataclasses
import json
import math
import platform
import sys
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from foreco.config import config_hash, config_to_dict
from foreco.errors import ConfigError
from foreco.fileio import check_output_folder, new_run_dir
from foreco.experiments.accuracy import (AccuracyConfig, AccuracyResult, accuracy_table,
                                         build_model, run_accuracy)
from foreco.experiments.controlled import (ControlledConfig, ControlledResult, run_controlled,
                                           summarise_controlled, worst_run)
from foreco.experiments.datasets import DatasetConfig, operator_datasets
from foreco.experiments.report import atomic_write_text, markdown_table
from foreco.experiments.variants import build_variants, calibration_split


@dataclass(frozen=True)
class DemoConfig:
    """Everything the demo does; ``foreco demo --config FILE.toml`` overrides any field."""

    data: DatasetConfig = field(default_factory=DatasetConfig)
    accuracy: AccuracyConfig = field(default_factory=AccuracyConfig)
    controlled: ControlledConfig = field(default_factory=ControlledConfig)
    #: variants of the controlled experiment: a forecaster (at its accuracy-selected R; models
    #: outside the accuracy experiment take VAR's R) and optional policy switches
    policies: tuple[str, ...] = ("hold", "ma", "var", "var+auto", "cv", "kalman", "es",
                                 "online_var", "var+fade", "var+limits", "var+fade+limits",
                                 "var+fade+limits+rejoin", "var+piggyback")
    robot: str = "niryo_one"
    #: a user's recording (file or LeRobot folder) instead of the synthetic operators: split by
    #: segment, the first ``accuracy.alpha`` share trains, the rest tests, at the data's period
    recording: str | None = None
    #: resample the recording to this period (None: its own); pauses split it or are held
    recording_period_s: float | None = None
    recording_pauses: str = "split"
    output_dir: str = "results"
    figures: bool = True
    quick_sweep: bool = True  # the interference sweep's --quick preset, in run_dir/sweep

    def __post_init__(self) -> None:
        from foreco.forecast.base import registered_forecasters
        from foreco.recovery.policy import parse_variant

        from foreco.data.recording import PAUSE_RULES

        if self.recording_pauses not in PAUSE_RULES:
            raise ConfigError(f"recording_pauses must be one of {PAUSE_RULES}, got "
                              f"{self.recording_pauses!r}")
        if self.recording_period_s is not None and not (
                isinstance(self.recording_period_s, (int, float))
                and 0 < self.recording_period_s < float("inf")):
            raise ConfigError(f"recording_period_s must be a number > 0 (s) or None, got "
                              f"{self.recording_period_s!r}")
        known = registered_forecasters()
        models = [parse_variant(p)[0] for p in self.policies]
        unknown = [m for m in models if m not in known]
        if unknown:
            raise ConfigError(f"policies: unknown forecaster(s) {unknown}; choose from "
                              f"{sorted(known)}")
        if "var" not in self.accuracy.models and any(m not in self.accuracy.models
                                                     for m in models):
            raise ConfigError("policies outside accuracy.models take VAR's R, so "
                              "accuracy.models must include 'var'")


def quick_config(base: DemoConfig = DemoConfig()) -> DemoConfig:
    """A small preset for smoke tests: short streams, few lags and runs."""
    return dataclasses.replace(
        base,
        data=dataclasses.replace(base.data, n_commands=12_000),
        accuracy=dataclasses.replace(base.accuracy, lags=(1, 2, 5, 10), n_origins=500,
                                     max_horizon=25),
        controlled=dataclasses.replace(base.controlled, runs=4),
    )


def provenance(config: Any) -> dict[str, Any]:
    """Config, seed, hash and versions that produced a result."""
    from foreco._version import __version__
    import numpy

    return {
        "foreco_version": __version__,
        "numpy_version": numpy.__version__,
        "python": platform.python_version(),
        "config_hash": config_hash(config),
        "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "config": config_to_dict(config),
    }


#: processes the demo spreads its work over (capped by the machine's cores): the accuracy
#: jobs and the controlled runs on that many forked workers, the quick sweep beside them. Every
#: number is computed the same wherever it runs and put back in order, so the report does not
#: depend on it (a test compares 1 and 2 workers).
DEMO_WORKERS = 2


def demo_workers(workers: int | None = None) -> int:
    """``workers``, or :data:`DEMO_WORKERS` capped by the cores (1 where fork is unsafe)."""
    import os

    from foreco.experiments.accuracy import can_fork

    if workers is not None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ConfigError(f"'workers' must be an int >= 1, got {workers!r}")
        return workers
    return max(1, min(DEMO_WORKERS, os.cpu_count() or 1)) if can_fork() else 1


def run_demo(config: DemoConfig = DemoConfig(), show_progress: bool = True,
             out=None, workers: int | None = None) -> Path:
    """Run the demo and return the path of ``report.md``.

    ``workers``: processes to spread the work over (default :func:`demo_workers`); the
    numbers do not depend on it. Each fitted model of the accuracy experiment is reused by the
    controlled experiment at its best R instead of being fitted again on the same data.
    """
    out = sys.stdout if out is None else out
    from foreco.robot import load_robot

    started = time.perf_counter()
    n_workers = demo_workers(workers)
    robot = load_robot(config.robot)
    run_dir = new_run_dir(check_output_folder(config.output_dir, "--output-dir"))  # before any work
    sweep = None
    try:
        train, test, controlled_test, data_text = _demo_data(config, robot, show_progress)
        fitted: dict[tuple[str, int], Any] = {}
        accuracy = run_accuracy(train, test, robot.forward_kinematics, config.accuracy,
                                show_progress, workers=n_workers, fitted=fitted)
        # the quick sweep starts now, beside the single-process variant set-up (calibration),
        # not beside the accuracy jobs that already keep every core busy
        sweep = _start_quick_sweep(run_dir, config, show_progress, n_workers) \
            if config.quick_sweep else None
        best = accuracy.best_lags
        limits = _demo_limits(config, robot, train, controlled_test)

        def fit_variant(name: str):
            lags = best.get(name, best.get("var", 5))
            if (name, lags) in fitted:   # fitted by the accuracy experiment, same data and R
                return fitted[(name, lags)]
            return build_model(name, lags).fit(train)

        policies = build_variants(config.policies, fit_variant, robot,
                                  {"limits": limits.to_mapping()} if limits is not None else None,
                                  validation=calibration_split(train))
        controlled = run_controlled(controlled_test, policies, robot.forward_kinematics,
                                    config.controlled, show_progress, limits=limits,
                                    workers=n_workers)
        meta = provenance(config)
        draw = config.figures and _can_plot(out)
        figures = _figures(run_dir, config, accuracy, controlled, controlled_test, policies,
                           robot, meta) if draw else {}
        summary = summarise_controlled(controlled.rows)
        sweep_dir, sweep_text = sweep.result() if sweep is not None else (None, "")
    finally:
        if sweep is not None:
            sweep.stop()
    if sweep_text:
        print(sweep_text, end="" if sweep_text.endswith("\n") else "\n", file=out)
    elapsed = time.perf_counter() - started
    report = _report_text(config, meta, accuracy, summary, figures, elapsed, data_text,
                          list(getattr(controlled, "notes", ())))
    if sweep_dir is not None:
        report += _sweep_section(sweep_dir)
    _write_json(run_dir / "results.json", meta, accuracy, controlled, summary)
    path = atomic_write_text(run_dir / "report.md", report)
    print(_summary_text(summary, accuracy), file=out)
    print(f"report: {path}  ({elapsed:.1f} s)", file=out)
    return path


def _demo_data(config: DemoConfig, robot, show_progress: bool):
    """Training data, accuracy test data, controlled test data and the report's data line."""
    a = config.accuracy
    if config.recording is None:
        experienced, inexperienced = operator_datasets(config.data, show_progress)
        text = (f"Synthetic operators (built-in default data): experienced {len(experienced)} "
                f"and inexperienced {len(inexperienced)} commands at "
                f"{config.data.period_s * 1e3:.0f} ms, seed {config.data.seed}. Training: the "
                f"first {a.alpha:.0%} of the experienced operator; accuracy test: the last "
                f"{a.beta:.0%} of the inexperienced operator; controlled runs: the whole "
                f"inexperienced operator.")
        return (experienced.split(a.alpha)[0], inexperienced.split(1.0 - a.beta)[1],
                inexperienced, text)
    from foreco.data.recording import describe_recording, load_recording, split_segments

    segments = robot.map_recording(load_recording(config.recording,
                                                  period_s=config.recording_period_s,
                                                  pauses=config.recording_pauses))
    train, test = split_segments(segments, a.alpha)
    text = (f"`{config.recording}`: {describe_recording(segments)}. Split by segment: "
            f"training {describe_recording(train)}; test (accuracy and controlled runs) "
            f"{describe_recording(test)}.")
    return train, test, test, text


def _demo_limits(config: DemoConfig, robot, train, test):
    """Limits for a recording: the robot's, widened to what its operator did (never below);
    None (the robot's defaults) for the synthetic operators."""
    if config.recording is None:
        return None
    from foreco.recovery.policy import JointLimits

    return JointLimits.for_data(robot, list(train) + list(test))


class _BackgroundSweep:
    """The quick sweep on a forked process beside the demo's other stages (its notes are
    collected and printed when it is done); in-process where fork is unavailable."""

    def __init__(self, run_dir: Path, config: DemoConfig, show_progress: bool,
                 workers: int) -> None:
        import os

        self.pool = self.future = None
        self.args = (run_dir, config)
        self.show_progress = show_progress
        if workers > 1:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            from foreco.experiments.accuracy import _worker_start

            self.pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("fork"),
                                            initializer=_worker_start,
                                            initargs=(os.getpid(),))
            self.future = self.pool.submit(_quick_sweep_text, run_dir, config)

    def result(self) -> tuple[Path | None, str]:
        if self.future is not None:
            return self.future.result()
        import io

        text = io.StringIO()
        return _quick_sweep(*self.args, self.show_progress, out=text), text.getvalue()

    def stop(self) -> None:
        if self.pool is not None:
            from foreco.experiments.local_executor import _stop_pool

            if self.future is not None and self.future.done():
                self.pool.shutdown(wait=True)
            else:
                _stop_pool(self.pool, [self.future])
            self.pool = None


def _start_quick_sweep(run_dir: Path, config: DemoConfig, show_progress: bool,
                       workers: int) -> _BackgroundSweep:
    return _BackgroundSweep(run_dir, config, show_progress, workers)


def _quick_sweep_text(run_dir: Path, config: DemoConfig) -> tuple[Path | None, str]:
    """:func:`_quick_sweep` without a progress bar (it runs beside the demo's), and its notes."""
    import io

    text = io.StringIO()
    return _quick_sweep(run_dir, config, False, out=text), text.getvalue()


def _sweep_section(sweep_dir: Path) -> str:
    """The demo report's section on the quick sweep: where it is, and its worst cells with
    the ratios explained (a Hold / VAR below 1 looks wrong and is not)."""
    text = ("\n## Interference sweep (quick preset)\n\nA small 802.11 interference sweep "
            "(`foreco sweep --quick`): see [sweep/report.md](sweep/report.md). The full "
            "sweep is `foreco sweep`.\n")
    try:
        from foreco.experiments.sweep_report import cell_means, read_results, worst_cell_table

        means = cell_means(read_results(sweep_dir))
        var = worst_cell_table(means, "hold", "var")
        auto = {r["robots"]: r for r in worst_cell_table(means, "hold", "var+auto")}
    except Exception:       # an older or partial sweep folder: the link is enough
        return text
    rows = []
    for row in var:
        r = row["robots"]
        if "ratio_worst" not in row:
            continue
        md = {"robots": r, "worst Hold [mm]": row.get("worst_hold_mm"),
              "worst VAR [mm]": row.get("worst_var_mm"), "hold/var": row["ratio_worst"]}
        if r in auto and "ratio_worst" in auto[r]:
            md["worst var+auto [mm]"] = auto[r].get("worst_var+auto_mm")
            md["hold/var+auto"] = auto[r]["ratio_worst"]
        rows.append(md)
    if not rows:
        return text
    text += ("\nWorst cell per robot count (mean end-effector RMSE [mm] of each policy's worst "
             "cell; hold/P divides Hold's worst by P's, so below 1 P is worse than Hold):\n\n"
             + markdown_table(rows, digits=4))
    lowest = min(r["hold/var"] for r in rows)
    if lowest < 1:
        text += (f"\nhold/var = {lowest:.2g} (plain VAR {1 / lowest:.0f} times worse than Hold) "
                 "is not a bug: plain VAR feeds its own forecasts back, and over the long runs "
                 "of misses of a jammed cell they diverge (the end effector stays within the "
                 "arm's reach only because joint angles wrap in its kinematics), "
                 "which is why the default policy is the calibrated `var+auto` (fade and limits "
                 "tuned on held-out training data); its hold/var+auto is shown next to it.\n")
    return text


def _quick_sweep(run_dir: Path, config: DemoConfig, show_progress: bool,
                 out=None) -> Path | None:
    """The sweep's quick preset, when its dependencies (pyarrow) are installed."""
    import importlib.util
    import dataclasses as dc

    if importlib.util.find_spec("pyarrow") is None:
        return None
    from foreco.experiments.sweep import LocalExecutor, quick_spec, run_sweep

    spec = quick_spec()
    spec = dc.replace(spec, seed=config.data.seed, data_seed=config.data.seed,
                      cache_dir=config.data.cache_dir)
    if config.recording is not None:       # train and test on the recording, split by segment
        spec = dc.replace(spec, test_trajectory=config.recording,
                          train_trajectory=config.recording, n_commands=None,
                          robot=config.robot, alpha=config.accuracy.alpha)
    return run_sweep(spec, run_dir / "sweep", executor=LocalExecutor(n_workers=1),
                     show_progress=show_progress, report=config.figures, out=out)


def _can_plot(out) -> bool:
    import importlib.util

    if importlib.util.find_spec("matplotlib") is None:
        print("note: matplotlib is not installed, so the report has no figures "
              "(pip install 'foreco[plot]')", file=out)
        return False
    return True


def _figures(run_dir: Path, config: DemoConfig, accuracy: AccuracyResult,
             controlled: ControlledResult, controlled_test, policies, robot,
             meta: dict[str, Any]) -> dict[str, str]:
    from foreco.experiments import plots

    caption = f"foreco {meta['foreco_version']}, seed {config.data.seed}, config {meta['config_hash']}"
    summary = summarise_controlled(controlled.rows)
    longest = max(config.controlled.burst_lengths)
    shown = {k: v for k, v in policies.items() if k in ("hold", "var")} or policies
    plan = worst_run(controlled, longest)
    shown_data = controlled_test[plan.segment] if isinstance(controlled_test, list) \
        else controlled_test
    figures = {
        "accuracy": plots.plot_accuracy(accuracy, run_dir / "accuracy.png", caption,
                                        period_s=controlled.period_s),
        "controlled": plots.plot_controlled(summary, run_dir / "controlled.png", caption,
                                            run_label="per run"),
        "burst": plots.plot_burst_trajectory(
            shown_data, plan, shown, robot.forward_kinematics,
            run_dir / f"burst_{longest}.png", caption=caption),
    }
    return {k: v.name for k, v in figures.items()}


def _ratio_rows(summary: list[dict[str, Any]]) -> list[dict[str, Any]]:
    rows = []
    for k in sorted({r["burst_len"] for r in summary}):
        by_policy = {r["policy"]: r["rmse_mm_mean"] for r in summary if r["burst_len"] == k}
        row: dict[str, Any] = {"burst_len": k, **{f"{p} mm": v for p, v in by_policy.items()}}
        if "hold" in by_policy and "var" in by_policy and by_policy["var"] > 0:
            row["hold/var"] = by_policy["hold"] / by_policy["var"]
        rows.append(row)
    return rows


def _policy_rows(summary: list[dict[str, Any]], burst_len: int) -> list[dict[str, Any]]:
    """Every variant at one burst length against plain VAR, with its safety figures."""
    at_k = [r for r in summary if r["burst_len"] == burst_len]
    var = next((r["rmse_mm_mean"] for r in at_k if r["policy"] == "var"), None)
    rows = []
    for r in sorted(at_k, key=lambda r: r["rmse_mm_mean"]):
        row = {"policy": r["policy"], "RMSE mm": r["rmse_mm_mean"], "p95 mm": r["rmse_mm_p95"],
               "max dev mm": r["max_dev_mm_max"]}
        if var:
            row["/ plain VAR"] = r["rmse_mm_mean"] / var
        row["limit violations"] = r["violations"]
        row["peak accel rad/s2"] = r["peak_accel"]
        rows.append(row)
    return rows


def _reading_notes(summary: list[dict[str, Any]]) -> list[str]:
    """One sentence for each number of the controlled tables that looks wrong and is not."""
    def at(policy: str) -> dict[int, dict[str, Any]]:
        return {r["burst_len"]: r for r in summary if r["policy"] == policy}

    hold, var, notes = at("hold"), at("var"), []
    if hold and any(r["violations"] for r in hold.values()):
        notes.append("Hold has limit violations and a large peak acceleration although it "
                     "never moves during a burst: the first real command after the burst jumps "
                     "the arm from the held pose to where the operator now is.")
    arm_peaks = {round(r["arm_peak_accel"], 9) for r in summary
                 if np.isfinite(r.get("arm_peak_accel", np.nan))}
    if len(arm_peaks) == 1:
        notes.append(f"The arm's peak acceleration is {arm_peaks.pop():g} rad/s^2 for every "
                     "policy: the servo model's acceleration limit, which the simulated arm "
                     "reaches in every run; the command's own peak is the column before.")
    ma = at("ma")
    if ma and hold and all(ma[k]["rmse_mm_mean"] > hold[k]["rmse_mm_mean"] for k in hold
                           if k in ma):
        notes.append("MA is worse than Hold: the mean of the last R commands lags about "
                     "(R - 1) / 2 periods behind a moving arm, further than the last command.")
    auto = at("var+auto")
    if auto and var and all(auto[k]["rmse_mm_mean"] > var[k]["rmse_mm_mean"] for k in var
                            if k in auto):
        notes.append("var+auto is above plain VAR here: on these short, spaced bursts VAR "
                     "never diverges, so its fade and limits cost a little; they are what keeps "
                     "it bounded in the long runs of misses where plain VAR diverges (the "
                     "interference sweep).")
    def same(policy: str) -> list[int]:
        return sorted(k for k, r in at(policy).items() if k in var and math.isclose(
            r["rmse_mm_mean"], var[k]["rmse_mm_mean"], rel_tol=1e-9, abs_tol=1e-12))

    if same("var+piggyback"):
        notes.append("var+piggyback equals var: every missed command of the controlled "
                     "experiment is lost, none arrives late, so no piggybacked forecast ever "
                     "reaches the robot.")
    faded = same("var+fade")
    if faded:
        notes.append(f"var+fade equals var at K = {', '.join(map(str, faded))}: the fade starts "
                     "only after more consecutive misses (fade.after) than those bursts have.")
    if not notes:
        return []
    return ["\nReading the tables:\n", *[f"- {n}" for n in notes], ""]


def _summary_text(summary: list[dict[str, Any]], accuracy: AccuracyResult) -> str:
    lines = ["Controlled losses: mean end-effector RMSE per run [mm]",
             markdown_table(_ratio_rows(summary), digits=3),
             "Forecast accuracy at each model's best R (end effector, mm)",
             markdown_table(accuracy_table(accuracy), digits=4)]
    return "\n".join(lines)


def _report_text(config: DemoConfig, meta: dict[str, Any], accuracy: AccuracyResult,
                 summary: list[dict[str, Any]], figures: dict[str, str], elapsed: float,
                 data_text: str, notes: list[str]) -> str:
    a, c = config.accuracy, config.controlled
    parts = [
        "# foreco demo report\n",
        f"foreco {meta['foreco_version']} · numpy {meta['numpy_version']} · Python "
        f"{meta['python']} · config hash `{meta['config_hash']}` · seed {config.data.seed} · "
        f"{meta['created_utc']} · {elapsed:.1f} s\n",
        "## Data\n",
        data_text + "\n",
        *([f"- {n}" for n in notes] + [""] if notes else []),
        "## Controlled losses\n",
        f"{c.runs} runs of up to {c.run_duration_s:.0f} s per burst length, up to "
        f"{c.bursts_per_run} bursts "
        f"of exactly K consecutive lost commands per run, each followed by at least "
        f"{c.min_gap} delivered commands, random windows of the whole "
        f"test data (each inside one segment); every policy sees the same runs. Deadline: "
        f"{'one period' if c.deadline_s is None else f'{c.deadline_s * 1e3:.1f} ms'}.\n",
        "Mean end-effector RMSE per run [mm]:\n",
        markdown_table(_ratio_rows(summary), digits=3),
        "\nAll statistics per burst length and policy:\n",
        markdown_table(summary, digits=3),
        f"\n### Forecasters and policies at K = {max(c.burst_lengths)}\n",
        f"Sorted by mean RMSE. Limit violations count slots whose command breaks "
        f"{config.robot}'s " + ("position or velocity limits (URDF) or the 5 rad/s^2 "
                                "acceleration limit" if config.recording is None else
                                "position, velocity or acceleration limits (URDF, widened "
                                "to the recording's own envelope)")
        + ", as finite differences at the command period; peak accel is the largest such "
        "acceleration.\n",
        markdown_table(_policy_rows(summary, max(c.burst_lengths)), digits=3),
        *_reading_notes(summary),
    ]
    if "controlled" in figures:
        parts += [f"\n![controlled]({figures['controlled']})\n",
                  f"![burst]({figures['burst']})\n",
                  "The trajectory figure shows the run and burst with the largest Hold "
                  "deviation among the longest-burst runs.\n"]
    parts += [
        "## Forecast accuracy\n",
        f"{len(a.lags)} values of R ({min(a.lags)}..{max(a.lags)}), windows 1..{a.max_horizon}, "
        f"{a.n_origins} random origins; RMSE over all commands of the window; best R = lowest "
        "mean end-effector RMSE over the windows.\n",
        markdown_table(accuracy_table(accuracy), digits=4),
    ]
    if "accuracy" in figures:
        parts.append(f"\n![accuracy]({figures['accuracy']})\n")
    parts += ["## Config\n", "```json", json.dumps(meta["config"], indent=2), "```\n"]
    return "\n".join(parts)


def _write_json(path: Path, meta: dict[str, Any], accuracy: AccuracyResult,
                controlled: ControlledResult, summary: list[dict[str, Any]]) -> None:
    payload = {
        **meta,
        "accuracy": {
            "best_lags": accuracy.best_lags,
            "rmse_mm": {f"{m}|R={r}": v.tolist() for (m, r), v in accuracy.rmse_mm.items()},
            "rmse_rad": {f"{m}|R={r}": v.tolist() for (m, r), v in accuracy.rmse_rad.items()},
        },
        "controlled": {"summary": summary, "rows": controlled.rows},
    }
    atomic_write_text(path, json.dumps(payload, indent=1))
