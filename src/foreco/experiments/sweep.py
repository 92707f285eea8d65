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

Results: ``output_dir/spec.json`` and one Parquet file per finished cell under
``output_dir/chunks/cell-XXXX.parquet``, written atomically. Rerunning the same spec into the
same folder skips finished cells (a killed sweep loses at most the cells in flight); a
different spec into the same folder raises :class:`ConfigError`.

Joint limits: the recovery core forecasts without bounds, and VAR's recursive forecast can
diverge over bursts of hundreds of misses (mostly jammed cells); the arm executes the command
clipped into its joint limits, and ``clipped_fraction`` reports how often that was needed.

Speed: the executed trajectory equals the ideal one except at missed slots, so the forward
kinematics of the ideal trajectory is computed once per process and only missed rows are
pushed through the kinematics: ``rmse = sqrt(sum_missed |p_exec - p_ideal|^2 / T)``.
"""

from __future__ import annotations

import json
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Sequence

import numpy as np

from foreco.config import config_hash, config_to_dict
from foreco.errors import ConfigError
from foreco.experiments.metrics import longest_run

#: R of the VAR policy when the spec does not say: the accuracy-selected R of the demo
DEFAULT_LAGS = 5
#: spec fields that do not change any number (excluded from the config hash)
_NON_SCIENCE = ("cache_dir", "chunk_size")
#: schema-metadata key of the spec JSON in every chunk
SPEC_METADATA_KEY = b"foreco.sweep.spec"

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
        Commands of the test trajectory (the inexperienced operator); None is all 187,109.
    alpha : float
        Train every policy on this leading fraction of the experienced operator.
    seed : int
        Seed of the delay draws.
    data_seed : int
        Seed of the synthetic operators.
    cache_dir : str
        Dataset cache (does not enter the config hash).
    chunk_size : int, optional
        Rows per Parquet row group; None is one row group per cell (not hashed).
    test_trajectory : str, optional
        A trajectory file (any format ``foreco.data.load_trajectory`` reads; for a segmented
        log, its longest segment) replacing the synthetic inexperienced operator.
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
    policies: tuple[str, ...] = ("hold", "var")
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
    period_s: float = field(default=0.02)
    test_trajectory: str | None = None
    models: tuple[str, ...] = ()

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
        if not self.period_s > 0:
            raise ConfigError(f"sweep.period_s must be > 0, got {self.period_s!r}")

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
    def deadline(self) -> float:
        return self.period_s if self.deadline_s is None else self.deadline_s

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
    files = [f for f in (spec.test_trajectory, *spec.models) if f]
    plain["input_sha256"] = [_file_digest(f) for f in files]
    return config_hash(plain)


def _file_digest(path: str) -> str:
    import hashlib

    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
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
# worker context: built once per process, keyed by spec hash
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SweepContext:
    """What every task of a spec needs: the test trajectory, fitted policies, ideal FK."""

    q: np.ndarray  # (T, d) test commands
    ideal_xyz: np.ndarray  # (T, 3) end-effector positions of q, metres
    policies: dict[str, Any]
    forward_kinematics: Callable[[np.ndarray], np.ndarray]
    limits: tuple[np.ndarray, np.ndarray]  # joint (lower, upper), shape (d,) each
    joint_limits: Any  # JointLimits that violations are counted against


_CONTEXTS: dict[str, SweepContext] = {}


def sweep_context(spec: SweepSpec) -> SweepContext:
    """The (cached) context of ``spec`` in this process."""
    key = spec_hash(spec)
    if key not in _CONTEXTS:
        _CONTEXTS.clear()  # one spec at a time per process keeps memory bounded
        _CONTEXTS[key] = _build_context(spec)
    return _CONTEXTS[key]


def _build_context(spec: SweepSpec) -> SweepContext:
    from foreco.experiments.accuracy import build_model
    from foreco.experiments.datasets import DatasetConfig, operator_datasets
    from foreco.experiments.variants import build_variants
    from foreco.recovery.policy import JointLimits
    from foreco.robot import load_robot

    n_data = 187_109 if spec.n_commands is None else max(spec.n_commands, 1000)
    data = DatasetConfig(n_commands=n_data, period_s=spec.period_s, seed=spec.data_seed,
                         cache_dir=spec.cache_dir)
    experienced, inexperienced = operator_datasets(data, show_progress=False)
    train = experienced.split(spec.alpha)[0] if spec.alpha < 1.0 else experienced
    test = _load_test_trajectory(spec.test_trajectory) if spec.test_trajectory else inexperienced
    q = np.ascontiguousarray(test.q[:spec.n_commands or len(test)], dtype=np.float64)
    loaded = _load_models(spec)
    policies = build_variants(spec.policies, lambda name: loaded[name] if name in loaded
                              else build_model(name, spec.resolved_lags).fit(train))
    robot = load_robot("niryo_one")
    fk = robot.forward_kinematics
    return SweepContext(q, np.asarray(fk(q)), policies, fk,
                        (np.asarray(robot.lower, float), np.asarray(robot.upper, float)),
                        JointLimits.from_robot(robot))


def _load_test_trajectory(path: str):
    from foreco.data import load_trajectory

    loaded = load_trajectory(path)
    return max(loaded, key=len) if isinstance(loaded, list) else loaded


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


def cell_model(spec: SweepSpec, robots: int, t_if_s: float, p_if: float) -> Any:
    """The 802.11 model of one cell (saturated solution where the load exceeds capacity)."""
    from foreco.channel import ieee80211_model

    return ieee80211_model(spec.profile, robots, p_if, t_if_s=t_if_s, period_s=spec.period_s,
                           allow_overload=True)


def run_cell(task: CellTask) -> tuple[int, list[dict[str, Any]]]:
    """Every repetition x policy of one cell; returns ``(cell_index, rows)``."""
    from foreco import __version__
    from foreco.channel import command_delays
    from foreco.experiments.variants import limit_violations

    spec, ci = task.spec, int(task.cell_index)
    ctx = sweep_context(spec)
    robots, t_if, p_if = spec.cell(ci)
    model = cell_model(spec, robots, t_if, p_if)
    n = len(ctx.q)
    key = spec_hash(spec)
    rows = []
    for rep in range(spec.repetitions):
        k = run_index(spec, ci, rep)
        rng = np.random.default_rng(run_seed_sequence(spec, k))
        delays = command_delays(model, n, spec.period_s, spec.queue_size,
                                spec.transport_delay_s, rng)
        for name, variant in ctx.policies.items():
            executed = variant.simulate(ctx.q, delays, spec.deadline, spec.period_s).executed
            metrics = run_metrics(ctx.q, ctx.ideal_xyz, executed, delays, spec.deadline,
                                  ctx.forward_kinematics, ctx.limits)
            metrics["limit_violations"] = limit_violations(executed, ctx.q[0], ctx.joint_limits,
                                                           spec.period_s)
            rows.append({"cell_index": ci, "robots": robots, "t_if_s": t_if, "p_if": p_if,
                         "repetition": rep, "policy": name, **metrics, "run_seed": k,
                         "seed": spec.seed, "config_hash": key, "foreco_version": __version__})
    return ci, rows


# ---------------------------------------------------------------------------------------------
# executors
# ---------------------------------------------------------------------------------------------
class LocalExecutor:
    """Run tasks on local processes (all cores by default; ``n_workers=1`` runs in-process).

    ``map(fn, tasks)`` yields results as they complete. Any object with the same ``map``
    works as a sweep executor (e.g. ``foreco.experiments.dask_executor.DaskExecutor``).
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
        with ProcessPoolExecutor(max_workers=min(workers, len(tasks))) as pool:
            futures = [pool.submit(fn, t) for t in tasks]
            try:
                for future in as_completed(futures):
                    yield future.result()
            finally:
                for future in futures:
                    future.cancel()


# ---------------------------------------------------------------------------------------------
# results store
# ---------------------------------------------------------------------------------------------
def chunk_path(output_dir: str | Path, cell_index: int) -> Path:
    """Parquet file of one finished cell."""
    return Path(output_dir) / "chunks" / f"cell-{cell_index:04d}.parquet"


def _schema(spec_text: str):
    import pyarrow as pa

    fields = [("cell_index", pa.int64()), ("robots", pa.int64()), ("t_if_s", pa.float64()),
              ("p_if", pa.float64()), ("repetition", pa.int64()), ("policy", pa.string()),
              ("rmse_mm", pa.float64()), ("max_dev_mm", pa.float64()),
              ("joint_rmse_rad", pa.float64()), ("on_time_fraction", pa.float64()),
              ("late_fraction", pa.float64()), ("lost_fraction", pa.float64()),
              ("longest_miss_run", pa.int64()), ("clipped_fraction", pa.float64()),
              ("limit_violations", pa.int64()), ("run_seed", pa.int64()), ("seed", pa.int64()),
              ("config_hash", pa.string()), ("foreco_version", pa.string())]
    return pa.schema(fields, metadata={SPEC_METADATA_KEY: spec_text.encode()})


def write_chunk(output_dir: str | Path, spec: SweepSpec, cell_index: int,
                rows: Sequence[dict[str, Any]]) -> Path:
    """Write one cell's rows atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from foreco.fileio import atomic_open

    schema = _schema(spec_json(spec))
    table = pa.Table.from_pylist(list(rows), schema=schema)
    path = chunk_path(output_dir, cell_index)
    with atomic_open(path) as handle:
        pq.write_table(table, handle, row_group_size=spec.chunk_size)
    return path


def prepare_output(spec: SweepSpec, output_dir: str | Path) -> Path:
    """Create ``output_dir`` with ``spec.json``, or check the one there is the same spec."""
    from foreco.fileio import atomic_write_text

    out = Path(output_dir)
    path = out / "spec.json"
    if path.is_file():
        try:
            found = json.loads(path.read_text()).get("config_hash")
        except (ValueError, AttributeError) as exc:
            raise ConfigError(f"{str(path)!r} is not a sweep spec.json: {exc}") from exc
        if found != spec_hash(spec):
            raise ConfigError(f"{str(out)!r} holds results of another sweep (config hash "
                              f"{found!r}, this spec is {spec_hash(spec)!r}); use a new "
                              f"--output-dir or the same spec to resume")
    else:
        atomic_write_text(path, spec_json(spec) + "\n")
    (out / "chunks").mkdir(parents=True, exist_ok=True)
    return out


def pending_cells(spec: SweepSpec, output_dir: str | Path,
                  cells: Iterable[int] | None = None) -> list[int]:
    """Cells (of ``cells``, default all) whose chunk does not exist yet."""
    wanted = range(spec.n_cells) if cells is None else cells
    return [int(c) for c in wanted if not chunk_path(output_dir, c).is_file()]


def require_pyarrow() -> None:
    """Fail at set-up with the extra to install when pyarrow (the results store) is missing."""
    import importlib.util

    if importlib.util.find_spec("pyarrow") is None:
        raise ConfigError("the sweep stores its results as Parquet and needs pyarrow: "
                          "pip install 'foreco[sweep]'")


def load_results(output_dir: str | Path):
    """Every finished cell as one ``pyarrow.Table``, in cell order (spec in the metadata)."""
    require_pyarrow()
    import pyarrow as pa
    import pyarrow.parquet as pq

    files = sorted((Path(output_dir) / "chunks").glob("cell-*.parquet"))
    if not files:
        raise FileNotFoundError(f"no sweep results under {str(output_dir)!r}/chunks")
    return pa.concat_tables([pq.read_table(f) for f in files])


def load_spec(output_dir: str | Path) -> SweepSpec:
    """The spec a results folder was made with."""
    from foreco.config import config_from_mapping

    path = Path(output_dir) / "spec.json"
    if not path.is_file():
        raise FileNotFoundError(f"{str(path)!r} does not exist")
    return config_from_mapping(SweepSpec, json.loads(path.read_text())["spec"], str(path))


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
    """
    require_pyarrow()
    import sys

    from foreco.experiments.progress import progress_bar

    out_stream = sys.stdout if out is None else out
    folder = prepare_output(spec, output_dir)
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
