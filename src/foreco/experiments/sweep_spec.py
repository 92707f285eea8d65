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

__all__ = ["DEFAULT_LAGS", "SweepSpec", "quick_spec", "run_index", "run_seed_sequence",
           "spec_hash", "spec_json", "sweep_data"]

#: R of the VAR policy when the spec does not say: the accuracy-selected R of the demo
DEFAULT_LAGS = 5
#: spec fields that do not change any number (excluded from the config hash)
_NON_SCIENCE = ("cache_dir", "chunk_size")
#: fields added after the first release: left out of the config hash at these defaults, so the
#: hash (and a resumed results folder) of an older spec stays what it was
#: (``service = "hexp"`` is the law every sweep used before the field existed: the same
#: numbers, so the same hash; ``"exact"`` gives new numbers and a new hash)
_HASH_DEFAULTS = {"train_trajectory": None, "pauses": "split", "robot": "niryo_one",
                  "service": "hexp"}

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
        The AP's service-time law (``foreco.channel.queue.service_law``): ``"hexp"`` (default
        for now), the paper's hyper-exponential (G/HEXP/1/Q; the law of every documented
        sweep, whose hash it keeps); ``"exact"``, the backoff counters a frame actually draws
        (the default once the sweep is regenerated with it, issue 15).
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
    cache_dir: str | None = None  # None: the user's cache folder (datasets.default_cache_dir)
    chunk_size: int | None = None
    period_s: float | None = None
    test_trajectory: str | None = None
    models: tuple[str, ...] = ()
    train_trajectory: str | None = None
    pauses: str = "split"
    robot: str = "niryo_one"
    service: str = "hexp"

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
