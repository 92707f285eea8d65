"""The one contract every forecaster follows, its registry, ``.npz`` persistence and streaming.

A forecaster learns from commands with ``fit(y)`` and predicts the next ``steps`` commands from
the last ``lags`` ones with ``predict(history, steps)``, feeding its own forecasts back for
``steps > 1`` exactly as FoReCo does during a burst of missed commands.

``fit`` takes one stream or a recording made of segments (episodes, runs between pauses): every
model learns from windows inside each segment, pooled, never from a window across the join of
two (a join is a jump no operator made). Segments too short for one window are left out and
reported in ``fit_summary_``. A fitted model records the period and joint names of the
:class:`~foreco.data.Trajectory` segments it learned from (``period_s_``, ``joint_names_``;
None when it was fitted on bare arrays), and its ``.npz`` file keeps them, so that an agent
can refuse a model trained at another period.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from foreco.trajectory import Trajectory, as_trajectory_array, commands_sha256
from foreco.errors import ConfigError, DataError, NotFittedError
from foreco.fileio import atomic_open
from foreco.forecast.model_checks import (  # noqa: F401 (MAX_COMPANION_RADIUS: its old home)
    MAX_COMPANION_RADIUS, check_stable, stored_policy, stored_provenance)

_REGISTRY: dict[str, type["Forecaster"]] = {}
_FORMAT = "foreco-forecaster-v1"


def registered_forecasters() -> dict[str, type["Forecaster"]]:
    """Map of registry name (``"var"``, ``"hold"``, ...) to forecaster class."""
    return dict(_REGISTRY)


def make_forecaster(name: str, **params: Any) -> "Forecaster":
    """Build a registered forecaster by name, e.g. ``make_forecaster("var", lags=20)``."""
    key = name.lower()
    if key not in _REGISTRY:
        raise ConfigError(f"unknown forecaster {name!r}; choose one of {sorted(_REGISTRY)}")
    return _REGISTRY[key](**params)


def check_is_fitted(forecaster: "Forecaster") -> None:
    """Raise :class:`NotFittedError` naming the class if ``forecaster`` has not been fitted."""
    if not getattr(forecaster, "n_features_", None):
        raise NotFittedError(
            f"this {type(forecaster).__name__} is not fitted yet; call fit(y) before predict"
        )


def _plain(value: Any) -> Any:
    return value.item() if isinstance(value, np.generic) else value


def check_lags(lags: Any) -> int:
    """Validate the history length R."""
    if isinstance(lags, bool) or not isinstance(lags, (int, np.integer)) or lags < 1:
        raise ConfigError(f"'lags' must be an int >= 1, got {lags!r}")
    return int(lags)


def _is_segment_list(y: Any) -> bool:
    """True if ``y`` is a list/tuple of segments (Trajectories or 2-D arrays), not rows."""
    return isinstance(y, (list, tuple)) and len(y) > 0 and all(
        isinstance(s, Trajectory) or np.ndim(s) == 2 for s in y)


@dataclass(frozen=True)
class TrainingSegments:
    """Validated training data: float64 segments and what the Trajectories said about them.

    Attributes
    ----------
    arrays : list of ndarray of shape (T_k, d)
    labels : list of int
        Each segment's number (its ``metadata["segment"]`` for a Trajectory that has one,
        else its position in the input), for messages.
    period_s : float or None
        The segments' one period, None unless every segment is a Trajectory.
    joint_names : tuple of str or None
        Their joint names, None unless every segment is a Trajectory.
    """

    arrays: list
    labels: list
    period_s: float | None
    joint_names: tuple[str, ...] | None


def training_segments(y: Any, name: str = "y") -> TrainingSegments:
    """Validate ``y`` (a Trajectory, an array_like (T, d), or a list/tuple of them) as segments.

    Raises
    ------
    DataError
        If a segment is not 2-D or holds NaN/inf, if the segments disagree on the number of
        joints, or if Trajectory segments disagree on the period or the joint names.
    """
    items = list(y) if _is_segment_list(y) else [y]
    single = len(items) == 1 and not _is_segment_list(y)
    arrays, labels = [], []
    for k, item in enumerate(items):
        where = name if single else f"{name}[{k}]"
        arrays.append(as_trajectory_array(item, where, min_rows=0))
        label = item.metadata.get("segment", k) if isinstance(item, Trajectory) else k
        labels.append(int(label) if isinstance(label, (int, np.integer)) else k)
    d = arrays[0].shape[1]
    for k, array in enumerate(arrays):
        if array.shape[1] != d:
            raise DataError(f"'{name}': segment {labels[k]} has {array.shape[1]} joints but "
                            f"segment {labels[0]} has {d}")
    period, names = None, None
    if all(isinstance(item, Trajectory) for item in items):
        period, names = float(items[0].period_s), tuple(items[0].joint_names)
        for k, item in enumerate(items):
            if not math.isclose(item.period_s, period, rel_tol=1e-9):
                raise DataError(f"'{name}': segment {labels[k]} has period {item.period_s:g} s "
                                f"but segment {labels[0]} has {period:g} s; resample them to "
                                f"one period")
            if tuple(item.joint_names) != names:
                raise DataError(f"'{name}': segment {labels[k]} has joints "
                                f"{list(item.joint_names)} but segment {labels[0]} has "
                                f"{list(names)}")
    return TrainingSegments(arrays, labels, period, names)


def window_starts(segments: list[np.ndarray], lags: int, max_windows: int | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The segments stacked, and the start rows of their windows that stay inside a segment.

    A window is R commands and the one after them (``stacked[s:s + R + 1]``); a segment of
    T_k commands has T_k - R of them. With ``max_windows``, at most that many, evenly spaced
    over all the windows in order (one segment: the same choice as over that segment alone).

    Returns
    -------
    stacked : ndarray of shape (sum T_k, d)
    starts : ndarray of int64, shape (N,)
        Row in ``stacked`` of each window's first command, increasing.
    """
    lengths = np.array([len(s) for s in segments], dtype=np.int64)
    counts = np.maximum(lengths - lags, 0)
    first_row = np.concatenate(([0], np.cumsum(lengths)[:-1]))
    first_window = np.concatenate(([0], np.cumsum(counts)))
    total = int(first_window[-1])
    chosen = np.arange(total, dtype=np.int64)
    if max_windows is not None and max_windows < total:
        chosen = np.unique(np.linspace(0, total - 1, max_windows).round().astype(np.int64))
    segment = np.searchsorted(first_window, chosen, side="right") - 1
    stacked = segments[0] if len(segments) == 1 else np.vstack(segments)
    return stacked, first_row[segment] + chosen - first_window[segment]


@dataclass(frozen=True)
class FitSummary:
    """What a fit used (``Forecaster.fit_summary_``), saved with the model.

    Attributes
    ----------
    n_segments : int
        Segments given to ``fit``.
    segments_used, commands_used : int
        Segments long enough for a window, and their commands.
    rows : int
        Windows of R commands plus the next one inside the used segments (a VAR's lagged
        rows): ``sum(T_k - R)``.
    min_length : int
        Shortest usable segment, R + 2 commands.
    left_out : tuple of int
        Numbers of the segments left out (shorter than ``min_length``).
    commands_left_out : int
    period_s : float or None
        Period of the commands (None: bare arrays, unknown).
    note : str
        Anything model specific about what the fit used (empty for most models).
    """

    n_segments: int
    segments_used: int
    commands_used: int
    rows: int
    min_length: int
    left_out: tuple[int, ...] = ()
    commands_left_out: int = 0
    period_s: float | None = None
    note: str = ""

    def describe(self) -> str:
        """``55 segments, 10,600 commands (10,325 rows) at 66.67 ms; 2 segments (14 commands)
        shorter than 7 left out``."""
        def plural(n: int) -> str:
            return f"{n} segment{'s' if n != 1 else ''}"

        text = f"{plural(self.segments_used)}, {self.commands_used:,} commands ({self.rows:,} rows)"
        if self.period_s is not None:
            text += f" at {self.period_s * 1e3:.4g} ms"
        if self.left_out:
            shown = ", ".join(str(k) for k in self.left_out[:10])
            more = f" and {len(self.left_out) - 10} more" if len(self.left_out) > 10 else ""
            text += (f"; {plural(len(self.left_out))} ({self.commands_left_out:,} commands) "
                     f"shorter than {self.min_length} left out (segment "
                     f"{shown}{more})")
        if self.note:
            text += f"; {self.note}"
        return text

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able data."""
        values = asdict(self)
        values["left_out"] = list(self.left_out)
        return values

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> "FitSummary":
        """Inverse of :meth:`to_dict`."""
        return cls(**{**values, "left_out": tuple(values.get("left_out", ()))})


class Forecaster:
    """Base class: subclasses set ``name``, store parameters in ``__init__`` and implement
    ``_fit(y)`` (one segment) or ``_fit_segments(segments)`` (several), and
    ``_predict_next(window)``.

    Attributes
    ----------
    n_features_ : int
        Number of joints d seen in ``fit`` (0 before fitting).
    period_s_ : float or None
        Period of the Trajectory segments the model was fitted on; None when it was fitted on
        bare arrays or loaded from a file that does not record it (unknown).
    joint_names_ : tuple of str or None
        Their joint names, or None (unknown).
    fit_summary_ : FitSummary or None
        Segments and commands the fit used and left out (None: loaded from an old file).
    recovery_policy_ : dict or None
        The calibrated recovery policy stored with the model (``foreco train`` calibrates one,
        :func:`foreco.recovery.calibrate`; :func:`foreco.recovery.policy.policy_to_mapping`
        form), which ``foreco agent`` runs unless told otherwise; None: none stored.
    data_sha256_ : str or None
        :func:`foreco.trajectory.commands_sha256` of the commands ``fit`` was given (every
        segment, used or not): which data produced the model. None: unknown (an old file).
    limits_ : dict or None
        ``{"robot": name, "lower": [...], "upper": [...]}`` (rad): the joint position limits the
        training data were checked against (``foreco train --robot``); ``foreco agent`` warns
        when it bounds commands differently. None: not recorded.
    """

    name: ClassVar[str] = ""
    #: names of constructor parameters, saved with the model
    _param_names: ClassVar[tuple[str, ...]] = ()
    #: names of learned array attributes, saved with the model
    _state_names: ClassVar[tuple[str, ...]] = ()
    #: learned arrays a model file may lack (added after files were written): None when absent
    _optional_state_names: ClassVar[tuple[str, ...]] = ()
    #: True for models that keep learning from the real commands while they arrive: the
    #: recovery core then calls :meth:`observe` on every on-time command (on its own copy)
    online: ClassVar[bool] = False
    n_features_: int = 0
    period_s_: float | None = None
    joint_names_: tuple[str, ...] | None = None
    fit_summary_: FitSummary | None = None
    recovery_policy_: dict | None = None
    data_sha256_: str | None = None
    limits_: dict | None = None

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if cls.name:
            _REGISTRY[cls.name] = cls

    # -- contract -----------------------------------------------------------------------
    @property
    def history_length(self) -> int:
        """Number of past commands R that ``predict`` needs."""
        return check_lags(getattr(self, "lags", 1))

    def get_params(self) -> dict[str, Any]:
        """Constructor parameters (numpy scalars as plain Python values, so they save as JSON)."""
        return {name: _plain(getattr(self, name)) for name in self._param_names}

    def fit(self, y: Any) -> "Forecaster":
        """Learn from commands ``y``; return self.

        Parameters
        ----------
        y : Trajectory, array_like of shape (T, d), or a list/tuple of them
            One stream, or the segments of a recording. The model learns from windows inside
            each segment, pooled, never across the join of two segments. Segments shorter
            than R + 2 commands give no window and are left out (see ``fit_summary_``).

        Raises
        ------
        DataError
            If no segment has R + 2 commands, or the segments disagree on the number of
            joints (or, for Trajectories, on the period or the joint names).
        """
        self._validate_params()
        min_len = self.history_length + 2
        if not _is_segment_list(y):  # one stream: the message names its rows, as always
            as_trajectory_array(y, "y", min_rows=min_len)
        data = training_segments(y, "y")
        used = [k for k, a in enumerate(data.arrays) if len(a) >= min_len]
        if not used:
            longest = max(len(a) for a in data.arrays)
            raise DataError(f"'y': none of the {len(data.arrays)} segments is long enough to "
                            f"fit {type(self).__name__} with R = {self.history_length}: each "
                            f"needs at least {min_len} commands (R + 2), the longest has "
                            f"{longest}")
        arrays = [data.arrays[k] for k in used]
        _check_magnitude(arrays, [data.labels[k] for k in used])
        left = sorted(set(range(len(data.arrays))) - set(used))
        lags = self.history_length
        previous = self.fit_summary_
        self.fit_summary_ = FitSummary(
            n_segments=len(data.arrays), segments_used=len(arrays),
            commands_used=int(sum(len(a) for a in arrays)),
            rows=int(sum(len(a) - lags for a in arrays)), min_length=min_len,
            left_out=tuple(data.labels[k] for k in left),
            commands_left_out=int(sum(len(data.arrays[k]) for k in left)),
            period_s=data.period_s)
        try:
            self._fit_segments(arrays)
            bad = [k for k in self._state_names
                   if not np.all(np.isfinite(np.asarray(getattr(self, k, 0.0), dtype=float)))]
            if bad:
                raise DataError(f"'y': fitting {type(self).__name__} gave non-finite {bad} "
                                "(the data are too large or too collinear to fit)")
        except BaseException:
            self.fit_summary_ = previous
            raise
        self.n_features_ = int(arrays[0].shape[1])
        self.period_s_ = data.period_s
        self.joint_names_ = data.joint_names
        self.data_sha256_ = commands_sha256(data.arrays, data.period_s or 0.0)
        return self

    def predict(self, history: Any, steps: int = 1) -> np.ndarray:
        """Forecast the next ``steps`` commands.

        Parameters
        ----------
        history : array_like of shape (R', d)
            Past commands, oldest first; only the last ``history_length`` rows are used.
        steps : int
            Number of consecutive commands to forecast; forecasts are fed back.

        Returns
        -------
        ndarray of shape (steps, d)
        """
        check_is_fitted(self)
        if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
            raise ValueError(f"'steps' must be an int >= 1, got {steps!r}")
        window = self._check_history(history)
        return self._predict_steps(window, int(steps))

    def predict_batch(self, windows: Any, steps: int = 1) -> np.ndarray:
        """Forecast from many histories at once (used by the accuracy experiment).

        Parameters
        ----------
        windows : array_like of shape (N, R, d)
            N histories of exactly ``history_length`` commands, oldest first.
        steps : int

        Returns
        -------
        ndarray of shape (N, steps, d)
        """
        check_is_fitted(self)
        batch = np.asarray(windows, dtype=np.float64)
        expected = (self.history_length, self.n_features_)
        if batch.ndim != 3 or batch.shape[1:] != expected:
            raise DataError(f"'windows' must have shape (N, {expected[0]}, {expected[1]}), "
                            f"got {batch.shape}")
        if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
            raise ValueError(f"'steps' must be an int >= 1, got {steps!r}")
        out = np.empty((batch.shape[0], int(steps), batch.shape[2]))
        buffer = batch.copy()
        for k in range(int(steps)):
            out[:, k] = self._predict_next_batch(buffer)
            buffer = np.concatenate([buffer[:, 1:], out[:, k:k + 1]], axis=1)
        return out

    def _predict_next_batch(self, windows: np.ndarray) -> np.ndarray:
        """One-step forecasts for (N, R, d) windows -> (N, d); override to vectorise."""
        return np.stack([self._predict_next(w) for w in windows])

    #: True for a model whose burst forecast is a plan made once from the real history
    #: (:meth:`plan`), not its one-step forecast fed back (the recovery rule asks for it)
    plans: ClassVar[bool] = False

    def _check_history(self, history: Any) -> np.ndarray:
        array = as_trajectory_array(history, "history", min_rows=self.history_length)
        if array.shape[1] != self.n_features_:
            raise DataError(
                f"'history' has {array.shape[1]} joints but {type(self).__name__} was fitted "
                f"on {self.n_features_}"
            )
        return np.array(array[-self.history_length:], dtype=np.float64)

    def _predict_steps(self, window: np.ndarray, steps: int) -> np.ndarray:
        out = np.empty((steps, window.shape[1]))
        buffer = window.copy()
        for k in range(steps):
            out[k] = self._predict_next(buffer)
            buffer = np.vstack([buffer[1:], out[k]])
        return out

    # -- subclass hooks -------------------------------------------------------------------
    def _validate_params(self) -> None:
        check_lags(getattr(self, "lags", 1))

    def _fit(self, y: np.ndarray) -> None:
        """Learn from validated float64 (T, d) commands (one segment)."""

    def _fit_segments(self, segments: list[np.ndarray]) -> None:
        """Learn from validated float64 segments, each (T_k, d) with T_k >= R + 2.

        The default fits one segment with :meth:`_fit`; a model that learns nothing (no
        ``_fit`` of its own) accepts any number. Models that learn from several segments
        override this, using windows inside each segment only.
        """
        if len(segments) == 1:
            self._fit(segments[0])
        elif type(self)._fit is not Forecaster._fit:
            raise NotImplementedError(f"{type(self).__name__} cannot fit on several segments: "
                                      f"it must override _fit_segments")

    def _note_fit(self, note: str) -> None:
        """Add a model-specific remark to ``fit_summary_`` (called from a fit hook)."""
        if self.fit_summary_ is not None:
            from dataclasses import replace

            self.fit_summary_ = replace(self.fit_summary_, note=note)

    def _predict_next(self, window: np.ndarray) -> np.ndarray:
        """One-step forecast from the last R commands, window of shape (R, d) -> (d,).

        This is the hot path the recovery core calls; it must not allocate more than it needs
        and must be a pure function of ``window`` and the learned state.
        """
        raise NotImplementedError

    def forecast_spread(self, history: Any) -> np.ndarray | None:
        """How uncertain the one-step forecast from ``history`` is, per joint, or None.

        Optional: a model that can say how much its evidence disagrees about the next command
        returns an ndarray of shape (d,) in the commands' unit (:class:`~foreco.forecast.
        motion_match.MotionMatch`: the weighted standard deviation of its neighbours' moves;
        :class:`~foreco.forecast.var.VAR`: the residuals' standard deviation); the default,
        for models that give none, is None. Along a burst see :meth:`plan_with_spread`.
        """
        return None

    def plan(self, history: Any, steps: int) -> np.ndarray:
        """The commands this model would inject over a burst of ``steps`` misses that starts
        after ``history``, shape (steps, d). By default the chain, ``predict(history, steps)``;
        a model with ``plans = True`` (:class:`~foreco.forecast.motion_match.MotionMatch`)
        forecasts the whole burst from the real history instead, and the recovery rule
        executes that plan rather than feeding its forecasts back."""
        return self.plan_with_spread(history, steps)[0]

    def plan_with_spread(self, history: Any, steps: int) -> tuple[np.ndarray, np.ndarray | None]:
        """:meth:`plan` and its spread, per step and joint (steps, d) in the commands' unit,
        or None for a model that reports none (VAR: its residual covariance propagated along
        the chain; MotionMatch: how much its matches' futures disagree)."""
        check_is_fitted(self)
        if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
            raise ValueError(f"'steps' must be an int >= 1, got {steps!r}")
        return self._plan(self._check_history(history), int(steps))

    def _plan(self, window: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray | None]:
        """:meth:`plan_with_spread` from a validated (R, d) window."""
        return self._predict_steps(window, steps), self.burst_spread(steps)

    def _plan_part(self, window: np.ndarray, start: int, count: int
                   ) -> tuple[np.ndarray, np.ndarray | None]:
        """Rows ``start`` .. ``start + count - 1`` of :meth:`_plan` (the recovery rule makes a
        long plan a part at a time; a model whose rows cost the same made alone overrides)."""
        plan, spread = self._plan(window, start + count)
        return plan[start:], None if spread is None else spread[start:]

    def burst_spread(self, steps: int) -> np.ndarray | None:
        """The spread (steps, d) of a chain after 1 .. ``steps`` misses when it does not
        depend on the history (VAR's), else None (the default)."""
        return None

    def observe(self, window: np.ndarray, actual: np.ndarray) -> None:
        """Learn from one real command ``actual`` (d,) that followed ``window`` (R, d).

        Offline models ignore it. Online models (``online = True``) update their learned state;
        the recovery core calls this on its own copy of the model, once per on-time command
        with R commands of history, so runs from the same fitted model give the same numbers.
        """

    def _after_load(self) -> None:
        """Rebuild derived state after :func:`load_forecaster` restored the learned arrays."""

    def _expected_state_shapes(self) -> dict[str, tuple[int, ...]]:
        """Shape of each learned array for this model's parameters and ``n_features_``."""
        return {}

    # -- persistence ----------------------------------------------------------------------
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write parameters and learned arrays to an ``.npz`` file atomically (no pickle)."""
        check_is_fitted(self)
        from foreco._version import __version__

        target = Path(path)
        header = {
            "format": _FORMAT,
            "class": self.name,
            "params": self.get_params(),
            "n_features": self.n_features_,
            "period_s": self.period_s_,
            "joint_names": None if self.joint_names_ is None else list(self.joint_names_),
            "fit_summary": None if self.fit_summary_ is None else self.fit_summary_.to_dict(),
            "foreco_version": __version__,
            "recovery_policy": self.recovery_policy_,
            "data_sha256": self.data_sha256_,
            "limits": self.limits_,
        }
        arrays = {f"state_{k}": np.asarray(getattr(self, k)) for k in self._state_names}
        arrays.update({f"state_{k}": np.asarray(getattr(self, k))
                       for k in self._optional_state_names if getattr(self, k, None) is not None})
        arrays["header"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
        with atomic_open(target) as handle:
            np.savez(handle, **arrays)
        return target

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> "Forecaster":
        """Read a model written by :meth:`save`; ``Forecaster.load`` dispatches on the class."""
        return load_forecaster(path, expected=None if cls is Forecaster else cls)

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"{type(self).__name__}({params})"


#: joint positions beyond this (rad) are not joint positions (a unit or parsing error); their
#: squares overflow the least-squares fit long before a double does
MAX_JOINT_MAGNITUDE = 1e6


def _check_magnitude(arrays: list[np.ndarray], labels: list[Any]) -> None:
    for label, a in zip(labels, arrays):
        peak = float(np.max(np.abs(a))) if a.size else 0.0
        if peak > MAX_JOINT_MAGNITUDE:
            row, col = np.unravel_index(int(np.argmax(np.abs(a))), a.shape)
            raise DataError(f"'y': segment {label} row {row} joint {col} is {a[row, col]:.6g}, "
                            f"beyond {MAX_JOINT_MAGNITUDE:g} rad: not a joint position (wrong "
                            "unit or column?)")


def load_forecaster(path: str | os.PathLike[str], expected: type | None = None) -> Forecaster:
    """Load any forecaster saved with :meth:`Forecaster.save`."""
    source = Path(path)
    if not source.is_file():
        raise DataError(f"model file {str(source)!r} does not exist")
    try:
        with np.load(source, allow_pickle=False) as archive:
            header = json.loads(bytes(archive["header"]).decode())
            state = {k[len("state_"):]: archive[k] for k in archive.files if k.startswith("state_")}
    except (OSError, ValueError, KeyError) as exc:
        raise DataError(f"model file {str(source)!r} is not a foreco model: {exc}") from exc
    if header.get("format") != _FORMAT:
        raise DataError(f"model file {str(source)!r} has format {header.get('format')!r}, "
                        f"expected {_FORMAT!r}")
    cls = _REGISTRY.get(header.get("class", ""))
    if cls is None:
        raise DataError(f"model file {str(source)!r} holds unknown forecaster "
                        f"{header.get('class')!r}")
    if expected is not None and not issubclass(cls, expected):
        raise DataError(f"model file {str(source)!r} holds a {cls.__name__}, "
                        f"not a {expected.__name__}")
    try:
        model = cls(**header["params"])
        model._validate_params()
        model.n_features_ = int(header["n_features"])
    except (TypeError, ValueError) as exc:
        raise DataError(f"model file {str(source)!r} has invalid parameters: {exc}") from exc
    model.period_s_, model.joint_names_, model.fit_summary_ = _training_record(
        header, model.n_features_, str(source))
    missing = sorted(set(cls._state_names) - set(state))
    if missing:
        raise DataError(f"model file {str(source)!r} lacks the learned arrays {missing}")
    for key, shape in model._expected_state_shapes().items():
        if key not in state and key in cls._optional_state_names:
            continue
        if state[key].shape != shape:
            raise DataError(f"model file {str(source)!r}: '{key}' has shape "
                            f"{state[key].shape}, expected {shape}")
    optional = [k for k in cls._optional_state_names if k in state]
    for key in (*cls._state_names, *optional):
        if not np.all(np.isfinite(state[key])):
            raise DataError(f"model file {str(source)!r}: '{key}' holds non-finite values")
        setattr(model, key, state[key])
    model._after_load()
    model.recovery_policy_ = stored_policy(header, str(source))
    model.data_sha256_, model.limits_ = stored_provenance(header, model.n_features_, str(source))
    check_stable(model, str(source))
    return model


def _training_record(header: dict[str, Any], d: int, source: str
                     ) -> tuple[float | None, tuple[str, ...] | None, FitSummary | None]:
    """Period, joint names and fit summary of a model file's header (missing: unknown)."""
    period = header.get("period_s")
    if period is not None:
        if isinstance(period, bool) or not isinstance(period, (int, float)) \
                or not math.isfinite(period) or period <= 0:
            raise DataError(f"model file {source!r}: 'period_s' must be a number > 0 or null, "
                            f"got {period!r}")
        period = float(period)
    names = header.get("joint_names")
    if names is not None:
        if not isinstance(names, list) or len(names) != d \
                or not all(isinstance(n, str) for n in names):
            raise DataError(f"model file {source!r}: 'joint_names' must be {d} names, "
                            f"got {names!r}")
        names = tuple(names)
    summary = header.get("fit_summary")
    try:
        if summary is not None:
            if not isinstance(summary, dict):
                raise TypeError(f"expected a table, got {summary!r}")
            summary = FitSummary.from_dict(summary)
    except TypeError as exc:
        raise DataError(f"model file {source!r}: 'fit_summary' is invalid: {exc}") from None
    return period, names, summary


class ForecastStream:
    """Streaming form of a fitted forecaster: a ring buffer of the last R commands.

    ``push(q)`` appends an executed command; ``forecast(steps)`` predicts from the buffer.
    """

    def __init__(self, forecaster: Forecaster) -> None:
        check_is_fitted(forecaster)
        self.forecaster = forecaster
        self._lags = forecaster.history_length
        self._ring = np.zeros((self._lags, forecaster.n_features_))
        self._count = 0

    @property
    def ready(self) -> bool:
        """True once R commands have been pushed."""
        return self._count >= self._lags

    def push(self, q: np.ndarray) -> None:
        """Append one command of shape (d,)."""
        self._ring[self._count % self._lags] = q
        self._count += 1

    def window(self) -> np.ndarray:
        """The buffered commands, oldest first, shape (min(count, R), d)."""
        n = min(self._count, self._lags)
        start = self._count - n
        idx = np.arange(start, self._count) % self._lags
        return self._ring[idx]

    def forecast(self, steps: int = 1) -> np.ndarray:
        """Forecast ``steps`` commands from the buffer; needs :attr:`ready`."""
        if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
            raise ValueError(f"'steps' must be an int >= 1, got {steps!r}")
        if not self.ready:
            raise NotFittedError(f"stream holds {self._count} commands, needs {self._lags}")
        return self.forecaster._predict_steps(self.window(), steps)
