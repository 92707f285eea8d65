"""Forecast accuracy against the forecasting window (the paper's Fig. "forecast accuracy for
different forecasting windows").

Train on the first ``alpha`` of the experienced operator (or the training segments of a
recording), test on the last ``beta`` of the inexperienced one (or the test segments). From
``n_origins`` random points of the test recording, each model forecasts ``max_horizon``
consecutive commands from the true last R commands, feeding its forecasts back (what FoReCo
does during a burst). An origin's history (the largest R of the grid) and its window both lie
inside ONE segment, never across a join; the origins are drawn uniformly, without
replacement, from every such point of every segment, and a segment shorter than
``max(lags) + max_horizon`` commands has none (reported in :attr:`AccuracyResult.notes`).
The RMSE for window w is over all w forecast commands of the window, in radians (all joints)
and in millimetres (end effector). For every model the best R in the lag grid is the one with
the lowest mean end-effector RMSE over windows 1..max_horizon. A moving average over R = 1 is
Hold, so MA's grid starts at R = 2 to stay a distinct baseline.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator, Sequence

import numpy as np

from foreco.data.recording import as_segments, check_same_period
from foreco.data.trajectory import Trajectory
from foreco.errors import ConfigError
from foreco.forecast.base import Forecaster, make_forecaster, registered_forecasters
from foreco.progress import progress_bar

#: models with a fixed history (Hold R = 1, ConstantVelocity R = 2) are evaluated once
_LAG_FREE = {"hold": 1, "cv": 2}
#: smallest R worth evaluating: a moving average over R = 1 is Hold, so MA starts at R = 2
_MIN_LAGS = {"ma": 2}


@dataclass(frozen=True)
class AccuracyConfig:
    """Settings of the accuracy experiment."""

    models: tuple[str, ...] = ("hold", "ma", "var", "cv", "kalman", "es")
    lags: tuple[int, ...] = tuple(range(1, 21))
    #: lag grids that replace ``lags`` for models whose fit is slow (ES fits 6 statsmodels
    #: models; its parameters do not depend on R) or whose window is a filter's run-in
    model_lags: dict[str, tuple[int, ...]] = field(default_factory=lambda: {
        "kalman": (5, 10, 20), "es": (10,), "seq2seq": (5,)})
    max_horizon: int = 25
    alpha: float = 0.8
    beta: float = 0.2
    n_origins: int = 4000
    seed: int = 0

    def __post_init__(self) -> None:
        known = registered_forecasters()
        for name in self.models:
            if name not in known:
                raise ConfigError(f"accuracy.models: unknown forecaster {name!r}; "
                                  f"choose from {sorted(known)}")
        if not self.lags or any(not isinstance(r, int) or r < 1 for r in self.lags):
            raise ConfigError(f"accuracy.lags must be ints >= 1, got {self.lags!r}")
        if not isinstance(self.model_lags, dict):
            raise ConfigError(f"accuracy.model_lags must be a table of model = [R, ...], "
                              f"got {self.model_lags!r}")
        for name, grid in self.model_lags.items():
            if (not isinstance(grid, (list, tuple)) or not grid
                    or any(isinstance(r, bool) or not isinstance(r, int) or r < 1 for r in grid)):
                raise ConfigError(f"accuracy.model_lags.{name} must be ints >= 1, got {grid!r}")
        object.__setattr__(self, "model_lags", {k: tuple(v) for k, v in self.model_lags.items()})
        if not isinstance(self.max_horizon, int) or self.max_horizon < 1:
            raise ConfigError(f"accuracy.max_horizon must be an int >= 1, got {self.max_horizon!r}")
        for name in ("alpha", "beta"):
            value = getattr(self, name)
            if not 0.0 < value < 1.0:
                raise ConfigError(f"accuracy.{name} must be in (0, 1), got {value!r}")
        if not isinstance(self.n_origins, int) or self.n_origins < 1:
            raise ConfigError(f"accuracy.n_origins must be an int >= 1, got {self.n_origins!r}")


@dataclass(frozen=True)
class AccuracyResult:
    """Per (model, R): RMSE for windows 1..H.

    Attributes
    ----------
    rmse_mm : dict mapping (model, R) to ndarray of shape (H,)
    rmse_rad : dict mapping (model, R) to ndarray of shape (H,)
    best_lags : dict mapping model to its best R
    n_origins : int
        Origins evaluated (``min(config.n_origins, eligible_origins)``).
    eligible_origins : int
        Points of the test recording with a full history and window inside their segment.
    n_segments, eligible_segments : int
        Segments of the test recording, and those with at least one eligible origin.
    notes : tuple of str
        Segments left out and why (empty when every segment had origins).
    """

    config: AccuracyConfig
    rmse_mm: dict[tuple[str, int], np.ndarray]
    rmse_rad: dict[tuple[str, int], np.ndarray]
    best_lags: dict[str, int] = field(default_factory=dict)
    n_origins: int = 0
    eligible_origins: int = 0
    n_segments: int = 1
    eligible_segments: int = 1
    notes: tuple[str, ...] = ()

    def best_curve(self, model: str, unit: str = "mm") -> np.ndarray:
        """RMSE against window (shape (H,)) at the model's best R."""
        table = self.rmse_mm if unit == "mm" else self.rmse_rad
        return table[(model, self.best_lags[model])]


def candidate_lags(model: str, lags: tuple[int, ...],
                   model_lags: dict[str, tuple[int, ...]] | None = None) -> tuple[int, ...]:
    """The R values worth evaluating for ``model``."""
    if model in _LAG_FREE:
        return (_LAG_FREE[model],)
    if model_lags and model in model_lags:
        return tuple(model_lags[model])
    useful = tuple(r for r in lags if r >= _MIN_LAGS.get(model, 1))
    if not useful:
        raise ConfigError(f"accuracy.lags {lags!r} has no R >= {_MIN_LAGS[model]} for {model!r}")
    return useful


def build_model(model: str, lags: int) -> Forecaster:
    """An unfitted forecaster of registry name ``model`` with history R = ``lags``."""
    return make_forecaster(model) if model in _LAG_FREE else make_forecaster(model, lags=lags)


def window_rmse(pred: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Cumulative-window RMSE.

    Parameters
    ----------
    pred, truth : ndarray of shape (N, H, k)

    Returns
    -------
    ndarray of shape (H,)
        Entry w-1 is the RMSE over the first w forecast steps of every origin.
    """
    per_step = np.mean(np.sum((pred - truth) ** 2, axis=2), axis=0)  # (H,)
    return np.sqrt(np.cumsum(per_step) / np.arange(1, per_step.size + 1))


def origin_candidates(lengths: Sequence[int], history: int, horizon: int
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Every admissible origin of segments of ``lengths`` laid end to end.

    Origin ``o`` (an index into the concatenation) is admissible when its ``history`` commands
    before and its ``horizon`` commands from ``o`` on lie in the same segment.

    Returns
    -------
    origins : ndarray of int, shape (N,)
        Indices into the concatenated segments, increasing.
    per_segment : ndarray of int, shape (n_segments,)
        How many of them each segment has.
    """
    offsets = np.concatenate([[0], np.cumsum(lengths)])
    parts = [np.arange(offsets[k] + history, offsets[k + 1] - horizon + 1)
             for k in range(len(lengths))]
    per_segment = np.array([p.size for p in parts], dtype=np.int64)
    return np.concatenate(parts).astype(np.int64), per_segment


def _fit_input(train: Trajectory | Sequence[Trajectory]) -> Any:
    """What ``Forecaster.fit`` gets: a Trajectory, or the list of training segments."""
    segments = as_segments(train, "train")
    return segments[0] if len(segments) == 1 else segments


def can_fork() -> bool:
    """Whether :func:`fork_map` runs tasks on forked processes here (Linux: fork is safe with
    numpy and the compiled kernels; elsewhere the tasks run in-process)."""
    import multiprocessing
    import sys

    return sys.platform.startswith("linux") and "fork" in multiprocessing.get_all_start_methods()


def _openblas_threads() -> list[tuple[Any, Any]]:
    """``(set_num_threads, get_num_threads)`` of every OpenBLAS numpy and scipy loaded (found
    in ``/proc/self/maps``; empty where there is none or no such file)."""
    import ctypes

    try:
        with open("/proc/self/maps") as maps:
            libs = sorted({line.split()[-1] for line in maps
                           if "openblas" in line.lower() and ".so" in line.split()[-1]})
    except OSError:
        return []
    found = []
    for lib in libs:
        try:
            handle = ctypes.CDLL(lib)
        except OSError:
            continue
        for prefix, suffix in (("scipy_openblas", "64_"), ("openblas", "64_"),
                               ("scipy_openblas", ""), ("openblas", "")):
            setter = getattr(handle, f"{prefix}_set_num_threads{suffix}", None)
            getter = getattr(handle, f"{prefix}_get_num_threads{suffix}", None)
            if setter is not None and getter is not None:
                found.append((setter, getter))
                break
    return found


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """Run the block with one BLAS thread (restored afterwards).

    The accuracy jobs run on one BLAS thread wherever they run, in this process or on
    :func:`fork_map`'s workers, so their numbers do not depend on the number of workers (a
    large least-squares fit on two OpenBLAS threads rounds differently, in the 11th digit);
    and workers that are themselves the parallelism do not spin two BLAS threads each on the
    same cores. Best effort: nothing happens where OpenBLAS is not found."""
    libs = _openblas_threads()
    previous = [(setter, int(getter())) for setter, getter in libs]
    for setter, _ in libs:
        setter(1)
    try:
        yield
    finally:
        for setter, threads in previous:
            setter(threads)


def _worker_start(parent_pid: int) -> None:
    from foreco.experiments.local_executor import _die_with_parent

    _die_with_parent(parent_pid, True)
    for setter, _ in _openblas_threads():   # the workers are the parallelism
        setter(1)


def fork_map(fn: Callable[[Any], Any], tasks: Sequence[Any], workers: int = 1
             ) -> Any:
    """Yield ``(index, fn(tasks[index]))`` for every task, in completion order.

    With ``workers > 1`` (and :func:`can_fork`), on that many forked processes: they inherit
    the caller's state (module globals set before the call, e.g. the experiment's data), so
    only the task and its result are pickled. Each task must compute the same result wherever
    it runs; callers put the results back in task order, so the output does not depend on the
    number of workers. Workers end with the parent; an exception stops them at once.
    """
    import os

    tasks = list(tasks)
    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
        raise ConfigError(f"'workers' must be an int >= 1, got {workers!r}")
    if workers == 1 or len(tasks) <= 1 or not can_fork():
        for index, task in enumerate(tasks):
            yield index, fn(task)
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from foreco.experiments.local_executor import _stop_pool

    pool = ProcessPoolExecutor(max_workers=min(workers, len(tasks)),
                               mp_context=multiprocessing.get_context("fork"),
                               initializer=_worker_start, initargs=(os.getpid(),))
    futures: dict[Any, int] = {}
    done = False
    try:
        futures = {pool.submit(fn, task): index for index, task in enumerate(tasks)}
        for future in as_completed(futures):
            yield futures[future], future.result()
        done = True
    finally:
        if done:
            pool.shutdown(wait=True)
        else:
            _stop_pool(pool, list(futures))


#: the running accuracy experiment, inherited by :func:`fork_map`'s workers
_STATE: dict[str, Any] = {}


def _accuracy_job(index: int) -> tuple[np.ndarray, np.ndarray, Forecaster]:
    """One (model, R) of the running experiment: RMSE per window (mm, rad) and the model."""
    s = _STATE
    model_name, lags = s["jobs"][index]
    q, origins, h, max_lag = s["q"], s["origins"], s["h"], s["max_lag"]
    model = s["fit"](model_name, lags) if s["fit"] is not None else \
        build_model(model_name, lags).fit(s["fit_data"])
    if model.history_length > max_lag:
        raise ConfigError(f"{model_name} at R = {lags} needs {model.history_length} "
                          f"commands of history, more than the {max_lag} every origin has")
    windows = q[origins[:, None] + np.arange(-model.history_length, 0)]  # (N, R, d)
    pred_q = model.predict_batch(windows, h)
    pred_xyz = s["fk"](pred_q.reshape(-1, q.shape[1])).reshape(s["truth_xyz"].shape)
    return (window_rmse(pred_xyz, s["truth_xyz"]) * 1e3,
            window_rmse(pred_q, s["truth_q"]) / np.sqrt(q.shape[1]), model)


def _job_cost(model: str, lags: int) -> float:
    """A rough relative cost, to start the slow jobs first (ES fits 6 statsmodels models)."""
    return {"es": 400.0, "seq2seq": 1e4, "kalman": 60.0}.get(model, float(lags * lags + 1))


def run_accuracy(train: Trajectory | Sequence[Trajectory],
                 test: Trajectory | Sequence[Trajectory],
                 forward_kinematics: Callable[[np.ndarray], np.ndarray],
                 config: AccuracyConfig = AccuracyConfig(), show_progress: bool = True,
                 fit: Callable[[str, int], Forecaster] | None = None, *,
                 workers: int = 1,
                 fitted: dict[tuple[str, int], Forecaster] | None = None) -> AccuracyResult:
    """Evaluate every model and R of ``config`` (see the module docstring).

    Parameters
    ----------
    train : Trajectory or list of Trajectory
        Training commands (already the alpha share), one or more segments; passed to each
        model's ``fit``, which fits inside each segment.
    test : Trajectory or list of Trajectory
        Test commands (already the beta share), one or more segments at one period.
    forward_kinematics : callable or robot
        ``(N, d) -> (N, 3)`` end-effector positions in metres (or an object with
        ``forward_kinematics``).
    fit : callable, optional
        ``fit(model, R) -> fitted Forecaster``, replacing ``build_model(model, R).fit(train)``
        (e.g. to reuse fitted models or fit with options).
    workers : int
        Processes the (model, R) jobs run on (:func:`fork_map`; 1: in this process). Every
        job computes the same numbers wherever it runs, so the result does not depend on it.
    fitted : dict, optional
        Filled with every fitted model by ``(model, R)`` (e.g. to run the best ones without
        fitting them again).
    """
    if callable(getattr(forward_kinematics, "forward_kinematics", None)):
        forward_kinematics = forward_kinematics.forward_kinematics
    segments = as_segments(test, "test")
    check_same_period(segments, "test")
    fit_data = None if fit is not None else _fit_input(train)
    max_lag = max(r for m in config.models
                  for r in candidate_lags(m, config.lags, config.model_lags))
    h = config.max_horizon
    lengths = [len(s) for s in segments]
    valid, per_segment = origin_candidates(lengths, max_lag, h)
    if valid.size == 0:
        raise ConfigError(f"no segment of the test recording ({len(segments)} segment(s), the "
                          f"longest {max(lengths)} commands) holds max(lags) + max_horizon = "
                          f"{max_lag + h} commands, which the accuracy experiment needs")
    notes: tuple[str, ...] = ()
    left = np.flatnonzero(per_segment == 0)
    if left.size:
        names = ", ".join(str(segments[k].metadata.get("segment", k)) for k in left[:10])
        more = f" (and {left.size - 10} more)" if left.size > 10 else ""
        notes = (f"accuracy: {left.size} of {len(segments)} test segment(s) "
                 f"({sum(lengths[k] for k in left)} commands) are shorter than max(lags) + "
                 f"max_horizon = {max_lag + h} commands and have no origin: segment(s) "
                 f"{names}{more}",)
    rng = np.random.default_rng(config.seed)
    origins = np.sort(rng.choice(valid, size=min(config.n_origins, valid.size), replace=False))
    q = np.concatenate([s.q for s in segments]) if len(segments) > 1 else segments[0].q
    truth_q = q[origins[:, None] + np.arange(h)]  # (N, H, d)
    truth_xyz = forward_kinematics(truth_q.reshape(-1, q.shape[1])).reshape(len(origins), h, 3)
    jobs = [(m, r) for m in config.models
            for r in candidate_lags(m, config.lags, config.model_lags)]
    # the slow jobs first (with several workers the last one to finish is then a short one);
    # the results go back in job order, so nothing depends on the order they ran in
    order = sorted(range(len(jobs)), key=lambda j: -_job_cost(*jobs[j])) if workers > 1 \
        else list(range(len(jobs)))
    _STATE.update(jobs=jobs, q=q, origins=origins, h=h, max_lag=max_lag, fit=fit,
                  fit_data=fit_data, fk=forward_kinematics, truth_q=truth_q,
                  truth_xyz=truth_xyz)
    done: dict[int, tuple[np.ndarray, np.ndarray, Forecaster]] = {}
    try:
        with one_blas_thread():
            for k, out in progress_bar(fork_map(_accuracy_job, order, workers),
                                       "accuracy: fit + forecast", show_progress,
                                       total=len(jobs)):
                done[order[k]] = out
    finally:
        _STATE.clear()
    rmse_mm: dict[tuple[str, int], np.ndarray] = {}
    rmse_rad: dict[tuple[str, int], np.ndarray] = {}
    for j, job in enumerate(jobs):
        rmse_mm[job], rmse_rad[job], model = done[j]
        if fitted is not None:
            fitted[job] = model
    best = {m: min(candidate_lags(m, config.lags, config.model_lags),
                   key=lambda r: float(rmse_mm[(m, r)].mean()))
            for m in config.models}
    return AccuracyResult(config, rmse_mm, rmse_rad, best, n_origins=int(origins.size),
                          eligible_origins=int(valid.size), n_segments=len(segments),
                          eligible_segments=int(np.count_nonzero(per_segment)), notes=notes)


def accuracy_table(result: AccuracyResult, windows: tuple[int, ...] = (1, 5, 10, 25)) -> list[dict[str, Any]]:
    """Rows for the report: each model at its best R, RMSE at selected windows."""
    rows = []
    for model in result.config.models:
        mm, rad = result.best_curve(model, "mm"), result.best_curve(model, "rad")
        row: dict[str, Any] = {"model": model, "best R": result.best_lags[model]}
        for w in windows:
            if w <= mm.size:
                row[f"w={w} mm"] = float(mm[w - 1])
                row[f"w={w} rad"] = float(rad[w - 1])
        rows.append(row)
    return rows
