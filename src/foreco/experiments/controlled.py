"""The paper's controlled experiment: 30 s runs of the test operator with random bursts of
exactly K consecutive lost commands (K = 5, 10, 25), comparing policies.

The test data is a recording: one :class:`~foreco.data.Trajectory` or a list of segments
(episodes, runs between pauses) at one period, the period every run is simulated at. Each run
draws one window inside ONE segment (never across a join): the segment with probability
proportional to its length among the eligible ones, then the window's start uniformly inside
it. A run lasts ``run_duration_s`` (rounded to whole periods of the data), or the whole segment
when the segment is shorter.

Bursts are counted in commands: each run has ``bursts_per_run`` bursts of exactly K lost
commands (the paper does not say how many bursts a run had; 5 per 30 s is our documented
default), none in the first ``margin`` commands (the longest forecaster history R, so every
burst starts from real commands) and each followed by at least ``min_gap`` delivered
commands (default 50; the gap is in commands, not seconds, because what it protects is the R
commands of history a forecaster needs after a burst, and R is a count of commands), so the
experiment measures bursts of K, not merged bursts of 2K + 1. ``min_gap = 1`` only keeps bursts
from touching. A window too short for ``bursts_per_run`` bursts gets as many as fit; a segment
too short for one (``margin + K + min_gap`` commands) is left out of that K. Both are reported
in :attr:`ControlledResult.notes`, never silently: at 20 ms a 30 s run is 1,500 commands, at
150 ms it is 200, and a 16 s episode at 66.7 ms is 240.

Every policy sees the same windows and the same bursts (common random numbers), so
differences between policies are not sampling noise. Run ``r`` of burst length K draws from
its own child seed, ``SeedSequence(seed, spawn_key=(K, r))`` (:func:`run_seed`): keyed by the
burst length and the run, not by their position in the plan, so a run's window and bursts are
the same whichever other burst lengths are planned with it, in whatever order, and however many
runs the others have. (Until issue 14 the child was ``SeedSequence(seed).spawn(n)[b * runs +
r]``, indexed by the burst length's position ``b``: planning K = 25 alone or after K = 5 drew
different runs. Numbers from before that change differ for that reason alone.)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np

from foreco.channel.losses import burst_losses
from foreco.data.recording import as_segments, check_same_period
from foreco.data.trajectory import Trajectory
from foreco.errors import ConfigError
from foreco.experiments.metrics import arm_error, joint_rmse_rad, max_deviation_mm, rmse_mm
from foreco.progress import progress_bar
from foreco.experiments.variants import Variant, as_variant, path_violations
from foreco.forecast.base import Forecaster
from foreco.recovery.policy import JointLimits
from foreco.recovery.stream import Status


@dataclass(frozen=True)
class ControlledConfig:
    """Settings of the controlled experiment (see the module docstring).

    ``run_duration_s`` is in seconds (whole periods of the data); ``burst_lengths``,
    ``bursts_per_run`` and ``min_gap`` are in commands at any period.
    """

    burst_lengths: tuple[int, ...] = (5, 10, 25)
    runs: int = 40
    run_duration_s: float = 30.0
    bursts_per_run: int = 5
    min_gap: int = 50  # delivered commands after each burst: more than any R in the grid
    seed: int = 0
    deadline_s: float | None = None  # None: one period (the paper's tau = 0)

    def __post_init__(self) -> None:
        if not self.burst_lengths or any(not isinstance(k, int) or k < 1
                                         for k in self.burst_lengths):
            raise ConfigError(f"controlled.burst_lengths must be ints >= 1, "
                              f"got {self.burst_lengths!r}")
        if len(set(self.burst_lengths)) != len(self.burst_lengths):
            # a run's seed is keyed by (K, run): a repeated K would repeat its runs exactly
            raise ConfigError(f"controlled.burst_lengths must be distinct, "
                              f"got {self.burst_lengths!r}")
        if not isinstance(self.runs, int) or self.runs < 1:
            raise ConfigError(f"controlled.runs must be an int >= 1, got {self.runs!r}")
        if not 0 < self.run_duration_s < float("inf"):
            raise ConfigError(f"controlled.run_duration_s must be finite and > 0, "
                              f"got {self.run_duration_s!r}")
        if not isinstance(self.min_gap, int) or self.min_gap < 1:
            raise ConfigError(f"controlled.min_gap must be an int >= 1, got {self.min_gap!r}")
        if not isinstance(self.bursts_per_run, int) or self.bursts_per_run < 1:
            raise ConfigError(f"controlled.bursts_per_run must be an int >= 1, "
                              f"got {self.bursts_per_run!r}")
        if self.deadline_s is not None and not self.deadline_s >= 0:
            raise ConfigError(f"controlled.deadline_s must be >= 0, got {self.deadline_s!r}")


@dataclass(frozen=True)
class ControlledRun:
    """One run: where it sat in the recording and which commands were lost.

    ``start`` is the index of the run's first command inside segment ``segment``; the run is
    ``delays_s.size`` commands long and has ``n_bursts`` bursts of ``burst_len``.
    """

    burst_len: int
    run: int
    start: int
    delays_s: np.ndarray
    segment: int = 0
    n_bursts: int = 0

    @property
    def n_commands(self) -> int:
        """Length of the run in commands."""
        return int(self.delays_s.size)


def run_commands(config: ControlledConfig, period_s: float) -> int:
    """Commands in a full-length run: ``run_duration_s`` in whole periods (at least 1)."""
    return max(1, int(round(config.run_duration_s / period_s)))


def bursts_that_fit(n_commands: int, burst_len: int, wanted: int, margin: int,
                    min_gap: int) -> int:
    """The most bursts, up to ``wanted``, that ``n_commands`` hold (0 when none fits)."""
    return max(0, min(int(wanted), (int(n_commands) - int(margin)) // (burst_len + min_gap)))


def run_seed(seed: int, burst_len: int, run: int) -> np.random.SeedSequence:
    """The child seed of run ``run`` of burst length ``burst_len``: ``SeedSequence(seed,
    spawn_key=(burst_len, run))``, independent of the other burst lengths planned with it."""
    return np.random.SeedSequence(int(seed), spawn_key=(int(burst_len), int(run)))


def plan_controlled(lengths: int | Sequence[int], n_run: int, config: ControlledConfig,
                    margin: int) -> tuple[list[ControlledRun], tuple[str, ...]]:
    """Draw every run's segment, window and bursts from per-run child seeds
    (:func:`run_seed`: keyed by (K, run), so a run does not depend on the other K planned).

    Parameters
    ----------
    lengths : int or sequence of int
        Commands of each segment (an int: one segment).
    n_run : int
        Commands of a full-length run; a shorter segment's runs are the whole segment.
    margin : int
        Delivered commands before the first burst (the longest forecaster history).

    Returns
    -------
    plans : list of ControlledRun
        ``len(burst_lengths) * runs`` runs, burst lengths in config order.
    notes : tuple of str
        What was left out or shortened, per burst length (empty when nothing was).

    Raises
    ------
    ConfigError
        When no segment holds one burst of some K with its margin and gap.
    """
    sizes = np.atleast_1d(np.asarray(lengths, dtype=np.int64))
    if sizes.ndim != 1 or sizes.size == 0 or np.any(sizes < 1):
        raise ConfigError(f"'lengths' must be segment lengths >= 1, got {lengths!r}")
    if isinstance(n_run, bool) or int(n_run) < 1:
        raise ConfigError(f"'n_run' must be an int >= 1, got {n_run!r}")
    n_seg = sizes.size
    runs: list[ControlledRun] = []
    notes: list[str] = []
    for k in config.burst_lengths:
        window = np.minimum(sizes, n_run)
        fits = np.array([bursts_that_fit(w, k, config.bursts_per_run, margin, config.min_gap)
                         for w in window])
        eligible = np.flatnonzero(fits >= 1)
        if eligible.size == 0:
            need = margin + k + config.min_gap
            raise ConfigError(
                f"controlled: no segment holds a burst of {k} lost commands: a run needs at "
                f"least margin {margin} + {k} + min_gap {config.min_gap} = {need} commands, "
                f"the longest of the {n_seg} segment(s) has {int(sizes.max())}")
        left = n_seg - eligible.size
        if left:
            short = np.flatnonzero(fits < 1)
            notes.append(
                f"K={k}: {left} of {n_seg} segment(s) ({int(sizes[short].sum())} of "
                f"{int(sizes.sum())} commands) are shorter than margin {margin} + {k} + min_gap "
                f"{config.min_gap} = {margin + k + config.min_gap} commands and are left out")
        weights = sizes[eligible] / sizes[eligible].sum()
        shortened = fewer = 0
        for r in range(config.runs):
            rng = np.random.default_rng(run_seed(config.seed, k, r))
            seg = int(eligible[0]) if eligible.size == 1 else \
                int(eligible[rng.choice(eligible.size, p=weights)])
            n = int(window[seg])
            start = int(rng.integers(0, int(sizes[seg]) - n + 1))
            count = int(fits[seg])
            delays = burst_losses(n, k, count, rng, margin=margin, min_gap=config.min_gap)
            runs.append(ControlledRun(k, r, start, delays, seg, count))
            shortened += n < n_run
            fewer += count < config.bursts_per_run
        if shortened:
            notes.append(f"K={k}: {shortened} of {config.runs} runs lie in a segment shorter "
                         f"than {n_run} commands ({config.run_duration_s:g} s) and use the "
                         f"whole segment")
        if fewer:
            notes.append(f"K={k}: {fewer} of {config.runs} runs have room for fewer than "
                         f"{config.bursts_per_run} bursts (with margin {margin} and min_gap "
                         f"{config.min_gap}) and have as many as fit")
    return runs, tuple(notes)


def plan_runs(n_commands: int | Sequence[int], n_run: int, config: ControlledConfig,
              margin: int) -> list[ControlledRun]:
    """The runs of :func:`plan_controlled` (without its notes)."""
    return plan_controlled(n_commands, n_run, config, margin)[0]


@dataclass(frozen=True)
class ControlledResult:
    """Rows (one per burst length, run and policy), the runs that produced them, and notes.

    Row keys: burst_len, run, segment, start, n_commands, bursts, policy, rmse_mm, max_dev_mm,
    joint_rmse_rad, lost, forecast, hold, stopped, rejoin, violations (slots outside the
    robot's position, velocity or acceleration limits), peak_accel (largest joint acceleration
    of the executed commands, rad/s^2), and the arm error through the servo model
    (:mod:`foreco.robot.arm`): arm_rmse_mm, arm_max_dev_mm (the servo-driven arm's end
    effector against the arm following the sent commands), arm_peak_accel (the arm's largest
    joint acceleration) and command_peak_accel (the commands', = peak_accel).

    Attributes
    ----------
    notes : tuple of str
        Segments left out and runs shortened or with fewer bursts (see the module docstring).
    period_s : float
        The period every run was simulated at (the data's).
    n_segments : int
        Segments in the test recording.
    """

    config: ControlledConfig
    rows: list[dict[str, Any]]
    plans: list[ControlledRun]
    notes: tuple[str, ...] = ()
    period_s: float = 0.02
    n_segments: int = 1


def _kinematics(forward_kinematics: Any) -> tuple[Callable[[np.ndarray], np.ndarray], Any]:
    """``(fk, robot or None)`` from a callable or an object with ``forward_kinematics``."""
    if callable(getattr(forward_kinematics, "forward_kinematics", None)):
        return forward_kinematics.forward_kinematics, forward_kinematics
    if not callable(forward_kinematics):
        raise ConfigError(f"'forward_kinematics' must be a callable (N, d) -> (N, 3) or a "
                          f"robot model, got {type(forward_kinematics).__name__}")
    return forward_kinematics, None


def _history(q: np.ndarray, start: int) -> np.ndarray:
    """The two commands the arm executed before a run starting at ``start`` (shape (2, d)):
    the recording's own, or the first pose repeated where the segment begins (at rest)."""
    rows = q[max(start - 2, 0):start]
    first = q[max(start - 2, 0):max(start - 2, 0) + 1]
    return np.vstack([np.repeat(first, 2 - len(rows), axis=0), rows])


def run_controlled(test: Trajectory | Sequence[Trajectory],
                   policies: dict[str, Forecaster | Variant],
                   forward_kinematics: Any,
                   config: ControlledConfig = ControlledConfig(),
                   show_progress: bool = True,
                   limits: JointLimits | None = None, *,
                   workers: int = 1) -> ControlledResult:
    """Run every policy on every planned run (see the module docstring).

    Parameters
    ----------
    test : Trajectory or list of Trajectory
        The test recording, one or more segments at one period (the experiment's period).
    policies : dict of str to Forecaster or Variant
        Fitted forecasters, or :class:`Variant` (forecaster + policy switches), by label.
    forward_kinematics : callable or robot
        ``(N, d) -> (N, 3)`` end-effector positions in metres, or a robot model
        (:func:`foreco.robot.load_robot`), whose forward kinematics and limits are used.
    limits : JointLimits, optional
        The limits violations are counted against (default: the robot's, or the Niryo One's
        when ``forward_kinematics`` is a plain callable).
    workers : int
        Processes the runs are spread over (:func:`foreco.experiments.accuracy.fork_map`; 1:
        in this process). A run's rows do not depend on where it ran (an online forecaster
        starts every run from its fitted state), so neither does the result.
    """
    segments = as_segments(test, "test")
    period = check_same_period(segments, "test")
    fk, robot = _kinematics(forward_kinematics)
    variants = {name: as_variant(item) for name, item in policies.items()}
    if not variants:
        raise ConfigError("'policies' is empty")
    if limits is None:
        limits = JointLimits.from_robot(robot) if robot is not None else JointLimits.from_robot()
    d = segments[0].n_joints
    if limits.n_joints != d:
        raise ConfigError(f"the limits are for {limits.n_joints} joints but the test recording "
                          f"has {d} ({', '.join(segments[0].joint_names)})")
    n_run = run_commands(config, period)
    margin = max(v.forecaster.history_length for v in variants.values())
    deadline = period if config.deadline_s is None else config.deadline_s
    plans, notes = plan_controlled([len(s) for s in segments], n_run, config, margin)
    arm = _ReferenceArms(segments, robot, fk, limits, period)
    if workers != 1:   # build the reference arms once, here, for every worker to inherit
        for seg in sorted({plan.segment for plan in plans}):
            arm.build(seg)
    from foreco.experiments.accuracy import fork_map

    _STATE.update(plans=plans, segments=segments, variants=variants, fk=fk, limits=limits,
                  deadline=deadline, period=period, arm=arm)
    per_plan: list[list[dict[str, Any]]] = [[] for _ in plans]
    todo = list(range(len(plans)))
    try:
        if workers != 1 and plans:   # the first run here: it compiles (or loads) the kernels
            per_plan[0] = _plan_rows(0)   # the workers then inherit instead of each compiling
            todo = todo[1:]
        for k, plan_rows in progress_bar(fork_map(_plan_rows, todo, workers),
                                         "controlled runs", show_progress, total=len(todo)):
            per_plan[todo[k]] = plan_rows
    finally:
        _STATE.clear()
    rows = [row for plan_rows in per_plan for row in plan_rows]
    return ControlledResult(config, rows, plans, notes, period, len(segments))


#: the running controlled experiment, inherited by the forked workers of ``run_controlled``
_STATE: dict[str, Any] = {}


def _plan_rows(index: int) -> list[dict[str, Any]]:
    """The rows of planned run ``index`` of the running experiment, one per policy."""
    s = _STATE
    plan, fk, period, limits = s["plans"][index], s["fk"], s["period"], s["limits"]
    seg_q = s["segments"][plan.segment].q
    ideal_q = seg_q[plan.start:plan.start + plan.n_commands]
    before = _history(seg_q, plan.start)
    ideal_xyz = fk(ideal_q)
    rows = []
    for name, variant in s["variants"].items():
        result = variant.simulate(ideal_q, plan.delays_s, s["deadline"], period)
        xyz = fk(result.executed)
        path = np.vstack([before, result.executed])
        accel = np.abs(np.diff(path, 2, axis=0)).max() / period ** 2
        rows.append({
            "burst_len": plan.burst_len, "run": plan.run, "segment": plan.segment,
            "start": plan.start, "n_commands": plan.n_commands, "bursts": plan.n_bursts,
            "policy": name,
            "rmse_mm": rmse_mm(ideal_xyz, xyz),
            "max_dev_mm": max_deviation_mm(ideal_xyz, xyz),
            "joint_rmse_rad": joint_rmse_rad(ideal_q, result.executed),
            "lost": int(np.isinf(plan.delays_s).sum()),
            "forecast": result.count(Status.FORECAST),
            "hold": result.count(Status.HOLD),
            "stopped": result.count(Status.STOPPED),
            "rejoin": result.count(Status.REJOIN),
            "violations": path_violations(path, limits, period),
            "peak_accel": float(accel),
            **s["arm"].error(plan, result.executed),
        })
    return rows


class _ReferenceArms:
    """The servo-driven arm following each segment's sent commands, built on first use and
    shared by every run and policy in that segment (:class:`foreco.robot.arm.ReferenceArm`)."""

    def __init__(self, segments: Sequence[Trajectory], robot: Any, fk: Any,
                 limits: JointLimits, period: float) -> None:
        from foreco.robot.arm import arm_servo_config

        self.segments = segments
        self.fk = fk
        lower, upper, velocity, _ = limits.arrays()
        # the servo's velocity limits are the robot's URDF ones (the limits' for a bare FK);
        # a diverged forecast is executed clipped into the position limits of the experiment
        self.config = (arm_servo_config(robot, period, segments[0].n_joints) if robot is not None
                       else arm_servo_config(period_s=period, max_velocity=velocity))
        self.clip = (lower, upper)
        self.arms: dict[int, Any] = {}

    def build(self, segment: int) -> Any:
        """The reference arm of ``segment`` (built on first use)."""
        from foreco.robot.arm import ReferenceArm

        if segment not in self.arms:
            self.arms[segment] = ReferenceArm.from_commands(
                self.segments[segment].q, config=self.config, forward_kinematics=self.fk)
        return self.arms[segment]

    def error(self, plan: ControlledRun, executed: np.ndarray) -> dict[str, float]:
        return arm_error([(self.build(plan.segment), executed, plan.start)], clip=self.clip)


def summarise_controlled(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Mean and spread of RMSE and max deviation per (burst length, policy), and the arm
    error's (mean arm RMSE, largest arm deviation and peak accelerations)."""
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
                    "peak_accel": float(max(r.get("peak_accel", 0.0) for r in sel)),
                    **_arm_summary(sel)})
    return out


def _arm_summary(sel: list[dict[str, Any]]) -> dict[str, float]:
    """Mean arm RMSE, largest arm deviation, peak arm and command accelerations of ``sel``
    (NaN where the rows have no arm error)."""
    def values(key: str) -> np.ndarray:
        return np.array([r.get(key, np.nan) for r in sel], dtype=float)

    out = {"arm_rmse_mm_mean": float(np.mean(values("arm_rmse_mm")))}
    for key, name in (("arm_max_dev_mm", "arm_max_dev_mm_max"),
                      ("arm_peak_accel", "arm_peak_accel"),
                      ("command_peak_accel", "command_peak_accel")):
        out[name] = float(np.max(values(key)))
    return out


def worst_run(result: "ControlledResult", burst_len: int, policy: str = "hold") -> ControlledRun:
    """The run of ``burst_len`` where ``policy`` deviated most (for the trajectory figure)."""
    candidates = [r for r in result.rows if r["burst_len"] == burst_len and r["policy"] == policy]
    if not candidates:
        raise ConfigError(f"no controlled run with burst_len={burst_len} and policy={policy!r}")
    worst = max(candidates, key=lambda r: r["max_dev_mm"])
    return next(p for p in result.plans if p.burst_len == burst_len and p.run == worst["run"])
