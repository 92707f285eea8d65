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
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Sequence

import numpy as np

from foreco.config import config_hash, config_to_dict
from foreco.errors import ConfigError
from foreco.experiments.metrics import arm_error, longest_run
from foreco.experiments.sweep_data import (SYNTHETIC_PERIOD_S, SweepData, describe_data,
                                           load_sweep_data)
# the results store, re-exported: ``sweep.load_results(folder)`` etc. as before
from foreco.experiments.sweep_store import (SPEC_METADATA_KEY, chunk_path,  # noqa: F401
                                            load_results, load_spec, pending_cells,
                                            prepare_output, require_pyarrow, write_chunk)

#: R of the VAR policy when the spec does not say: the accuracy-selected R of the demo
DEFAULT_LAGS = 5
#: spec fields that do not change any number (excluded from the config hash)
_NON_SCIENCE = ("cache_dir", "chunk_size")
#: fields added after the first release: left out of the config hash at these defaults, so the
#: hash (and a resumed results folder) of an older spec stays what it was
_HASH_DEFAULTS = {"train_trajectory": None, "pauses": "split", "robot": "niryo_one"}

_DEFAULT_T_IF_S = tuple(float(f"{v:.3g}") for v in np.geomspace(9e-6, 0.05, 10))
_DEFAULT_P_IF = (0.01, 0.02, 0.05, 0.1, 0.2, 0.3, 0.45, 0.6, 0.75, 0.9)


@dataclass(frozen=True)
class SweepSpec:
    """Everything a sweep does; ``foreco sweep --config FILE.toml`` sets any field.

    The default grid is 10 x 10. Interference durations ``t_if_s`` are geometric from one
    802.11g backoff slot (9 us) to 50 ms (2.5 periods): a short interferer window corrupts only
    the frames it overlaps, a long one wipes out whole periods and the retries inside them, so
    duration acts on a log scale. Probabilities ``p_if`` (the interferer's active fraction) go
    from 0.01, where almost every command is on time, to 0.9, where the channel is mostly
    jammed and most commands are lost; they are denser at low p where the transition from
    harmless to harmful happens. Overloaded cells (a station cannot serve its load) use the
    saturated 802.11 solution instead of failing.

    Parameters
    ----------
    robots : tuple of int
        Robot (station) counts sharing the channel.
    t_if_s, p_if : tuple of float
        Interference duration (s) and probability grids.
    repetitions : int
        Simulations per cell (different delay draws).
    profile : str
        802.11 PHY profile.
    policies : tuple of str
        Variant labels: a registered forecaster name, optionally with policy switches, e.g.
        ``"var+fade+limits+rejoin"`` (see :func:`foreco.recovery.policy.parse_variant`; the
        switches take their default options); ``"hold"`` is repeating the last command.
    lags : int, optional
        R of every lagged policy; None takes :data:`DEFAULT_LAGS` (R = 5).
    deadline_s : float, optional
        tau; None is one period.
    queue_size, transport_delay_s : int, float
        AP buffer Q and transport delay D.
    n_commands : int, optional
        Commands of the test data: the first ``n_commands`` commands of its segments in order
        (the last one used is cut; the report says so); None is all of them (187,109 for the
        inexperienced operator).
    alpha : float
        Train every policy on this leading fraction of the experienced operator (of the
        training recording, split by segment; see ``train_trajectory``).
    seed : int
        Seed of the delay draws.
    data_seed : int
        Seed of the synthetic operators.
    cache_dir : str
        Dataset cache (does not enter the config hash).
    chunk_size : int, optional
        Rows per Parquet row group; None is one row group per cell (not hashed).
    period_s : float, optional
        Omega. None (the default) is the test data's own period (20 ms for the synthetic
        operators); a value resamples the recordings to it (explicitly, linear
        interpolation) or builds the synthetic operators at it.
    test_trajectory : str, optional
        A recording (any file or LeRobot folder ``foreco.data.load_recording`` reads) replacing
        the synthetic inexperienced operator; every segment of it is used, at its period.
    train_trajectory : str, optional
        A recording the policies are trained on (its first ``alpha`` share, by segment),
        replacing the synthetic experienced operator (which, at a recording's period other
        than 20 ms, is built at 20 ms and resampled to it). The same path as
        ``test_trajectory``: train on its first ``alpha`` share and test on the rest.
    pauses : str
        ``"split"`` (default): a recording's pauses split it into segments; ``"hold"``: they
        are filled with the held pose (see :func:`foreco.data.load_recording`).
    robot : str
        Robot model (name or URDF path) of the forward kinematics and joint limits.
    models : tuple of str
        Trained model files (``foreco train ... -o model.npz``); each replaces the policy of
        the same registry name (e.g. a saved VAR replaces ``"var"``), which must be listed in
        ``policies``. The files' contents enter the config hash.
    """

    robots: tuple[int, ...] = (5, 15, 25)
    t_if_s: tuple[float, ...] = _DEFAULT_T_IF_S
    p_if: tuple[float, ...] = _DEFAULT_P_IF
    repetitions: int = 40
    profile: str = "802.11g"
    policies: tuple[str, ...] = ("hold", "var", "var+fade", "var+auto")
    lags: int | None = None
    deadline_s: float | None = None
    queue_size: int = 10
    transport_delay_s: float = 0.0
    n_commands: int | None = None
    alpha: float = 0.8
    seed: int = 0
    data_seed: int = 0
    cache_dir: str = ".cache/foreco"
    chunk_size: int | None = None
    period_s: float | None = None
    test_trajectory: str | None = None
    models: tuple[str, ...] = ()
    train_trajectory: str | None = None
    pauses: str = "split"
    robot: str = "niryo_one"

    def __post_init__(self) -> None:
        from foreco.forecast.base import registered_forecasters

        for name in ("robots", "t_if_s", "p_if", "policies"):
            if not isinstance(getattr(self, name), tuple) or not getattr(self, name):
                raise ConfigError(f"sweep.{name} must be a non-empty tuple, "
                                  f"got {getattr(self, name)!r}")
        if any(not isinstance(n, int) or n < 1 for n in self.robots):
            raise ConfigError(f"sweep.robots must be ints >= 1, got {self.robots!r}")
        if any(not t > 0 for t in self.t_if_s):
            raise ConfigError(f"sweep.t_if_s must be > 0, got {self.t_if_s!r}")
        if any(not 0.0 <= p <= 1.0 for p in self.p_if):
            raise ConfigError(f"sweep.p_if must be in [0, 1], got {self.p_if!r}")
        for name in ("robots", "t_if_s", "p_if", "policies"):
            if len(set(getattr(self, name))) != len(getattr(self, name)):
                raise ConfigError(f"sweep.{name} has duplicates: {getattr(self, name)!r}")
        known = registered_forecasters()
        unknown = [p for p in self.policies if _variant_model(p) not in known]
        if unknown:
            raise ConfigError(f"sweep.policies: unknown forecaster(s) {unknown}; "
                              f"choose from {sorted(known)} (optionally with +switches)")
        _check_int(self.repetitions, "repetitions", 1)
        _check_int(self.queue_size, "queue_size", 1)
        if self.lags is not None:
            _check_int(self.lags, "lags", 1)
        if self.n_commands is not None:
            _check_int(self.n_commands, "n_commands", 100)
        if self.chunk_size is not None:
            _check_int(self.chunk_size, "chunk_size", 1)
        if self.deadline_s is not None and not self.deadline_s >= 0:
            raise ConfigError(f"sweep.deadline_s must be >= 0, got {self.deadline_s!r}")
        if not self.transport_delay_s >= 0:
            raise ConfigError(f"sweep.transport_delay_s must be >= 0, "
                              f"got {self.transport_delay_s!r}")
        if not 0.0 < self.alpha <= 1.0:
            raise ConfigError(f"sweep.alpha must be in (0, 1], got {self.alpha!r}")
        if self.period_s is not None and (isinstance(self.period_s, bool)
                                          or not isinstance(self.period_s, (int, float))
                                          or not self.period_s > 0):
            raise ConfigError(f"sweep.period_s must be > 0 (or left out: the data's own), "
                              f"got {self.period_s!r}")
        from foreco.data.recording import PAUSE_RULES

        if self.pauses not in PAUSE_RULES:
            raise ConfigError(f"sweep.pauses must be one of {PAUSE_RULES}, got {self.pauses!r}")
        if not isinstance(self.robot, str) or not self.robot:
            raise ConfigError(f"sweep.robot must be a robot name or URDF path, got {self.robot!r}")

    @property
    def n_cells(self) -> int:
        """Number of (robots, t_if, p_if) cells."""
        return len(self.robots) * len(self.t_if_s) * len(self.p_if)

    @property
    def total_runs(self) -> int:
        """Cells x repetitions (the number of spawned seeds)."""
        return self.n_cells * self.repetitions

    @property
    def resolved_lags(self) -> int:
        return DEFAULT_LAGS if self.lags is None else self.lags

    @property
    def resolved_period_s(self) -> float:
        """Omega of this sweep: ``period_s``, else the test data's own period (loaded)."""
        if self.period_s is not None:
            return float(self.period_s)
        if self.test_trajectory is None and self.train_trajectory is None:
            return SYNTHETIC_PERIOD_S
        return sweep_data(self).period_s

    @property
    def deadline(self) -> float:
        """tau: ``deadline_s``, else one period."""
        return self.resolved_period_s if self.deadline_s is None else self.deadline_s

    def cell(self, index: int) -> tuple[int, float, float]:
        """``(robots, t_if_s, p_if)`` of cell ``index`` (robots slowest, p_if fastest)."""
        _check_index(index, self.n_cells)
        r, rest = divmod(index, len(self.t_if_s) * len(self.p_if))
        t, p = divmod(rest, len(self.p_if))
        return self.robots[r], self.t_if_s[t], self.p_if[p]


def _variant_model(label: Any) -> str:
    from foreco.recovery.policy import parse_variant

    return parse_variant(label)[0]


def _check_int(value: Any, name: str, minimum: int) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
        raise ConfigError(f"sweep.{name} must be an int >= {minimum}, got {value!r}")


def _check_index(index: int, n_cells: int) -> None:
    if not isinstance(index, (int, np.integer)) or not 0 <= index < n_cells:
        raise ConfigError(f"cell index must be an int in [0, {n_cells}), got {index!r}")


def quick_spec(base: SweepSpec | None = None) -> SweepSpec:
    """A small preset: 2 robot counts, a 2 x 2 grid, 3 repetitions, 3,000 commands."""
    import dataclasses

    base = SweepSpec() if base is None else base
    return dataclasses.replace(base, robots=(5, 25), t_if_s=(1e-3, 0.05), p_if=(0.1, 0.6),
                               repetitions=3, n_commands=3000)


def spec_hash(spec: SweepSpec) -> str:
    """Config hash over the fields that change the numbers (input files by their contents)."""
    plain = {k: v for k, v in config_to_dict(spec).items() if k not in _NON_SCIENCE}
    for name, default in _HASH_DEFAULTS.items():
        if plain.get(name) == default:
            plain.pop(name)
    if plain["period_s"] is None and spec.test_trajectory is None \
            and spec.train_trajectory is None:
        plain["period_s"] = SYNTHETIC_PERIOD_S  # the same numbers as the explicit 20 ms
    files = [f for f in (spec.test_trajectory, *spec.models) if f]
    if spec.train_trajectory:
        files.append(spec.train_trajectory)
    plain["input_sha256"] = [_file_digest(f) for f in files]
    return config_hash(plain)


def _file_digest(path: str) -> str:
    """SHA-256 of a file, or of every file under a folder (a LeRobot dataset), by name."""
    import hashlib

    root = Path(path)
    try:
        if root.is_dir():
            digest = hashlib.sha256()
            for item in sorted(p for p in root.rglob("*") if p.is_file()):
                digest.update(str(item.relative_to(root)).encode() + b"\0")
                digest.update(hashlib.sha256(item.read_bytes()).digest())
            return digest.hexdigest()
        return hashlib.sha256(root.read_bytes()).hexdigest()
    except OSError as exc:
        raise ConfigError(f"sweep: cannot read input file {path!r}: {exc}") from exc


def spec_json(spec: SweepSpec) -> str:
    """The spec, its hash and the package version as JSON."""
    from foreco import __version__

    return json.dumps({"config_hash": spec_hash(spec), "foreco_version": __version__,
                       "spec": config_to_dict(spec)}, indent=2, sort_keys=True)


def run_index(spec: SweepSpec, cell_index: int, repetition: int) -> int:
    """Stable index of a run among ``spec.total_runs`` (its spawned seed)."""
    return cell_index * spec.repetitions + repetition


def run_seed_sequence(spec: SweepSpec, index: int) -> np.random.SeedSequence:
    """``SeedSequence(spec.seed).spawn(spec.total_runs)[index]``, without spawning them all."""
    return np.random.SeedSequence(spec.seed, spawn_key=(int(index),))


# ---------------------------------------------------------------------------------------------
# data and worker context: built once per process, keyed by spec hash
# ---------------------------------------------------------------------------------------------
_DATA: dict[str, SweepData] = {}


def sweep_data(spec: SweepSpec) -> SweepData:
    """The (cached) recordings of ``spec`` in this process."""
    key = spec_hash(spec)
    if key not in _DATA:
        _DATA.clear()
        _DATA[key] = load_sweep_data(spec)
    return _DATA[key]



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

    Each repetition draws one delay sequence (802.11 model and AP queue at ``ctx.period_s``)
    over the test segments end to end; each policy runs inside every segment (see the module
    docstring). ``config_hash_`` tags the rows (default :func:`spec_hash`).
    """
    from foreco import __version__
    from foreco.channel import command_delays

    ci = int(cell_index)
    robots, t_if, p_if = spec.cell(ci)
    period = ctx.period_s
    deadline = period if spec.deadline_s is None else spec.deadline_s
    model = cell_model(spec, robots, t_if, p_if, period)
    n = len(ctx.q)
    parts = ctx.segment_bounds
    key = spec_hash(spec) if config_hash_ is None else config_hash_
    rows = []
    for rep in range(spec.repetitions):
        k = run_index(spec, ci, rep)
        rng = np.random.default_rng(run_seed_sequence(spec, k))
        delays = command_delays(model, n, period, spec.queue_size, spec.transport_delay_s, rng)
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
    from foreco.experiments.progress import progress_bar

    ctx = make_context(test, policies, robot, limits)
    wanted = list(range(spec.n_cells)) if cells is None else [int(c) for c in cells]
    rows: list[dict[str, Any]] = []
    for ci in progress_bar(wanted, "sweep cells", show_progress):
        rows.extend(cell_rows(spec, ctx, ci, config_hash_))
    from foreco.data.recording import as_segments

    data = describe_data(as_segments(test, "test"), None, ctx.period_s, ctx.notes)
    return SweepResult(spec, rows, ctx.period_s, data, ctx.notes)


# ---------------------------------------------------------------------------------------------
# executors
# ---------------------------------------------------------------------------------------------
def _die_with_parent(parent_pid: int, direct: bool = True) -> None:
    """Pool initializer: end this worker when the sweep process that started it ends.

    A ``ProcessPoolExecutor`` worker outlives a parent killed by SIGKILL (nothing runs in a
    SIGKILLed process to stop it) and then sits idle, holding its memory, forever. On Linux
    ``prctl(PR_SET_PDEATHSIG, SIGTERM)`` has the kernel send SIGTERM to the worker the moment
    its parent dies, whatever the parent died of. The parent can die between the fork and the
    ``prctl`` call, so the parent pid is checked again afterwards. Where ``prctl`` is not
    available (macOS, Windows, no libc) a daemon thread polls ``os.getppid()`` once a second
    instead (a worker whose parent dies is re-parented, so its ``getppid`` changes).

    ``direct`` says that ``parent_pid`` started this worker itself (start methods fork and
    spawn); under forkserver the parent is the fork server, which ends with the sweep process.

    SIGINT is ignored in the workers: Ctrl-C reaches the whole process group, and the parent
    stops the workers itself (with one message, instead of a traceback from every worker).
    """
    import signal
    import sys

    try:  # a forked worker inherits the parent's handlers (the CLI turns SIGTERM into a stop)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
    except (ValueError, OSError):  # pragma: no cover - not the main thread
        pass
    ppid = os.getppid()
    if direct and ppid != parent_pid:  # the parent died before we got here
        os._exit(1)
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            pr_set_pdeathsig = 1
            if libc.prctl(pr_set_pdeathsig, int(signal.SIGTERM), 0, 0, 0) == 0:
                if os.getppid() != ppid:  # died between the check above and prctl
                    os._exit(1)
                return
        except (OSError, AttributeError):  # no libc / no prctl: fall back to polling
            pass
    import threading
    import time

    def watch() -> None:
        while True:
            time.sleep(1.0)
            if os.getppid() != ppid:
                os._exit(1)

    threading.Thread(target=watch, name="foreco-parent-watch", daemon=True).start()


def _stop_pool(pool: ProcessPoolExecutor, futures: Sequence[Any]) -> None:
    """Cancel what has not started and terminate the workers now (do not wait for cells)."""
    for future in futures:
        future.cancel()
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        try:
            process.terminate()
        except (OSError, AttributeError, ValueError):
            pass
    for process in processes:
        try:
            process.join(timeout=5)
            if process.is_alive():
                process.kill()
                process.join(timeout=5)
        except (OSError, AttributeError, ValueError, AssertionError):
            pass


class LocalExecutor:
    """Run tasks on local processes (all cores by default; ``n_workers=1`` runs in-process).

    ``map(fn, tasks)`` yields results as they complete. Any object with the same ``map``
    works as a sweep executor (e.g. ``foreco.experiments.dask_executor.DaskExecutor``).

    The worker processes end with the sweep process: if it is killed (even by SIGKILL) they
    get SIGTERM from the kernel (see :func:`_die_with_parent`), and if ``map`` is left by an
    exception (KeyboardInterrupt, a SIGTERM turned into one, a failing cell) or closed early,
    the pending tasks are cancelled and the workers terminated at once instead of finishing
    the cells they are running.
    """

    def __init__(self, n_workers: int | None = None) -> None:
        self.n_workers = n_workers

    def map(self, fn: Callable[[Any], Any], tasks: Iterable[Any]) -> Iterator[Any]:
        tasks = list(tasks)
        workers = self.n_workers or os.cpu_count() or 1
        if not isinstance(workers, int) or workers < 1:
            raise ConfigError(f"'n_workers' must be an int >= 1, got {self.n_workers!r}")
        if workers == 1 or len(tasks) <= 1:
            for task in tasks:
                yield fn(task)
            return
        import multiprocessing

        context = multiprocessing.get_context()
        direct = context.get_start_method() in ("fork", "spawn")
        pool = ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=context,
                                   initializer=_die_with_parent,
                                   initargs=(os.getpid(), direct))
        futures: list[Any] = []
        done = False
        try:
            futures = [pool.submit(fn, t) for t in tasks]
            for future in as_completed(futures):
                yield future.result()
            done = True
        finally:
            if done:
                pool.shutdown(wait=True)
            else:
                _stop_pool(pool, futures)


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

    from foreco.experiments.progress import progress_bar
    from foreco.fileio import atomic_write_text

    out_stream = sys.stdout if out is None else out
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
