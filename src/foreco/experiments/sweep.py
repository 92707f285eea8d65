"""The interference sweep: the paper's heatmaps of end-effector RMSE over interference
duration x probability, for several robot counts and policies.

A sweep is a grid of CELLS ``(robots, t_if_s, p_if)``. Each cell solves the 802.11 model once
and runs ``repetitions`` simulations over the test trajectory; every repetition draws one
delay sequence from the AP queue and replays it through every policy (common random numbers,
so policy differences are not sampling noise). One cell is one task: tasks carry only the spec
and the cell's indices, so the same :func:`run_cell` runs in-process, on local processes
(:class:`LocalExecutor`) or on a Dask cluster (any object with ``.map(fn, tasks)``).

Reproducibility: run ``k`` of the sweep (``k = cell_index * repetitions + repetition``) gets
``SeedSequence(seed).spawn(total_runs)[k]``, so a cell's numbers do not depend on how the
sweep is split, ordered or resumed.

Results (:mod:`foreco.experiments.sweep_store`): ``output_dir/spec.json`` and one Parquet file
per finished cell under ``output_dir/chunks/cell-XXXX.parquet``, written atomically. Rerunning the same spec into the
same folder skips finished cells (a killed sweep loses at most the cells in flight); a
different spec into the same folder raises :class:`ConfigError`.

Data: the test data is a recording (``test_trajectory``, any file or LeRobot folder
:func:`foreco.data.load_recording` reads, split into segments at its pauses; default the
synthetic inexperienced operator) and the policies are trained on ``train_trajectory`` (default
the synthetic experienced operator; the same file as the test one is split by segment at
``alpha``). Every segment of the test recording is used, at the recording's own period: the
802.11 model, the AP queue, the deadline and the policies all run at it (``period_s``
resamples every recording to another period, explicitly). A repetition draws ONE delay
sequence over the test segments laid end to end (the channel runs on; the pauses between
segments are not simulated) and the recovery runs inside each segment, restarting at each
segment's first command, never across a join; a run's metrics are over all its commands.
``output_dir/data.json`` and the report say which segments were used and anything left out.

Recorded delays: with ``delay_traces`` (a folder whose ``manifest.json`` maps every cell to a
send/receive trace, :func:`foreco.channel.trace.write_trace_manifest`) a repetition replays its
cell's trace from a random start drawn from the run's seed instead of drawing from the model
and the queue; everything after the delays is the same. Every trace is checked (there, loads,
recorded at the sweep's period) before any work.

Joint limits: the recovery core forecasts without bounds, and VAR's recursive forecast can
diverge over bursts of hundreds of misses (mostly jammed cells); the arm executes the command
clipped into its joint limits, and ``clipped_fraction`` reports how often that was needed.

Speed: the executed trajectory equals the ideal one except at missed slots, so the forward
kinematics of the ideal trajectory is computed once per process and only missed rows are
pushed through the kinematics: ``rmse = sqrt(sum_missed |p_exec - p_ideal|^2 / T)``.

Arm error: next to the command error each row has ``arm_rmse_mm``, ``arm_max_dev_mm``,
``arm_peak_accel`` and ``command_peak_accel`` (:mod:`foreco.robot.arm`): the servo-driven arm
executing the commands against the arm following the sent ones. The reference arm of every
test segment is computed once per process (:attr:`SweepContext.arms`) and shared by every cell,
repetition and policy; a run integrates the servo only in the windows where it leaves it.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from foreco.errors import ConfigError
# the executor, re-exported: ``sweep.LocalExecutor`` as before
from foreco.experiments.local_executor import LocalExecutor  # noqa: F401
from foreco.experiments.metrics import arm_error, longest_run
from foreco.experiments.sweep_data import SYNTHETIC_PERIOD_S, describe_data
# the spec, re-exported: ``sweep.SweepSpec``, ``sweep.spec_hash`` etc. as before
from foreco.experiments.sweep_spec import (DEFAULT_LAGS, SweepSpec, _variant_model,  # noqa: F401
                                           cell_trace, check_delay_traces, quick_spec,
                                           run_index, run_seed_sequence, spec_hash, spec_json,
                                           sweep_data)
# the results store, re-exported: ``sweep.load_results(folder)`` etc. as before
from foreco.experiments.sweep_store import (SPEC_METADATA_KEY, chunk_path,  # noqa: F401
                                            load_results, load_spec, pending_cells,
                                            prepare_output, require_pyarrow, write_chunk)


# ---------------------------------------------------------------------------------------------
# worker context: built once per process, keyed by spec hash
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SweepContext:
    """What every task needs: the test segments, fitted policies, ideal FK, the period.

    ``q`` holds the test segments end to end and ``bounds`` their edges (``q[bounds[k]:
    bounds[k + 1]]`` is segment k); every policy runs inside each segment.
    """

    q: np.ndarray  # (T, d) test commands, segments end to end
    ideal_xyz: np.ndarray  # (T, 3) end-effector positions of q, metres
    policies: dict[str, Any]
    forward_kinematics: Callable[[np.ndarray], np.ndarray]
    limits: tuple[np.ndarray, np.ndarray]  # joint (lower, upper), shape (d,) each
    joint_limits: Any  # JointLimits that violations are counted against
    period_s: float = SYNTHETIC_PERIOD_S
    bounds: tuple[int, ...] = ()
    notes: tuple[str, ...] = ()
    #: the servo-driven arm following each segment's commands (foreco.robot.arm.ReferenceArm)
    arms: tuple[Any, ...] = ()
    #: per segment, the limit-violation count of a run, computed only where it differs from
    #: the sent commands (foreco.experiments.variants.ViolationCounter)
    violations: tuple[Any, ...] = ()

    @property
    def segment_bounds(self) -> list[tuple[int, int]]:
        """``(start, stop)`` of every segment in ``q``."""
        edges = self.bounds or (0, len(self.q))
        return list(zip(edges[:-1], edges[1:]))


_CONTEXTS: dict[str, SweepContext] = {}


def sweep_context(spec: SweepSpec) -> SweepContext:
    """The (cached) context of ``spec`` in this process."""
    key = spec_hash(spec)
    if key not in _CONTEXTS:
        _CONTEXTS.clear()  # one spec at a time per process keeps memory bounded
        _CONTEXTS[key] = _build_context(spec)
    return _CONTEXTS[key]


def make_context(test: Any, policies: dict[str, Any], robot: Any = "niryo_one",
                 limits: Any = None, notes: Sequence[str] = ()) -> SweepContext:
    """A context from data in memory: test segments and fitted policies.

    Parameters
    ----------
    test : Trajectory or list of Trajectory
        Test segments at one period (the sweep's period).
    policies : dict of str to Forecaster or Variant
        Fitted policies by label.
    robot : str, Robot or callable
        Robot name / URDF path / model (forward kinematics, joint position limits and the
        limits violations are counted against), or a bare forward-kinematics callable (then
        ``limits`` is required).
    limits : JointLimits, optional
        Default: the robot's (:meth:`JointLimits.from_robot`).
    """
    from foreco.data.recording import as_segments, check_same_period
    from foreco.experiments.variants import as_variant

    segments = as_segments(test, "test")
    period = check_same_period(segments, "test")
    variants = {name: as_variant(item) for name, item in policies.items()}
    if not variants:
        raise ConfigError("'policies' is empty")
    if isinstance(robot, (str, os.PathLike)):
        from foreco.robot import load_robot

        robot = load_robot(robot)
    if hasattr(robot, "forward_kinematics"):
        fk = robot.forward_kinematics
        bounds_q = (np.asarray(robot.lower, float), np.asarray(robot.upper, float))
        if limits is None:
            from foreco.recovery.policy import JointLimits

            limits = JointLimits.from_robot(robot)
    else:
        if limits is None:
            raise ConfigError("'limits' is required when 'robot' is a bare forward-kinematics "
                              "callable")
        fk = robot
        bounds_q = tuple(np.asarray(a, float) for a in limits.arrays()[:2])
    d = segments[0].n_joints
    if bounds_q[0].size != d:
        raise ConfigError(f"the robot has {bounds_q[0].size} joints but the test data has {d} "
                          f"({', '.join(segments[0].joint_names)})")
    q = np.ascontiguousarray(np.concatenate([s.q for s in segments]), dtype=np.float64)
    edges = tuple(int(e) for e in np.concatenate([[0], np.cumsum([len(s) for s in segments])]))
    arms = _reference_arms(segments, robot, fk, limits, float(period))
    from foreco.experiments.variants import ViolationCounter

    counters = tuple(ViolationCounter(q[a:b], q[a], limits, float(period))
                     for a, b in zip(edges[:-1], edges[1:]))
    return SweepContext(q, np.asarray(fk(q)), variants, fk, bounds_q, limits, float(period),
                        edges, tuple(notes), arms, counters)


def _reference_arms(segments: Sequence[Any], robot: Any, fk: Any, limits: Any,
                    period: float) -> tuple[Any, ...]:
    """The reference arm of every segment: the robot's URDF velocity limits drive the servo
    (the limits' velocities for a bare forward-kinematics callable)."""
    from foreco.robot.arm import ReferenceArm, arm_servo_config

    if hasattr(robot, "forward_kinematics"):
        config = arm_servo_config(robot, period, segments[0].n_joints)
    else:
        config = arm_servo_config(period_s=period, max_velocity=limits.arrays()[2])
    return tuple(ReferenceArm.from_commands(s.q, config=config, forward_kinematics=fk)
                 for s in segments)


def _build_context(spec: SweepSpec) -> SweepContext:
    from foreco.experiments.accuracy import build_model
    from foreco.experiments.variants import build_variants, calibration_split
    from foreco.robot import load_robot

    data = sweep_data(spec)
    loaded = _load_models(spec)
    notes = list(data.notes) + _model_notes(spec, data.period_s)
    robot = load_robot(spec.robot)
    train = robot.map_recording(list(data.train))     # the robot's joints from here on
    test = robot.map_recording(list(data.test))
    fit_on = train[0] if len(train) == 1 else train
    limits = None
    if spec.test_trajectory is not None:
        # a user's recording: the robot's limits widened to what its operator did, so that
        # no policy clamps the operator's own commands (the synthetic operators stay inside
        # the robot's defaults)
        from foreco.recovery.policy import JointLimits

        limits = JointLimits.for_data(robot, [*train, *test])
    options = None if limits is None else {"limits": limits.to_mapping()}
    policies = build_variants(spec.policies, lambda name: loaded[name] if name in loaded
                              else build_model(name, spec.resolved_lags).fit(fit_on), robot,
                              options, validation=calibration_split(train))
    return make_context(test, policies, robot, limits, notes=notes)


def _model_notes(spec: SweepSpec, period_s: float) -> list[str]:
    """Check every model file against the sweep's period (ConfigError when it differs)."""
    from foreco.forecast import check_model_period, load_forecaster

    notes = [check_model_period(load_forecaster(path), period_s, f"sweep.models {path!r}")
             for path in spec.models]
    return [n for n in notes if n]


def _load_models(spec: SweepSpec) -> dict[str, Any]:
    from foreco.forecast import load_forecaster

    models = {}
    for path in spec.models:
        model = load_forecaster(path)
        if model.name not in {_variant_model(p) for p in spec.policies}:
            raise ConfigError(f"sweep.models: {path!r} holds a {model.name!r} model, which is "
                              f"not in sweep.policies {list(spec.policies)}")
        models[model.name] = model
    return models


# ---------------------------------------------------------------------------------------------
# one cell
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class CellTask:
    """One task: a spec and a cell index (small and picklable)."""

    spec: SweepSpec
    cell_index: int


def run_metrics(q: np.ndarray, ideal_xyz: np.ndarray, executed: np.ndarray,
                delays_s: np.ndarray, deadline_s: float,
                forward_kinematics: Callable[[np.ndarray], np.ndarray],
                limits: tuple[np.ndarray, np.ndarray] | None = None) -> dict[str, float]:
    """Metrics of one run, pushing only missed rows through the kinematics.

    With ``limits = (lower, upper)`` the arm executes the commands clipped into its joint
    limits (a forecast that diverges over a long burst saturates the servos instead of
    producing non-finite positions); ``clipped_fraction`` is the share of slots that needed it.

    Parameters
    ----------
    q : ndarray of shape (T, d)
        Commands sent; ``ideal_xyz`` (T, 3) their end-effector positions in metres.
    executed : ndarray of shape (T, d)
        Commands executed; equal to ``q`` wherever the command was on time.
    delays_s : ndarray of shape (T,)
        ``inf`` is lost, a finite delay above ``deadline_s`` is late.
    """
    n, d = q.shape
    missed = delays_s > deadline_s
    # a policy may also shape on-time slots (limits, rejoin): every slot that differs counts
    idx = np.flatnonzero(missed | np.any(executed != q, axis=1))
    clipped = 0
    if idx.size:
        rows = executed[idx]
        if limits is not None:
            lower, upper = limits
            outside = ~np.all((rows >= lower) & (rows <= upper), axis=1)
            clipped = int(np.count_nonzero(outside))
            if clipped:
                rows = np.clip(np.nan_to_num(rows, nan=0.0, posinf=np.inf, neginf=-np.inf),
                               lower, upper)
        err2 = np.sum((np.asarray(forward_kinematics(rows)) - ideal_xyz[idx]) ** 2, axis=1)
        rmse = float(np.sqrt(err2.sum() / n) * 1e3)
        max_dev = float(np.sqrt(err2.max()) * 1e3)
        joint = float(np.sqrt(np.sum((rows - q[idx]) ** 2) / (n * d)))
    else:
        rmse = max_dev = joint = 0.0
    lost = int(np.count_nonzero(np.isinf(delays_s)))
    n_missed = int(np.count_nonzero(missed))
    late = n_missed - lost
    return {"rmse_mm": rmse, "max_dev_mm": max_dev, "joint_rmse_rad": joint,
            "on_time_fraction": (n - n_missed) / n, "late_fraction": late / n,
            "lost_fraction": lost / n, "longest_miss_run": longest_run(missed),
            "clipped_fraction": clipped / n}


def _run_metrics(ctx: SweepContext, executed: np.ndarray, delays: np.ndarray, deadline: float,
                 longest: int, parts: list[tuple[int, int]]) -> dict[str, Any]:
    """Command error, violations and the arm's error of one executed stream."""
    metrics = run_metrics(ctx.q, ctx.ideal_xyz, executed, delays, deadline,
                          ctx.forward_kinematics, ctx.limits)
    metrics["longest_miss_run"] = longest  # inside a segment, never across a join
    metrics["limit_violations"] = sum(
        count(executed[a:b]) for count, (a, b) in zip(ctx.violations, parts))
    metrics.update(arm_error(((arm, executed[a:b], 0) for arm, (a, b)
                              in zip(ctx.arms, parts)), clip=ctx.limits))
    return metrics


def cell_model(spec: SweepSpec, robots: int, t_if_s: float, p_if: float,
               period_s: float | None = None) -> Any:
    """The 802.11 model of one cell (saturated solution where the load exceeds capacity), at
    ``period_s`` (default: the sweep's period, :attr:`SweepSpec.resolved_period_s`)."""
    from foreco.channel import ieee80211_model

    period = spec.resolved_period_s if period_s is None else float(period_s)
    return ieee80211_model(spec.profile, robots, p_if, t_if_s=t_if_s, period_s=period,
                           allow_overload=True)


def run_cell(task: CellTask) -> tuple[int, list[dict[str, Any]]]:
    """Every repetition x policy of one cell; returns ``(cell_index, rows)``."""
    spec = task.spec
    return int(task.cell_index), cell_rows(spec, sweep_context(spec), task.cell_index)


def cell_rows(spec: SweepSpec, ctx: SweepContext, cell_index: int,
              config_hash_: str | None = None) -> list[dict[str, Any]]:
    """Every repetition x policy of one cell of ``spec``'s grid on the data of ``ctx``.

    Each repetition draws one delay sequence (802.11 model and AP queue at ``ctx.period_s``;
    with ``spec.delay_traces``, the cell's recorded trace replayed from a start drawn from the
    run's seed) over the test segments end to end; each policy runs inside every segment (see
    the module docstring). ``config_hash_`` tags the rows (default :func:`spec_hash`).
    """
    from foreco._version import __version__
    from foreco.channel import command_delays, trace_delays

    ci = int(cell_index)
    robots, t_if, p_if = spec.cell(ci)
    period = ctx.period_s
    deadline = period if spec.deadline_s is None else spec.deadline_s
    if spec.delay_traces is not None:
        trace, model = cell_trace(spec, ci), None
    else:
        trace, model = None, cell_model(spec, robots, t_if, p_if, period)
    n = len(ctx.q)
    parts = ctx.segment_bounds
    key = spec_hash(spec) if config_hash_ is None else config_hash_
    rows = []
    for rep in range(spec.repetitions):
        k = run_index(spec, ci, rep)
        rng = np.random.default_rng(run_seed_sequence(spec, k))
        if trace is not None:
            delays = trace_delays(trace, n, rng, period_s=period)
        else:
            delays = command_delays(model, n, period, spec.queue_size, spec.transport_delay_s,
                                    rng, service=spec.service)
        missed = delays > deadline
        longest = max(longest_run(missed[a:b]) for a, b in parts)
        done: list[tuple[np.ndarray, dict[str, Any]]] = []   # this repetition's runs
        for name, variant in ctx.policies.items():
            if len(parts) == 1:
                executed = variant.simulate(ctx.q, delays, deadline, period).executed
            else:
                executed = np.concatenate([variant.simulate(ctx.q[a:b], delays[a:b], deadline,
                                                            period).executed
                                           for a, b in parts])
            # policies often execute the same stream (var+fade is var until a run of 10
            # misses): the metrics are a function of it, computed once
            metrics = next((dict(m) for x, m in done if np.array_equal(x, executed)), None)
            if metrics is None:
                metrics = _run_metrics(ctx, executed, delays, deadline, longest, parts)
                done.append((executed, dict(metrics)))
            rows.append({"cell_index": ci, "robots": robots, "t_if_s": t_if, "p_if": p_if,
                         "repetition": rep, "policy": name, **metrics, "run_seed": k,
                         "seed": spec.seed, "config_hash": key, "foreco_version": __version__})
    return rows


@dataclass(frozen=True)
class SweepResult:
    """Rows of an in-memory sweep (:func:`sweep_in_memory`) and what it ran on.

    ``rows`` have the Parquet schema's keys (one per cell x repetition x policy); ``data`` is
    :func:`describe_data` of the test segments (period, segments, commands, notes).
    """

    spec: SweepSpec
    rows: list[dict[str, Any]]
    period_s: float
    data: dict[str, Any]
    notes: tuple[str, ...] = ()


def sweep_in_memory(spec: SweepSpec, test: Any, policies: dict[str, Any],
                    robot: Any = "niryo_one", limits: Any = None,
                    cells: Iterable[int] | None = None, show_progress: bool = True,
                    config_hash_: str | None = None) -> SweepResult:
    """Run ``spec``'s grid (robots, interference, repetitions, channel settings; its data
    fields are ignored) on test segments and fitted policies in memory, in this process.

    Parameters
    ----------
    test : Trajectory or list of Trajectory
        Every segment is used, at its (one) period: the sweep's period.
    policies : dict of str to Forecaster or Variant
    robot, limits
        As for :func:`make_context`.
    cells : iterable of int, optional
        Cell indices to run (default all).
    config_hash_ : str, optional
        Tag of the rows (default ``spec_hash(spec)``, which does not see data in memory).
    """
    from foreco.data.recording import as_segments, check_same_period
    from foreco.progress import progress_bar

    # the traces before any work: every cell's, loaded, at the test data's period
    check_delay_traces(spec, float(check_same_period(as_segments(test, "test"), "test")))
    ctx = make_context(test, policies, robot, limits)
    wanted = list(range(spec.n_cells)) if cells is None else [int(c) for c in cells]
    rows: list[dict[str, Any]] = []
    for ci in progress_bar(wanted, "sweep cells", show_progress):
        rows.extend(cell_rows(spec, ctx, ci, config_hash_))
    data = describe_data(as_segments(test, "test"), None, ctx.period_s, ctx.notes)
    return SweepResult(spec, rows, ctx.period_s, data, ctx.notes)


# ---------------------------------------------------------------------------------------------
# driver
# ---------------------------------------------------------------------------------------------
def run_sweep(spec: SweepSpec, output_dir: str | Path, executor: Any = None,
              show_progress: bool = True, cells: Iterable[int] | None = None,
              report: bool = True, out=None) -> Path:
    """Run the cells of ``spec`` not yet in ``output_dir``; return the folder.

    Parameters
    ----------
    executor : object with ``map(fn, tasks)``, optional
        Default :class:`LocalExecutor` on all cores.
    cells : iterable of int, optional
        Run only these cell indices (any order); default all.
    report : bool
        Afterwards call ``foreco.experiments.sweep_report.write_report`` if it exists.
    out : file, optional
        Where the data notes go (default stdout).

    The data the sweep runs on (period, every test and training segment, notes) is written
    to ``output_dir/data.json`` and its notes printed before the cells run.
    """
    require_pyarrow()
    import sys

    from foreco.progress import progress_bar
    from foreco.fileio import atomic_write_text

    out_stream = sys.stdout if out is None else out
    check_delay_traces(spec, spec.resolved_period_s)  # a bad trace folder fails here
    folder = prepare_output(spec, output_dir)
    data = sweep_data(spec)
    notes = list(data.notes) + _model_notes(spec, data.period_s)  # a wrong period fails here
    atomic_write_text(folder / "data.json", json.dumps(
        describe_data(data.test, data.train, data.period_s, notes), indent=2) + "\n")
    for note in notes:
        print(f"sweep: {note}", file=out_stream)
    todo = pending_cells(spec, folder, cells)
    executor = LocalExecutor() if executor is None else executor
    tasks = [CellTask(spec, c) for c in todo]
    results = executor.map(run_cell, tasks) if tasks else iter(())
    for cell_index, rows in progress_bar(results, "sweep cells", show_progress,
                                         total=len(tasks)):
        write_chunk(folder, spec, cell_index, rows)
    if report:
        _try_report(folder, out_stream)
    return folder


def _try_report(folder: Path, out) -> None:
    try:
        from foreco.experiments.sweep_report import write_report
    except ImportError:
        print("note: foreco.experiments.sweep_report is not available; "
              "no report written", file=out)
        return
    write_report(folder)
