"""The sweep's specification: :class:`SweepSpec`, its config hash and JSON, the seed of each run,
and the recordings it runs on (loaded once per process).

Split out of :mod:`foreco.experiments.sweep` (which re-exports every name) so that the results
store (:mod:`foreco.experiments.sweep_store`) and the report can read a spec without importing
the sweep's driver: the driver imports them, never the other way round.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from foreco.config import config_hash, config_to_dict
from foreco.errors import ConfigError
from foreco.experiments.sweep_data import SYNTHETIC_PERIOD_S, SweepData, load_sweep_data

__all__ = ["DEFAULT_LAGS", "SweepSpec", "cell_trace", "cell_trace_files", "check_delay_traces",
           "quick_spec", "run_index", "run_seed_sequence", "spec_hash", "spec_json",
           "sweep_data"]

#: R of the VAR policy when the spec does not say: the accuracy-selected R of the demo
DEFAULT_LAGS = 5
#: spec fields that do not change any number (excluded from the config hash)
_NON_SCIENCE = ("cache_dir", "chunk_size")
#: fields added after the first release: left out of the config hash at these defaults, so the
#: hash (and a resumed results folder) of an older spec stays what it was
#: (``service = "exact"`` is the default law since issue 15; the channel model's revision,
#: ``foreco.channel.ieee80211.MODEL_REVISION``, enters the hash too, so a folder made with
#: another model revision is never resumed with this one)
_HASH_DEFAULTS = {"train_trajectory": None, "pauses": "split", "robot": "niryo_one",
                  "service": "exact", "delay_traces": None}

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
    service : str
        The AP's service-time law (``foreco.channel.queue.service_law``): ``"exact"``
        (default), the backoff counters a frame actually draws; ``"hexp"``, the paper's
        hyper-exponential (G/HEXP/1/Q), which overstates the delay tail (docs/queue.md).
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
    delay_traces : str, optional
        A folder of recorded delay traces, one per cell: its ``manifest.json``
        (:func:`foreco.channel.trace.write_trace_manifest`) maps every ``(robots, t_if_s,
        p_if)`` of the grid to a send/receive CSV in the folder
        (:func:`foreco.channel.trace.load_delay_trace`). Each repetition then replays its
        cell's trace from a random start drawn from the run's seed
        (:func:`foreco.channel.trace.trace_delays`) instead of drawing from the 802.11 model
        and the AP queue (``profile``, ``queue_size``, ``transport_delay_s`` and ``service``
        are then unused); the deadline, policies and metrics are unchanged. Every cell must
        have a trace, recorded at the sweep's period (5 %); checked before any work. The
        trace files' contents enter the config hash. None (default): the model.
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
    cache_dir: str | None = None  # None: the user's cache folder (datasets.default_cache_dir)
    chunk_size: int | None = None
    period_s: float | None = None
    test_trajectory: str | None = None
    models: tuple[str, ...] = ()
    train_trajectory: str | None = None
    pauses: str = "split"
    robot: str = "niryo_one"
    service: str = "exact"
    delay_traces: str | None = None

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
        if self.service not in ("exact", "hexp"):
            raise ConfigError(f"sweep.service must be 'exact' or 'hexp', got {self.service!r}")
        if not isinstance(self.robot, str) or not self.robot:
            raise ConfigError(f"sweep.robot must be a robot name or URDF path, got {self.robot!r}")
        if self.delay_traces is not None and (not isinstance(self.delay_traces, str)
                                              or not self.delay_traces.strip()):
            raise ConfigError(f"sweep.delay_traces must be the path of a trace folder (with "
                              f"a manifest.json) or left out, got {self.delay_traces!r}")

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
    if spec.delay_traces is None:   # the model draws the delays: its revision changes them
        from foreco.channel.ieee80211 import MODEL_REVISION

        plain["channel_model_revision"] = MODEL_REVISION
    if plain["period_s"] is None and spec.test_trajectory is None \
            and spec.train_trajectory is None:
        plain["period_s"] = SYNTHETIC_PERIOD_S  # the same numbers as the explicit 20 ms
    files = [f for f in (spec.test_trajectory, *spec.models) if f]
    if spec.train_trajectory:
        files.append(spec.train_trajectory)
    plain["input_sha256"] = [_file_digest(f) for f in files]
    if spec.delay_traces is not None:   # the trace of every cell, in cell order
        plain["delay_traces_sha256"] = [_cached_digest(p) for p in cell_trace_files(spec)]
    return config_hash(plain)


_DIGESTS: dict[tuple[str, int, int], str] = {}


def _cached_digest(path: Path) -> str:
    """:func:`_file_digest` of a trace file, remembered by (path, size, mtime): the hash is
    taken per cell task, and a grid's traces can be gigabytes."""
    try:
        stat = path.stat()
    except OSError as exc:
        raise ConfigError(f"sweep: cannot read input file {str(path)!r}: {exc}") from exc
    key = (str(path.resolve()), stat.st_size, stat.st_mtime_ns)
    if key not in _DIGESTS:
        if len(_DIGESTS) > 4096:
            _DIGESTS.clear()
        _DIGESTS[key] = _file_digest(str(path))
    return _DIGESTS[key]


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


def _cell_text(cell: tuple[int, float, float]) -> str:
    return f"(robots={cell[0]}, t_if_s={cell[1]:g}, p_if={cell[2]:g})"


def cell_trace_files(spec: SweepSpec) -> list[Path]:
    """The trace file of every cell of ``spec``'s grid, in cell order (``spec.delay_traces``
    set): its manifest read, every cell matched (floats to a relative 1e-9), every file there.

    Raises
    ------
    ConfigError
        Naming ``sweep.delay_traces`` and its value: no folder or manifest, a malformed
        manifest, the first cell without a trace (and how many lack one), a missing file.
    """
    from foreco.channel.trace import MANIFEST_NAME, find_cell_trace, read_trace_manifest
    from foreco.errors import DataError

    folder = spec.delay_traces
    if folder is None:
        raise ConfigError("sweep.delay_traces is not set")
    where = f"sweep.delay_traces = {folder!r}"
    try:
        manifest = read_trace_manifest(folder)
    except (ConfigError, DataError) as exc:
        raise ConfigError(f"{where}: {exc}") from None
    files: list[Path | None] = [find_cell_trace(manifest, *spec.cell(c))
                                for c in range(spec.n_cells)]
    missing = [c for c, f in enumerate(files) if f is None]
    if missing:
        raise ConfigError(f"{where}: {Path(folder) / MANIFEST_NAME} has no trace for cell "
                          f"{_cell_text(spec.cell(missing[0]))} ({len(missing)} of the "
                          f"grid's {spec.n_cells} cells have none)")
    for c, path in enumerate(files):
        if not path.is_file():  # type: ignore[union-attr]
            raise ConfigError(f"{where}: the trace file {str(path)!r} of cell "
                              f"{_cell_text(spec.cell(c))} does not exist")
    return files  # type: ignore[return-value]


#: loaded traces of this process, by (path, size, mtime); one trace folder at a time
_TRACES: dict[tuple[str, int, int], Any] = {}
_TRACE_FOLDER: list[str] = []


def _load_trace(path: Path, cell: tuple[int, float, float], folder: str) -> Any:
    from foreco.channel.trace import load_delay_trace
    from foreco.errors import DataError

    root = str(Path(folder).resolve())
    if _TRACE_FOLDER != [root]:
        _TRACES.clear()
        _TRACE_FOLDER[:] = [root]
    try:
        stat = path.stat()
        key = (str(path.resolve()), stat.st_size, stat.st_mtime_ns)
        if key not in _TRACES:
            _TRACES[key] = load_delay_trace(path)
    except (OSError, DataError) as exc:
        raise DataError(f"sweep.delay_traces = {folder!r}: the trace of cell "
                        f"{_cell_text(cell)}: {exc}") from None
    return _TRACES[key]


def cell_trace(spec: SweepSpec, cell_index: int) -> Any:
    """The (cached) :class:`~foreco.channel.trace.DelayTrace` of one cell of ``spec``."""
    path = cell_trace_files(spec)[int(cell_index)]
    return _load_trace(path, spec.cell(int(cell_index)), str(spec.delay_traces))


def check_delay_traces(spec: SweepSpec, period_s: float) -> None:
    """Before any work: every cell's trace is there, loads, and was recorded at ``period_s``
    (the rule of :func:`foreco.channel.trace.trace_delays`: within 5 %). Does nothing when
    ``spec.delay_traces`` is None. Every trace stays loaded (:func:`cell_trace`).

    Raises
    ------
    ConfigError, DataError
        Naming ``sweep.delay_traces``, the cell and the file.
    """
    if spec.delay_traces is None:
        return
    from foreco.channel.trace import trace_delays

    for c, path in enumerate(cell_trace_files(spec)):
        trace = _load_trace(path, spec.cell(c), spec.delay_traces)
        try:
            trace_delays(trace, 0, period_s=float(period_s))
        except ConfigError:
            raise ConfigError(f"sweep.delay_traces = {spec.delay_traces!r}: the trace "
                              f"{str(path)!r} of cell {_cell_text(spec.cell(c))} was recorded "
                              f"every {trace.period_s * 1e3:g} ms, but the sweep runs every "
                              f"{float(period_s) * 1e3:g} ms (sweep.period_s)") from None


def spec_json(spec: SweepSpec) -> str:
    """The spec, its hash and the package version as JSON."""
    from foreco._version import __version__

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
