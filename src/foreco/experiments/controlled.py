"""The paper's controlled experiment: 30 s runs of the inexperienced operator with random
bursts of exactly K consecutive lost commands (K = 5, 10, 25), comparing policies.

Each run draws a random 30 s window of the test stream and ``bursts_per_run`` bursts (the
paper does not say how many bursts a run had; 5 per 30 s is our documented default), each
followed by at least ``min_gap`` delivered commands (default 50 = 1 s, more than any R in the
lag grid), so every burst starts from a history of real commands and the experiment measures
bursts of K, not merged bursts of 2K + 1. ``min_gap = 1`` only keeps bursts from touching.
Every policy sees the same windows and the same bursts (common random numbers), so
differences between policies are not sampling noise. Per-run seeds come from
``SeedSequence(seed).spawn``, so a run's numbers do not depend on the others.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from foreco.channel.losses import burst_losses
from foreco.data.trajectory import Trajectory
from foreco.errors import ConfigError
from foreco.experiments.metrics import joint_rmse_rad, max_deviation_mm, rmse_mm
from foreco.experiments.progress import progress_bar
from foreco.experiments.variants import Variant, as_variant, limit_violations
from foreco.forecast.base import Forecaster
from foreco.recovery.policy import JointLimits
from foreco.recovery.stream import Status


@dataclass(frozen=True)
class ControlledConfig:
    """Settings of the controlled experiment."""

    burst_lengths: tuple[int, ...] = (5, 10, 25)
    runs: int = 40
    run_duration_s: float = 30.0
    bursts_per_run: int = 5
    min_gap: int = 50  # delivered commands after each burst: 1 s, longer than any R in the grid
    seed: int = 0
    deadline_s: float | None = None  # None: one period (the paper's tau = 0)

    def __post_init__(self) -> None:
        if not self.burst_lengths or any(not isinstance(k, int) or k < 1
                                         for k in self.burst_lengths):
            raise ConfigError(f"controlled.burst_lengths must be ints >= 1, "
                              f"got {self.burst_lengths!r}")
        if not isinstance(self.runs, int) or self.runs < 1:
            raise ConfigError(f"controlled.runs must be an int >= 1, got {self.runs!r}")
        if not self.run_duration_s > 0:
            raise ConfigError(f"controlled.run_duration_s must be > 0, got {self.run_duration_s!r}")
        if not isinstance(self.min_gap, int) or self.min_gap < 1:
            raise ConfigError(f"controlled.min_gap must be an int >= 1, got {self.min_gap!r}")
        if not isinstance(self.bursts_per_run, int) or self.bursts_per_run < 1:
            raise ConfigError(f"controlled.bursts_per_run must be an int >= 1, "
                              f"got {self.bursts_per_run!r}")


@dataclass(frozen=True)
class ControlledRun:
    """One run: where it sat in the stream and which commands were lost."""

    burst_len: int
    run: int
    start: int
    delays_s: np.ndarray


def plan_runs(n_commands: int, n_run: int, config: ControlledConfig, margin: int) -> list[ControlledRun]:
    """Draw every run's window and bursts from per-run child seeds."""
    if n_commands < n_run:
        raise ConfigError(f"the test stream has {n_commands} commands; a "
                          f"{config.run_duration_s} s run needs {n_run}")
    children = np.random.SeedSequence(config.seed).spawn(len(config.burst_lengths) * config.runs)
    runs = []
    for b, k in enumerate(config.burst_lengths):
        for r in range(config.runs):
            rng = np.random.default_rng(children[b * config.runs + r])
            start = int(rng.integers(0, n_commands - n_run + 1))
            delays = burst_losses(n_run, k, config.bursts_per_run, rng, margin=margin,
                                  min_gap=config.min_gap)
            runs.append(ControlledRun(k, r, start, delays))
    return runs


@dataclass(frozen=True)
class ControlledResult:
    """Rows (one per burst length, run and policy) and the runs that produced them.

    Row keys: burst_len, run, start, policy, rmse_mm, max_dev_mm, joint_rmse_rad, lost,
    forecast, hold, stopped, rejoin, violations (slots outside the robot's position, velocity or
    acceleration limits), peak_accel (largest joint acceleration, rad/s^2).
    """

    config: ControlledConfig
    rows: list[dict[str, Any]]
    plans: list[ControlledRun]


def run_controlled(test: Trajectory, policies: dict[str, Forecaster | Variant],
                   forward_kinematics: Callable[[np.ndarray], np.ndarray],
                   config: ControlledConfig = ControlledConfig(),
                   show_progress: bool = True,
                   limits: JointLimits | None = None) -> ControlledResult:
    """Run every policy (a forecaster, or a :class:`Variant` with policy switches) on every
    planned run (see the module docstring); ``limits`` (default: the Niryo One's, 5 rad/s^2)
    are the ones violations are counted against."""
    variants = {name: as_variant(item) for name, item in policies.items()}
    limits = limits or JointLimits.from_robot()
    n_run = int(round(config.run_duration_s / test.period_s))
    margin = max(v.forecaster.history_length for v in variants.values())
    deadline = test.period_s if config.deadline_s is None else config.deadline_s
    rows = []
    plans = plan_runs(len(test), n_run, config, margin)
    for plan in progress_bar(plans, "controlled runs", show_progress):
        ideal_q = test.q[plan.start:plan.start + n_run]
        ideal_xyz = forward_kinematics(ideal_q)
        for name, variant in variants.items():
            result = variant.simulate(ideal_q, plan.delays_s, deadline, test.period_s)
            xyz = forward_kinematics(result.executed)
            accel = np.abs(np.diff(np.vstack([ideal_q[:1], ideal_q[:1], result.executed]), 2,
                                   axis=0)).max() / test.period_s ** 2
            rows.append({
                "burst_len": plan.burst_len, "run": plan.run, "start": plan.start,
                "policy": name,
                "rmse_mm": rmse_mm(ideal_xyz, xyz),
                "max_dev_mm": max_deviation_mm(ideal_xyz, xyz),
                "joint_rmse_rad": joint_rmse_rad(ideal_q, result.executed),
                "lost": int(np.isinf(plan.delays_s).sum()),
                "forecast": result.count(Status.FORECAST),
                "hold": result.count(Status.HOLD),
                "stopped": result.count(Status.STOPPED),
                "rejoin": result.count(Status.REJOIN),
                "violations": limit_violations(result.executed, ideal_q[0], limits,
                                               test.period_s),
                "peak_accel": float(accel),
            })
    return ControlledResult(config, rows, plans)


def summarise_controlled(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Mean and spread of RMSE and max deviation per (burst length, policy)."""
    out = []
    # burst lengths ascending, policies in the order they ran
    keys = sorted(dict.fromkeys((r["burst_len"], r["policy"]) for r in rows),
                  key=lambda kp: kp[0])
    for k, policy in keys:
        sel = [r for r in rows if r["burst_len"] == k and r["policy"] == policy]
        rmse = np.array([r["rmse_mm"] for r in sel])
        dev = np.array([r["max_dev_mm"] for r in sel])
        out.append({"burst_len": k, "policy": policy, "runs": len(sel),
                    "rmse_mm_mean": float(rmse.mean()),
                    "rmse_mm_median": float(np.median(rmse)),
                    "rmse_mm_std": float(rmse.std(ddof=1)) if len(sel) > 1 else 0.0,
                    "rmse_mm_p95": float(np.percentile(rmse, 95)),
                    "max_dev_mm_mean": float(dev.mean()), "max_dev_mm_max": float(dev.max()),
                    "violations": int(sum(r.get("violations", 0) for r in sel)),
                    "peak_accel": float(max(r.get("peak_accel", 0.0) for r in sel))})
    return out


def worst_run(result: "ControlledResult", burst_len: int, policy: str = "hold") -> ControlledRun:
    """The run of ``burst_len`` where ``policy`` deviated most (for the trajectory figure)."""
    candidates = [r for r in result.rows if r["burst_len"] == burst_len and r["policy"] == policy]
    if not candidates:
        raise ConfigError(f"no controlled run with burst_len={burst_len} and policy={policy!r}")
    worst = max(candidates, key=lambda r: r["max_dev_mm"])
    return next(p for p in result.plans if p.burst_len == burst_len and p.run == worst["run"])
