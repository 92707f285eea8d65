"""The one contract every forecaster follows, its registry, ``.npz`` persistence and streaming.

A forecaster learns from commands with ``fit(y)`` and predicts the next ``steps`` commands from
the last ``lags`` ones with ``predict(history, steps)``, feeding its own forecasts back for
``steps > 1`` exactly as FoReCo does during a burst of missed commands.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from foreco.data.trajectory import as_trajectory_array
from foreco.errors import ConfigError, DataError, NotFittedError
from foreco.fileio import atomic_open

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


class Forecaster:
    """Base class: subclasses set ``name``, store parameters in ``__init__`` and implement
    ``_fit(y)`` and ``_predict_next(window)``.

    Attributes
    ----------
    n_features_ : int
        Number of joints d seen in ``fit`` (0 before fitting).
    """

    name: ClassVar[str] = ""
    #: names of constructor parameters, saved with the model
    _param_names: ClassVar[tuple[str, ...]] = ()
    #: names of learned array attributes, saved with the model
    _state_names: ClassVar[tuple[str, ...]] = ()
    #: True for models that keep learning from the real commands while they arrive: the
    #: recovery core then calls :meth:`observe` on every on-time command (on its own copy)
    online: ClassVar[bool] = False
    n_features_: int = 0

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
        """Learn from commands ``y`` (a Trajectory or array_like of shape (T, d)); return self."""
        self._validate_params()
        array = as_trajectory_array(y, "y", min_rows=self.history_length + 2)
        self._fit(array)
        self.n_features_ = int(array.shape[1])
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
        """Learn from validated float64 (T, d) commands."""

    def _predict_next(self, window: np.ndarray) -> np.ndarray:
        """One-step forecast from the last R commands, window of shape (R, d) -> (d,).

        This is the hot path the recovery core calls; it must not allocate more than it needs
        and must be a pure function of ``window`` and the learned state.
        """
        raise NotImplementedError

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
        from foreco import __version__

        target = Path(path)
        header = {
            "format": _FORMAT,
            "class": self.name,
            "params": self.get_params(),
            "n_features": self.n_features_,
            "foreco_version": __version__,
        }
        arrays = {f"state_{k}": np.asarray(getattr(self, k)) for k in self._state_names}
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
    missing = sorted(set(cls._state_names) - set(state))
    if missing:
        raise DataError(f"model file {str(source)!r} lacks the learned arrays {missing}")
    for key, shape in model._expected_state_shapes().items():
        if state[key].shape != shape:
            raise DataError(f"model file {str(source)!r}: '{key}' has shape "
                            f"{state[key].shape}, expected {shape}")
    for key in cls._state_names:
        if not np.all(np.isfinite(state[key])):
            raise DataError(f"model file {str(source)!r}: '{key}' holds non-finite values")
        setattr(model, key, state[key])
    model._after_load()
    return model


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
