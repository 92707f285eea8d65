"""Seq2Seq LSTM forecaster (the FoReCo paper's deep-learning benchmark).

Architecture (many-to-one, as in the paper): an encoder LSTM layer of ``encoder_units`` (200)
reads the last R commands (normalised, see :class:`Seq2Seq`); its final hidden state is
repeated as the input of one step of a decoder LSTM layer of ``decoder_units`` (30), whose
output a linear layer maps to the change to the next command of the d joints.
Training minimises the mean squared error over shuffled mini-batches with Adam (lr 1e-3,
beta1 0.9, beta2 0.999, eps 1e-7, the paper's/Keras' values), keeping the weights with the
best validation loss and stopping early.

torch is an optional dependency (``pip install 'foreco[lstm]'``, torch==2.13.0); it is imported
only when a Seq2Seq model is fitted, loaded or unpickled, so ``import foreco`` never loads it.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np

from foreco.errors import ConfigError, DataError
from foreco.forecast.base import Forecaster, check_lags, window_starts

_ACTIVATIONS = ("relu", "tanh")
_INPUTS = ("commands+offsets", "commands")
#: smallest per-joint scale: a joint that never moves normalises to 0 instead of dividing by 0
_SCALE_FLOOR = 1e-8
#: windows per forward pass when evaluating the validation loss
_EVAL_CHUNK = 8192
_INSTALL_HINT = ("the seq2seq forecaster needs PyTorch: pip install 'foreco[lstm]' "
                 "(torch==2.13.0)")


def _n_inputs(n_features: int, inputs: str) -> int:
    """Encoder input size per time step."""
    return 2 * n_features if inputs == "commands+offsets" else n_features


def _import_torch() -> Any:
    try:
        import torch
    except ImportError as exc:
        raise ConfigError(f"{_INSTALL_HINT} ({exc})") from exc
    return torch


def lstm_parameter_count(n_inputs: int, units: int) -> int:
    """Number of parameters of one torch LSTM layer (two bias vectors, torch's layout)."""
    return 4 * units * (n_inputs + units) + 8 * units


def seq2seq_parameter_count(n_features: int, encoder_units: int, decoder_units: int,
                            inputs: str = "commands+offsets") -> int:
    """Length of the flat parameter vector of the Seq2Seq network for d = ``n_features``."""
    return (lstm_parameter_count(_n_inputs(n_features, inputs), encoder_units)
            + lstm_parameter_count(encoder_units, decoder_units)
            + decoder_units * n_features + n_features)


@functools.lru_cache(maxsize=None)
def _network_class() -> type:
    """The torch module class, defined on first use so that torch is imported lazily."""
    torch = _import_torch()
    nn = torch.nn

    class Seq2SeqNet(nn.Module):
        """Encoder LSTM -> decoder LSTM (one step) -> linear head; outputs a normalised delta.

        Both activations share torch's LSTM parameter layout (gates i, f, g, o; ``weight_ih``,
        ``weight_hh``, ``bias_ih``, ``bias_hh``), so the flat parameter vector has the same
        length for either. ``"tanh"`` runs torch's fused ``nn.LSTM``; ``"relu"`` runs the
        same equations step by step with ReLU in place of tanh on the cell input and output.
        """

        def __init__(self, n_inputs: int, n_features: int, encoder_units: int,
                     decoder_units: int, activation: str) -> None:
            super().__init__()
            self.activation = activation
            self.encoder = nn.LSTM(n_inputs, encoder_units, batch_first=True)
            self.decoder = nn.LSTM(encoder_units, decoder_units, batch_first=True)
            self.head = nn.Linear(decoder_units, n_features)

        def forward(self, x: Any, manual: bool | None = None) -> Any:
            """(N, R, n_inputs) encoder inputs -> (N, d) normalised one-step deltas."""
            if manual is None:
                manual = self.activation != "tanh"
            if manual:
                act = torch.relu if self.activation == "relu" else torch.tanh
                h = _manual_lstm(self.encoder, x, act)
                h = _manual_lstm(self.decoder, h[:, None, :], act)
            else:
                _, (h, _) = self.encoder(x)
                _, (h, _) = self.decoder(h[-1][:, None, :])
                h = h[-1]
            return self.head(h)

    def _manual_lstm(layer: Any, x: Any, act: Any) -> Any:
        """Final hidden state of LSTM ``layer`` on (N, T, in) with activation ``act``.

        ``i, f, o = sigmoid(.)``, ``g = act(.)``, ``c' = f c + i g``, ``h' = o act(c')``.
        """
        w_hh = layer.weight_hh_l0
        # the input projection of all T steps in one matmul; only h @ W_hh is sequential
        projected = torch.matmul(x, layer.weight_ih_l0.t()) + (layer.bias_ih_l0
                                                                + layer.bias_hh_l0)
        h = c = None
        for t in range(x.shape[1]):
            gates = projected[:, t] if h is None else projected[:, t] + torch.matmul(h, w_hh.t())
            i, f, g, o = gates.chunk(4, dim=1)
            i = torch.sigmoid(i)
            g = act(g)
            c = i * g if c is None else torch.sigmoid(f) * c + i * g
            h = torch.sigmoid(o) * act(c)
        return h

    return Seq2SeqNet


def _check_int(name: str, value: Any, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ConfigError(f"{name!r} must be an int >= {minimum}, got {value!r}")


def _check_float(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(f"{name!r} must be a number, got {value!r}")
    return float(value)


class Seq2Seq(Forecaster):
    """Seq2Seq LSTM: from the last R commands predict the next one (the paper's benchmark).

    The network sees the R commands normalised per joint, ``(q - mean_) / scale_``, and outputs
    the change to the next command in units of the per-joint spread of one-step changes:
    ``q_next = q_last + delta_scale_ * net(window)``. Predicting the change rather than the
    command is far better conditioned: at 50 Hz the next command is within ~1% of the joint's
    range of the last one, so the absolute target is nearly a copy of an input and its error
    is a tiny difference of large numbers, while the normalised change is an O(1) target
    whose zero output already is the Hold baseline.

    For the same reason, with ``inputs="commands+offsets"`` (the default) every time step also
    carries the offsets from the last command, ``(q_k - q_last) / delta_scale_``: a fixed
    linear re-coding of the same R commands (no extra information) in which the recent motion
    is O(1) instead of a ~1% difference between nearly equal inputs. ``inputs="commands"``
    feeds the normalised commands alone, as in the paper; it learns several times slower
    (on 150k windows of a smooth stream, 3 epochs: one-step RMSE 0.25x Hold's against
    0.05x with the offsets).

    Parameters
    ----------
    lags : int
        History length R (the paper's R).
    inputs : {"commands+offsets", "commands"}
        Encoder input per time step: the normalised command and its offset from the last
        command (2d values), or the normalised command alone (d values, the paper's).
    encoder_units, decoder_units : int
        LSTM units of the encoder (paper: 200) and decoder (paper: 30) layers.
    activation : {"relu", "tanh"}
        Activation of the LSTM cell input and cell output; the gates are sigmoids either way.
        ``"relu"`` is the paper's (Keras ``LSTM(activation="relu")``): torch's ``nn.LSTM``
        only has tanh, so the same LSTM equations run step by step over the R steps (a few
        small kernels per step instead of one fused kernel). ``"tanh"`` runs torch's fused
        ``nn.LSTM``, which is faster; at R = 5 on a CPU the gap is small (~1.15x per training
        step with 200/30 units, ~1.9x at R = 20).
    epochs : int
        Maximum number of passes over the training windows.
    batch_size : int
        Windows per mini-batch; the batches are reshuffled every epoch.
    patience : int
        Stop after this many epochs without a lower validation loss; the weights of the best
        epoch are kept.
    validation_fraction : float in [0, 1)
        The last fraction of the windows, in time order, held out for early stopping (0, or
        too few windows for one: the training loss decides instead).
    learning_rate : float
        Adam step size (betas 0.9/0.999, eps 1e-7).
    seed : int
        Seeds the weight initialisation and the shuffling: same seed and data, same weights.
        The global torch random state is left as it was.
    max_windows : int or None
        Train on at most this many windows, evenly spaced over the windows inside the segments
        (None: all, ``sum(T_k - R)``).
    show_progress : bool
        Show a progress bar over the epochs with the train/validation loss.

    Attributes
    ----------
    weights_ : ndarray of shape (n_weights,)
        All network parameters, flattened in ``module.parameters()`` order (float64).
    mean_, scale_ : ndarray of shape (d,)
        Per-joint input normalisation.
    delta_scale_ : ndarray of shape (d,)
        Per-joint unit of the predicted change (std of one-step changes, floored).
    history_ : dict with lists ``"train_loss"`` and ``"val_loss"``
        Loss per epoch (MSE of the normalised change); not saved.
    epochs_run_ : int
        Epochs actually run (fewer than ``epochs`` after early stopping); not saved.
    best_epoch_ : int
        1-based epoch whose weights were kept; not saved.

    Notes
    -----
    Training runs in float32; predictions run a float64 copy of the network, so ``predict``,
    ``predict_batch`` and a saved-and-loaded model agree to rounding in float64.

    torch's default number of intra-op threads is used. On a machine whose cores are busy
    with other processes (e.g. parallel sweep workers) those threads contend, and
    ``torch.set_num_threads(1)`` can train several times faster.
    """

    name = "seq2seq"
    _param_names = ("lags", "inputs", "encoder_units", "decoder_units", "activation", "epochs",
                    "batch_size", "patience", "validation_fraction", "learning_rate", "seed",
                    "max_windows", "show_progress")
    _state_names = ("weights_", "mean_", "scale_", "delta_scale_")

    def __init__(self, lags: int = 5, inputs: str = "commands+offsets",
                 encoder_units: int = 200, decoder_units: int = 30, activation: str = "relu",
                 epochs: int = 30, batch_size: int = 256, patience: int = 3,
                 validation_fraction: float = 0.1, learning_rate: float = 1e-3, seed: int = 0,
                 max_windows: int | None = None, show_progress: bool = True) -> None:
        self.lags = lags
        self.inputs = inputs
        self.encoder_units = encoder_units
        self.decoder_units = decoder_units
        self.activation = activation
        self.epochs = epochs
        self.batch_size = batch_size
        self.patience = patience
        self.validation_fraction = validation_fraction
        self.learning_rate = learning_rate
        self.seed = seed
        self.max_windows = max_windows
        self.show_progress = show_progress

    # -- parameters -------------------------------------------------------------------
    def _validate_params(self) -> None:
        check_lags(self.lags)
        for name in ("encoder_units", "decoder_units", "epochs", "batch_size", "patience"):
            _check_int(name, getattr(self, name), 1)
        _check_int("seed", self.seed, 0)
        if self.max_windows is not None:
            _check_int("max_windows", self.max_windows, 1)
        if self.inputs not in _INPUTS:
            raise ConfigError(f"'inputs' must be one of {_INPUTS}, got {self.inputs!r}")
        if self.activation not in _ACTIVATIONS:
            raise ConfigError(f"'activation' must be one of {_ACTIVATIONS}, "
                              f"got {self.activation!r}")
        fraction = _check_float("validation_fraction", self.validation_fraction)
        if not 0.0 <= fraction < 1.0:
            raise ConfigError(f"'validation_fraction' must be in [0, 1), "
                              f"got {self.validation_fraction!r}")
        rate = _check_float("learning_rate", self.learning_rate)
        if not (math.isfinite(rate) and rate > 0.0):
            raise ConfigError(f"'learning_rate' must be a finite number > 0, "
                              f"got {self.learning_rate!r}")
        if not isinstance(self.show_progress, (bool, np.bool_)):
            raise ConfigError(f"'show_progress' must be a bool, got {self.show_progress!r}")

    def _expected_state_shapes(self) -> dict[str, tuple[int, ...]]:
        d = self.n_features_
        n = seq2seq_parameter_count(d, int(self.encoder_units), int(self.decoder_units),
                                    self.inputs)
        return {"weights_": (n,), "mean_": (d,), "scale_": (d,), "delta_scale_": (d,)}

    # -- training ---------------------------------------------------------------------
    def _fit(self, y: np.ndarray) -> None:
        self._fit_segments([y])

    def _fit_segments(self, segments: list[np.ndarray]) -> None:
        """Normalisation over all segments' commands (changes within segments); training
        windows inside each segment, pooled in time order (the validation part is the last
        windows, i.e. the last segments)."""
        torch = _import_torch()
        lags = int(self.lags)
        d = segments[0].shape[1]
        max_windows = None if self.max_windows is None else int(self.max_windows)
        # window s holds commands s .. s+R-1 of the stacked segments and predicts s+R
        y, starts = window_starts(segments, lags, max_windows)
        self.mean_ = y.mean(axis=0)
        self.scale_ = np.maximum(y.std(axis=0), _SCALE_FLOOR)
        steps = np.vstack([np.diff(s, axis=0) for s in segments])
        self.delta_scale_ = np.maximum(steps.std(axis=0), _SCALE_FLOOR)
        windows = np.lib.stride_tricks.sliding_window_view(y, lags, axis=0)[starts]
        x = self._features(windows.transpose(0, 2, 1)).astype(np.float32)
        target = (y[starts + lags] - y[starts + lags - 1]) / self.delta_scale_
        n_val = int(math.floor(float(self.validation_fraction) * len(starts)))
        n_train = len(starts) - n_val
        if n_train < 1:
            raise DataError(f"seq2seq needs at least one training window, got {len(starts)} "
                            f"windows with validation_fraction={self.validation_fraction}")
        x_all = torch.from_numpy(x)
        t_all = torch.from_numpy(np.ascontiguousarray(target, dtype=np.float32))
        x_train, t_train = x_all[:n_train], t_all[:n_train]
        x_val, t_val = x_all[n_train:], t_all[n_train:]

        net = self._build_network(d, seed=int(self.seed))
        generator = torch.Generator().manual_seed(int(self.seed))
        optimizer = torch.optim.Adam(net.parameters(), lr=float(self.learning_rate),
                                     betas=(0.9, 0.999), eps=1e-7)
        loss_fn = torch.nn.MSELoss()
        batch = int(self.batch_size)

        def mean_loss(xs: Any, ts: Any) -> float:
            net.eval()
            total = 0.0
            with torch.inference_mode():
                for s in range(0, len(xs), _EVAL_CHUNK):
                    chunk = slice(s, s + _EVAL_CHUNK)
                    total += float(loss_fn(net(xs[chunk]), ts[chunk])) * len(xs[chunk])
            return total / len(xs)

        from foreco.progress import progress_bar

        history: dict[str, list[float]] = {"train_loss": [], "val_loss": []}
        best_loss, best_epoch, stale = math.inf, 0, 0
        best = torch.nn.utils.parameters_to_vector(net.parameters()).detach().clone()
        bar = progress_bar(range(int(self.epochs)), f"seq2seq ({self.activation})",
                           enabled=bool(self.show_progress))
        try:
            for epoch in bar:
                net.train()
                order = torch.randperm(n_train, generator=generator)
                total = 0.0
                for s in range(0, n_train, batch):
                    idx = order[s:s + batch]
                    optimizer.zero_grad(set_to_none=True)
                    loss = loss_fn(net(x_train[idx]), t_train[idx])
                    loss.backward()
                    optimizer.step()
                    total += float(loss.detach()) * len(idx)
                train_loss = total / n_train
                val_loss = mean_loss(x_val, t_val) if n_val else train_loss
                history["train_loss"].append(train_loss)
                history["val_loss"].append(val_loss if n_val else math.nan)
                if hasattr(bar, "set_postfix"):
                    bar.set_postfix(train=f"{train_loss:.4g}", val=f"{val_loss:.4g}")
                if val_loss < best_loss:  # False for NaN: a diverged epoch never wins
                    best_loss, best_epoch, stale = val_loss, epoch + 1, 0
                    best = torch.nn.utils.parameters_to_vector(net.parameters()).detach().clone()
                else:
                    stale += 1
                    if stale >= int(self.patience):
                        break
        finally:
            if hasattr(bar, "close"):
                bar.close()
        if best_epoch == 0:
            raise ConfigError(f"seq2seq training diverged (loss {history['train_loss'][-1]}); "
                              f"lower 'learning_rate' (got {self.learning_rate!r}) or use "
                              f"activation='tanh'")
        self.history_ = history
        self.epochs_run_ = len(history["train_loss"])
        self.best_epoch_ = best_epoch
        self.weights_ = best.numpy().astype(np.float64)
        self._after_load()

    # -- prediction -------------------------------------------------------------------
    def _after_load(self) -> None:
        torch = _import_torch()
        # len(mean_), not n_features_: fit() sets n_features_ only after _fit returns
        net = self._build_network(len(self.mean_)).double()
        with torch.no_grad():
            torch.nn.utils.vector_to_parameters(torch.from_numpy(self.weights_), net.parameters())
        net.eval()
        for p in net.parameters():
            p.requires_grad_(False)
        self._net = net
        self._torch = torch

    def _build_network(self, d: int, seed: int | None = None) -> Any:
        """A new float32 network, initialised from ``seed`` (the global torch RNG is left
        untouched either way)."""
        torch = _import_torch()
        with torch.random.fork_rng(devices=[]):
            if seed is not None:
                torch.manual_seed(seed)
            return _network_class()(_n_inputs(d, self.inputs), d, int(self.encoder_units),
                                    int(self.decoder_units), self.activation)

    def _features(self, windows: np.ndarray) -> np.ndarray:
        """Encoder inputs (N, R, d or 2d) of raw (N, R, d) windows."""
        z = (windows - self.mean_) / self.scale_
        if self.inputs == "commands":
            return z
        return np.concatenate([z, (windows - windows[:, -1:]) / self.delta_scale_], axis=2)

    def _predict_next_batch(self, windows: np.ndarray) -> np.ndarray:
        z = self._features(windows)
        with self._torch.inference_mode():
            delta = self._net(self._torch.from_numpy(np.ascontiguousarray(z))).numpy()
        return windows[:, -1] + delta * self.delta_scale_

    def _predict_next(self, window: np.ndarray) -> np.ndarray:
        return self._predict_next_batch(window[None])[0]

    # -- copies and pickling: the torch module is rebuilt from the learned arrays -------------
    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state.pop("_net", None)
        state.pop("_torch", None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        if "weights_" in state:
            self._after_load()
