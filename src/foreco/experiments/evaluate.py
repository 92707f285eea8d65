"""``foreco evaluate DATA``: the one command a user runs on their own recording.

1. Load every segment of the recording (its own period unless ``period_s`` resamples) and split
   it by segment: the first ``alpha`` share of commands trains, the rest tests; the last
   ``validation`` share of the training segments chooses each model's R.
2. Forecast accuracy: every forecaster at every R of the grid, fitted on the training segments
   without the validation ones and scored on those; each model keeps its best R, is refitted
   on all training segments and scored on the test segments (windows 1..``max_horizon``).
3. Controlled bursts of K = 5, 10, 25 consecutive losses at the data's period on the test
   segments, and the 802.11 model at a few interference levels (``wifi_robots`` x ``wifi_t_if_ms`` x ``wifi_p_if``); every
   forecaster and every policy variant, against Hold (the stock robot).
4. The recommendation: the variant with the lowest error over all scenarios among those that
   are never worse than Hold in any scenario and break the limits no more often than Hold;
   Hold itself when none is. Its model file is written beside the report, ready for
   ``foreco agent --model-file``, with the ``--policy`` table to pass.
5. ``report.md``, ``results.json`` (every number, config, seed, version and config hash) and
   PNG figures in ``<output_dir>/evaluate-<timestamp>/``; ``sweep=True`` also runs the
   interference sweep on the test segments (``sweep/``).
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from foreco.errors import ConfigError
from foreco.experiments.accuracy import (AccuracyConfig, AccuracyResult, build_model,
                                         run_accuracy)
from foreco.experiments.controlled import (ControlledConfig, run_controlled,
                                           summarise_controlled)
from foreco.experiments.evaluate_report import mean_rmse_by  # re-exported here

#: policy switch sets tried on top of the chosen forecasters
SWITCH_SETS = ("auto", "fade", "limits", "fade+limits", "fade+limits+rejoin", "resync",
               "piggyback")
#: switch sets that need an optional library (ruckig for rejoin)
_NEEDS = {"rejoin": "ruckig", "es": "statsmodels", "seq2seq": "torch"}


@dataclass(frozen=True)
class EvaluateConfig:
    """Everything ``foreco evaluate`` does (``--config FILE.toml`` sets any field)."""

    data: str = ""
    period_s: float | None = None
    pauses: str = "split"
    robot: str = "niryo_one"
    alpha: float = 0.8
    validation: float = 0.25
    models: tuple[str, ...] = ("hold", "ma", "var", "cv", "kalman", "es", "online_var")
    lags: tuple[int, ...] = (1, 2, 3, 5, 8, 10, 15, 20)
    max_horizon: int = 25
    n_origins: int = 2000
    burst_lengths: tuple[int, ...] = (5, 10, 25)
    runs: int = 40
    bursts_per_run: int = 3
    #: the 802.11 levels: every (robots, t_if, p_if) of these grids, through the sweep's cells
    wifi_robots: tuple[int, ...] = (25,)
    wifi_t_if_ms: tuple[float, ...] = (10.0,)
    wifi_p_if: tuple[float, ...] = (0.1, 0.3, 0.6, 0.9)
    wifi_repetitions: int = 10
    queue_size: int = 10
    deadline_s: float | None = None
    seed: int = 0
    output_dir: str = "results"
    figures: bool = True
    #: set by the quick preset: the report says its recommendation rests on a small sample
    quick: bool = False
    sweep: bool = False
    #: also run VAR trained on the synthetic experienced operator (at the data's period) on the
    #: test segments, as ``var@synthetic``: what the built-in data is worth for this operator
    synthetic_baseline: bool = True
    #: commands of that synthetic operator (built at 20 ms, cached, then resampled)
    synthetic_commands: int = 187_109
    #: repetitions per cell of the full sweep (``sweep = true``): the default grid's 300 cells
    sweep_repetitions: int = 3

    def __post_init__(self) -> None:
        from foreco.data.recording import PAUSE_RULES

        if not isinstance(self.data, str) or not self.data:
            raise ConfigError(f"evaluate.data must be a file or folder, got {self.data!r}")
        if self.pauses not in PAUSE_RULES:
            raise ConfigError(f"evaluate.pauses must be one of {PAUSE_RULES}, "
                              f"got {self.pauses!r}")
        for name in ("alpha", "validation"):
            value = getattr(self, name)
            if isinstance(value, bool) or not 0.0 < float(value) < 1.0:
                raise ConfigError(f"evaluate.{name} must be in (0, 1), got {value!r}")
        if "hold" not in self.models:
            raise ConfigError("evaluate.models must include 'hold' (the baseline every "
                              "result is compared with)")
        for name in ("runs", "wifi_repetitions", "n_origins", "max_horizon", "queue_size",
                     "bursts_per_run", "sweep_repetitions"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"evaluate.{name} must be an int >= 1, got {value!r}")
        self.wifi_spec()                          # the sweep checks the grid's values
        AccuracyConfig(models=self.models, lags=self.lags, max_horizon=self.max_horizon)


    def wifi_spec(self) -> Any:
        """The :class:`~foreco.experiments.sweep.SweepSpec` of the 802.11 levels."""
        from foreco.experiments.sweep import SweepSpec

        try:
            return SweepSpec(robots=tuple(self.wifi_robots),
                             t_if_s=tuple(t / 1e3 for t in self.wifi_t_if_ms),
                             p_if=tuple(self.wifi_p_if), repetitions=self.wifi_repetitions,
                             queue_size=self.queue_size, deadline_s=self.deadline_s,
                             seed=self.seed)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"evaluate.wifi_*: {exc}") from None


def quick_config(base: EvaluateConfig) -> EvaluateConfig:
    """A preset of seconds: fewer lags, runs and origins, the mildest and the worst 802.11
    level only; for a first look, not for a deployment decision (the report says so)."""
    levels = tuple(dict.fromkeys((min(base.wifi_p_if), max(base.wifi_p_if))))
    return dataclasses.replace(
        base, models=tuple(m for m in base.models if m != "es"), lags=(2, 5, 10),
        n_origins=400, runs=8, wifi_p_if=levels, wifi_repetitions=3, quick=True)


# -- stages ---------------------------------------------------------------------------------
@dataclass
class Evaluation:
    """What the stages produced (the report and results.json are made from it)."""

    config: EvaluateConfig
    summary: dict[str, Any]
    notes: list[str]
    validation: AccuracyResult | None = None
    accuracy: AccuracyResult | None = None
    controlled: list[dict[str, Any]] = field(default_factory=list)
    wifi: list[dict[str, Any]] = field(default_factory=list)
    scores: list[dict[str, Any]] = field(default_factory=list)
    recommended: str = "hold"
    figures: dict[str, str] = field(default_factory=dict)
    synthetic_accuracy: AccuracyResult | None = None


def _available(name: str) -> bool:
    import importlib.util

    need = _NEEDS.get(name)
    return need is None or importlib.util.find_spec(need) is not None


def variant_labels(models: Sequence[str], best: str) -> tuple[str, ...]:
    """Every forecaster plain, and every switch set on VAR and on the best forecaster."""
    labels = list(models)
    for base in dict.fromkeys(m for m in ("var", best) if m in models and m != "hold"):
        for switches in SWITCH_SETS:
            if all(_available(s) for s in switches.split("+")):
                labels.append(f"{base}+{switches}")
    return tuple(dict.fromkeys(labels))


def wifi_rows(config: EvaluateConfig, test: Sequence[Any], variants: dict[str, Any],
              robot: Any, limits: Any, show_progress: bool = True
              ) -> tuple[list[dict[str, Any]], list[str]]:
    """Every variant under the 802.11 model at each level (the sweep's cells, in memory).

    Returns the sweep's rows with a ``level`` label added, and the sweep's notes.
    """
    from foreco.experiments.sweep import sweep_in_memory

    result = sweep_in_memory(config.wifi_spec(), list(test), variants, robot, limits,
                             show_progress=show_progress)
    rows = []
    for row in result.rows:
        level = (f"wifi {row['robots']} robots, p_if {row['p_if']:g}, "
                 f"t_if {row['t_if_s'] * 1e3:g} ms")
        rows.append({**row, "level": level, "missed_share": 1.0 - row["on_time_fraction"]})
    return rows, list(result.notes)


def score_variants(controlled_summary: list[dict[str, Any]], wifi: list[dict[str, Any]]
                   ) -> tuple[list[dict[str, Any]], str]:
    """Each variant's error over Hold's per scenario, and the recommended variant.

    Eligible: mean RMSE no larger than Hold's in every scenario (1e-9 relative slack for
    floating point) and no more limit violations than Hold. Among those, the lowest geometric
    mean of the ratios wins; Hold when nothing else is eligible.
    """
    scenarios: dict[str, dict[str, float]] = {}
    violations: dict[str, int] = {}
    for r in controlled_summary:
        scenarios.setdefault(f"K={r['burst_len']}", {})[r["policy"]] = r["rmse_mm_mean"]
        violations[r["policy"]] = violations.get(r["policy"], 0) + int(r["violations"])
    for (level, policy), value in mean_rmse_by(wifi, "level").items():
        scenarios.setdefault(level, {})[policy] = value
    for r in wifi:
        violations[r["policy"]] = violations.get(r["policy"], 0) + int(r.get("limit_violations", 0))
    policies = list(dict.fromkeys(p for s in scenarios.values() for p in s))
    rows = []
    for policy in policies:
        ratios = {}
        for name, by_policy in scenarios.items():
            hold = by_policy["hold"]
            ratios[name] = by_policy[policy] / hold if hold > 0 else 1.0
        worst = max(ratios.values())
        rows.append({"policy": policy, **{f"{k} /hold": v for k, v in ratios.items()},
                     "geomean /hold": float(np.exp(np.mean(np.log(np.maximum(
                         list(ratios.values()), 1e-12))))),
                     "worst /hold": worst, "violations": violations.get(policy, 0),
                     "eligible": bool(worst <= 1.0 + 1e-9
                                      and violations.get(policy, 0) <= violations.get("hold", 0))})
    rows.sort(key=lambda r: r["geomean /hold"])
    eligible = [r for r in rows if r["eligible"] and r["policy"] != "hold"]
    return rows, (eligible[0]["policy"] if eligible else "hold")


#: the label of VAR trained on the synthetic operator
SYNTHETIC_LABEL = "var@synthetic"


def _synthetic_baseline(config: EvaluateConfig, robot: Any, test: list[Any], fk: Any,
                        lags: int, show_progress: bool):
    """VAR(lags) fitted on the synthetic experienced operator at the data's period, its
    accuracy on the test segments, and a note; None when it cannot apply (not 6 joints)."""
    from foreco.experiments.datasets import DatasetConfig, operator_at_period
    from foreco.experiments.variants import Variant

    if not config.synthetic_baseline or test[0].n_joints != 6:
        return None
    data = DatasetConfig(n_commands=config.synthetic_commands, seed=config.seed)
    operator, note = operator_at_period("experienced", data, test[0].period_s)
    train = operator.split(config.alpha)[0]
    model = build_model("var", lags).fit(train)
    cfg = AccuracyConfig(models=("var",), lags=(lags,), model_lags={},
                         max_horizon=config.max_horizon, n_origins=config.n_origins,
                         seed=config.seed)
    accuracy = run_accuracy(train, test, fk, cfg, show_progress)
    text = (f"{SYNTHETIC_LABEL}: VAR({lags}) trained on the first {config.alpha:.0%} of the "
            f"synthetic experienced operator ({len(train):,} commands"
            + (f"; {note}" if note else "") + "), run on this recording's test segments")
    return Variant(model), accuracy, text


def _fit_all(labels: Sequence[str], train: list[Any], best: dict[str, int], robot: Any,
             options: dict[str, Any] | None) -> dict[str, Any]:
    from foreco.experiments.variants import build_variants, calibration_split

    default = best.get("var", 5)
    return build_variants(tuple(labels), lambda name: build_model(
        name, best.get(name, default)).fit(train), robot, options,
        validation=calibration_split(train))


def _fit_notes(variants: dict[str, Any]) -> list[str]:
    """What each distinct fitted model left out of the training segments (fit_summary_)."""
    out, seen = [], set()
    for label, variant in variants.items():
        model = variant.forecaster
        summary = getattr(model, "fit_summary_", None)
        if id(model) in seen or summary is None or not (summary.left_out or summary.note):
            continue
        seen.add(id(model))
        out.append(f"fit of {model!r}: {summary.describe()}")
    return out


def run_evaluate(config: EvaluateConfig, show_progress: bool = True, out=None) -> Path:
    """Run every stage (module docstring) and return the path of ``report.md``."""
    from foreco.data.recording import describe_recording, load_recording, recording_summary, \
        split_segments
    from foreco.experiments.demo import provenance
    from foreco.experiments.evaluate_report import write_outputs
    from foreco.recovery.policy import JointLimits
    from foreco.robot import load_robot

    out = sys.stdout if out is None else out
    started = time.perf_counter()
    output_root = Path(config.output_dir)
    run_dir = _claim_run_dir(output_root)       # fails before any work if not writable
    segments = load_recording(config.data, period_s=config.period_s, pauses=config.pauses)
    notes: list[str] = []
    robot = load_robot(config.robot)
    segments = robot.map_recording(segments)      # the robot's joints from here on
    fk = robot.forward_kinematics
    train, test = split_segments(segments, config.alpha)
    fit_part, val_part = split_segments(train, 1.0 - config.validation)
    summary = {"recording": recording_summary(segments), "text": describe_recording(segments),
               "train": recording_summary(train), "test": recording_summary(test),
               "fit": recording_summary(fit_part), "validation": recording_summary(val_part)}
    print(f"evaluate: {summary['text']}; train {len(train)} segments, test {len(test)}",
          file=out)
    models = tuple(m for m in config.models if _available(m))
    skipped = sorted(set(config.models) - set(models))
    if skipped:
        notes.append(f"models {skipped} left out: their optional library is not installed "
                     f"({', '.join(_NEEDS[m] for m in skipped)})")
    acc_cfg = AccuracyConfig(models=models, lags=config.lags, max_horizon=config.max_horizon,
                             n_origins=config.n_origins, seed=config.seed)
    validation = run_accuracy(fit_part, val_part, fk, acc_cfg, show_progress)
    best = dict(validation.best_lags)
    test_cfg = dataclasses.replace(acc_cfg, model_lags={m: (r,) for m, r in best.items()})
    accuracy = run_accuracy(train, test, fk, test_cfg, show_progress)
    # chosen on the validation segments, like R: the test segments only score
    best_model = min((m for m in models if m != "hold"),
                     key=lambda m: float(validation.best_curve(m).mean()), default="var")
    notes += [f"accuracy (validation): {n}" for n in getattr(validation, "notes", ())]
    notes += [f"accuracy (test): {n}" for n in getattr(accuracy, "notes", ())]
    limits = JointLimits.for_data(robot, segments)
    options = {"limits": limits.to_mapping()} if hasattr(limits, "to_mapping") else None
    labels = variant_labels(models, best_model)
    variants = _fit_all(labels, train, best, robot, options)
    notes += _fit_notes(variants)
    synthetic = _synthetic_baseline(config, robot, test, fk, best.get("var", 5), show_progress)
    if synthetic is not None:
        variants[SYNTHETIC_LABEL], synthetic_accuracy, note = synthetic
        notes.append(note)
    else:
        synthetic_accuracy = None
    ctl_cfg = ControlledConfig(burst_lengths=config.burst_lengths, runs=config.runs,
                               bursts_per_run=config.bursts_per_run, seed=config.seed,
                               deadline_s=config.deadline_s)
    controlled = run_controlled(test, variants, fk, ctl_cfg, show_progress, limits=limits)
    notes += list(getattr(controlled, "notes", []))
    ctl_summary = summarise_controlled(controlled.rows)
    wifi, wifi_notes = wifi_rows(config, test, variants, robot, limits, show_progress)
    notes += wifi_notes
    scores, recommended = score_variants(ctl_summary, wifi)
    evaluation = Evaluation(config, summary, notes, validation, accuracy, ctl_summary, wifi,
                            scores, recommended, synthetic_accuracy=synthetic_accuracy)
    meta = provenance(config)
    elapsed = time.perf_counter() - started
    report = write_outputs(run_dir, evaluation, variants, test, fk, meta, elapsed,
                           controlled, limits)
    if config.sweep:
        folder = run_full_sweep(config, run_dir / "sweep", recommended, variants,
                                show_progress, out)
        check = sweep_check(folder, recommended)
        print(f"sweep: {check}", file=out)
        with open(report, "a", encoding="utf-8") as handle:     # the report is complete above
            handle.write(f"\n## Interference sweep\n\nThe default grid on the test segments "
                         f"with Hold, VAR and `{recommended}`: "
                         f"[sweep/report.md]({folder.name}/report.md). {check}\n")
    print(f"recommended: {recommended}; report: {report}  ({elapsed:.1f} s)", file=out)
    return report


def sweep_check(folder: Path, policy: str) -> str:
    """How often ``policy`` is worse than Hold over the sweep's cells (mean RMSE per cell)."""
    from foreco.experiments.sweep import load_results

    table = load_results(folder).to_pydict()
    means: dict[tuple[int, str], list[float]] = {}
    for cell, name, value in zip(table["cell_index"], table["policy"], table["rmse_mm"]):
        means.setdefault((int(cell), name), []).append(float(value))
    cells = sorted({c for c, _ in means})
    worse = []
    for c in cells:
        hold, mine = np.mean(means[(c, "hold")]), np.mean(means[(c, policy)])
        if mine > hold * (1.0 + 1e-9) + 1e-6:        # 1 nm: below it both are rounding
            worse.append(mine / hold if hold > 1e-6 else math.inf)
    if policy == "hold" or not worse:
        return f"`{policy}` is no worse than Hold in any of the {len(cells)} cells."
    finite = [w for w in worse if math.isfinite(w)]
    zero = len(worse) - len(finite)
    spread = (f", by up to x{max(finite):.2f} (median x{float(np.median(finite)):.2f})"
              if finite else "")
    return (f"`{policy}` is worse than Hold in {len(worse)} of the {len(cells)} cells{spread}"
            + (f"; in {zero} of them Hold's error is 0" if zero else "")
            + ": the scenarios above do not cover the whole grid.")


def run_full_sweep(config: EvaluateConfig, folder: Path, recommended: str,
                   variants: dict[str, Any], show_progress: bool, out) -> Path:
    """The default interference grid on the recording's test segments (same split, same
    period), with Hold, VAR and the recommended variant, their models the ones evaluated here
    (saved beside the sweep, which hashes them); resumable like every sweep."""
    from foreco.experiments.sweep import SweepSpec, run_sweep

    # the sweep builds its policies from labels; a model trained elsewhere (var@synthetic)
    # has no label there, so its sweep shows Hold and VAR only
    policies = tuple(dict.fromkeys(p for p in ("hold", "var", recommended) if "@" not in p))
    folder.mkdir(parents=True, exist_ok=True)
    models = tuple(str(variants[label].forecaster.save(folder / f"{label.split('+')[0]}.npz"))
                   for label in dict.fromkeys(p for p in policies if p != "hold"))
    spec = SweepSpec(repetitions=config.sweep_repetitions, policies=policies, models=models,
                     deadline_s=config.deadline_s, queue_size=config.queue_size,
                     seed=config.seed, alpha=config.alpha, period_s=config.period_s,
                     test_trajectory=config.data, train_trajectory=config.data,
                     pauses=config.pauses, robot=config.robot)
    return run_sweep(spec, folder, show_progress=show_progress, out=out)


def _claim_run_dir(root: Path) -> Path:
    """A new ``evaluate-<timestamp>`` folder under ``root`` (clear error if not writable)."""
    from datetime import datetime

    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    try:
        root.mkdir(parents=True, exist_ok=True)
        run_dir = root / f"evaluate-{stamp}"
        suffix = 1
        while run_dir.exists():
            run_dir = root / f"evaluate-{stamp}-{suffix}"
            suffix += 1
        run_dir.mkdir()
    except OSError as exc:
        raise ConfigError(f"output_dir {str(root)!r} is not a writable folder: "
                          f"{exc.strerror or exc}") from None
    return run_dir
