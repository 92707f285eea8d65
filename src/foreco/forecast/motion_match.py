"""Motion matching: forecast the next command from the nearest training windows' own next move.

A repeated task (the same pick and place, episode after episode) makes the operator's recent
motion a good key into what they did next the other times. :class:`MotionMatch` indexes every
training window in a :class:`scipy.spatial.cKDTree` and forecasts by the k nearest ones.

What is indexed
---------------
A window is the last R commands ``w`` (R = ``lags``, oldest first) of one segment. Its key is

    ``[w[R-1] / s, (w[R-1] - w[0]) / ((R - 1) v)]``

the pose and the window's mean velocity, with ``s`` each joint's standard deviation over the
training commands (absolute positions: on a repeated task they say *where in the task* the arm
is) and ``v`` each joint's standard deviation of the one-period differences inside the segments
(so that the velocity weighs as much as the pose). A joint whose deviation is zero (it never
moves) is scaled by 1. With ``lags = 1`` the key is the pose alone. The Euclidean distance
between keys is the match distance. 2d entries, not R d: the first form of this model keyed on
all R poses and the last difference (36 entries for the Piper's 6 joints), where a k-d tree
barely prunes (median nearest distance 1.45 scaled units, p50 170 us a query) and the R - 1
older poses say little the mean velocity does not; measured on the Piper recording, the
2d key's followed forecast is better at every burst length (docs/long_outages.md).

Future of a window, and the segment-end rule
--------------------------------------------
For each indexed window the model stores the row of its last command in the stacked training
commands (``last_``) and the row one past the end of its segment (``stop_``): its future is
``commands_[last_ + 1:stop_]``, never anything after its segment's end. The one-step forecast
reads one future command, so only windows with at least one (``last_ + 1 < stop_``) are indexed:
a window that ends its segment has no future and is left out (it is *excluded*, never given a
future from the next segment, nor a held velocity). Over a burst the forecasts are chained and
the neighbours re-queried every slot, so no forecast ever reads more than one future command of a
neighbour; every window in the tree has that command inside its own segment.

Forecast
--------
For the current window ``w`` with the k nearest keys at distances ``dist_j`` and displacements
``delta_j = commands_[last_j + 1] - commands_[last_j]`` (each neighbour's next move from its own
last pose), the forecast is ``w[-1] + sum_j a_j delta_j`` with ``a_j = u_j / sum(u)``,
``u_j = 1 / (dist_j + eps)``: the inverse-distance weighted move, aligned to the current pose.
An exact match (distance 0) gets weight ``1 / eps`` and dominates. The weighted sums are
accumulated in neighbour order (``cumsum``), the same operations whatever the number of windows,
so the one-step form (:meth:`_predict_next`) and the batched form (:meth:`_predict_next_batch`,
which the recovery rule's batch engine calls) give identical bits. ``predict(history, steps)``
chains that one-step forecast, as every forecaster does (the contract).

Plan: following the neighbours through a burst
----------------------------------------------
Re-querying on its own chained forecasts drifts: the k matches' mean move is slower than any
one of them, the next key finds slower windows, and within a second the chain has stopped where
the operator has not (measured on the Piper recording: docs/long_outages.md). So over a burst
the recovery rule asks for :meth:`plan` instead (``plans = True``): the k neighbours found from
the last *real* window are followed along their own futures,

    ``plan[h] = w[-1] + sum_j a_j (commands_[min(last_j + h, stop_j - 1)] - commands_[last_j])``

for h = 1 .. steps, never past a neighbour's segment end (a neighbour whose segment ends rests
at its last pose, as that operator did). ``plan[0]`` is the one-step forecast. The plan's
spread (:meth:`plan_with_spread`) is the weighted standard deviation of the k aligned futures
per step and joint: how much the past repetitions disagree about where the operator is h
steps on.

Query engines
-------------
The tree is built by ``cKDTree`` (sliding-midpoint splits, 16 keys a leaf). With numba
installed (the ``fast`` extra) the k-nearest search runs compiled over that tree's nodes
(flattened once after fit or load), together with the key and the weighted sum, one call per
forecast or per batch: ``cKDTree.query`` alone costs ~14 us a call in Python overhead, several
times the search itself. Without numba, ``cKDTree.query`` and numpy do the same arithmetic. Both
are exact k-nearest searches; either gives the same bits for one window as for a batch (the
model's attribute ``query_engine``, ``"auto"``, ``"numba"`` or ``"scipy"``, picks; the two can
differ in the last bits of a distance and so of the forecast, and in which of two equally near
windows they take).

Spread
------
:meth:`forecast_spread` gives, per joint, the weighted standard deviation of the neighbours'
displacements around their weighted mean, ``sqrt(sum_j a_j (delta_j - mean)^2)``: how much the
k matches disagree about the next move (0 when they agree, or for an exact match); the plan's
spread is the same along the followed futures.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from foreco.errors import ConfigError, DataError
from foreco.forecast.base import Forecaster, check_is_fitted, check_lags, training_segments


class MotionMatch(Forecaster):
    """k-nearest-neighbour motion matching over the training windows (see the module notes).

    Parameters
    ----------
    lags : int
        History length R of a window (its key: the pose and the mean velocity over R).
    k : int
        Neighbours per forecast (16: on the Piper recording 8 to 64 are within 5 % of each
        other over bursts of 25 to 100 misses, docs/long_outages.md).
    eps : float
        Added to each distance before inverting (in units of the scaled key; > 0).
    lead : int
        The first ``lead`` misses of a plan are a VAR(R)'s chain (OLS on the same training
        segments), and the neighbours' futures then continue from its last forecast: a
        linear model is several times better than the matches over the first few misses,
        the matches far better after about ten (measured on the Piper recording,
        docs/long_outages.md). 0: the neighbours from the first miss. Default 4: what the
        Piper recording's validation chose among 0 and 4 (benchmarks/long_outages.py); on the
        synthetic operators lead 4 is 3.6x better than lead 0 over 5-miss bursts (k = 16). A
        calibration among candidates can pick it per data, so a burst is VAR, then
        MotionMatch, then fade and hold, each where it pays.
    recent : int, optional
        Index only the newest ``recent`` segments (of those given to :meth:`fit`, then
        after each :meth:`extend`); None: all. The operator's motion drifts over a session,
        so the most recent repetitions are the best evidence (docs/long_outages.md).

    Attributes
    ----------
    commands_ : ndarray of shape (M, d)
        The training commands of the used segments, stacked.
    last_ : ndarray of int64, shape (N,)
        Row in ``commands_`` of each indexed window's last command.
    stop_ : ndarray of int64, shape (N,)
        Row one past the end of that window's segment (its future: ``commands_[last_+1:stop_]``).
    scale_ : ndarray of shape (2d,) (``d`` for ``lags = 1``)
        What each key entry is divided by (the pose: ``s`` per joint; the velocity: ``v``).
    """

    name = "motionmatch"
    plans = True
    _param_names = ("lags", "k", "eps", "recent", "lead")
    _state_names = ("commands_", "last_", "stop_", "scale_")
    #: the lead VAR's coefficients, intercept and residual covariance (``lead > 0``)
    _optional_state_names = ("lead_coef_", "lead_intercept_", "lead_sigma_u_")

    #: ``"auto"`` (numba when installed), ``"numba"`` or ``"scipy"``: see the module notes
    query_engine: str = "auto"
    #: the compiled search scans every key (exhaustive, vectorised) instead of walking the
    #: tree when the index holds at most this many key entries (windows x key size)
    brute_force_entries: int = 400_000

    def __init__(self, lags: int = 5, k: int = 16, eps: float = 1e-9,
                 recent: int | None = None, lead: int = 4) -> None:
        self.lags = lags
        self.k = k
        self.eps = eps
        self.recent = recent
        self.lead = lead

    # -- parameters and fit -------------------------------------------------------------------
    def _validate_params(self) -> None:
        check_lags(self.lags)
        if isinstance(self.k, bool) or not isinstance(self.k, (int, np.integer)) or self.k < 1:
            raise ConfigError(f"'k' must be an int >= 1, got {self.k!r}")
        if isinstance(self.eps, bool) or not isinstance(self.eps, (int, float, np.floating)) \
                or not math.isfinite(self.eps) or self.eps <= 0:
            raise ConfigError(f"'eps' must be a finite number > 0, got {self.eps!r}")
        if self.recent is not None and (isinstance(self.recent, bool) or not isinstance(
                self.recent, (int, np.integer)) or self.recent < 1):
            raise ConfigError(f"'recent' must be None or an int >= 1, got {self.recent!r}")
        if isinstance(self.lead, bool) or not isinstance(self.lead, (int, np.integer)) \
                or self.lead < 0:
            raise ConfigError(f"'lead' must be an int >= 0, got {self.lead!r}")

    @property
    def _key_size(self) -> int:
        return self.n_features_ * (2 if self.lags > 1 else 1)

    def _fit(self, y: np.ndarray) -> None:
        self._fit_segments([y])

    def _fit_segments(self, segments: list[np.ndarray]) -> None:
        lags = int(self.lags)
        scale = [_safe_scale(np.std(np.vstack(segments), axis=0))]
        if lags > 1:
            steps = np.vstack([np.diff(s, axis=0) for s in segments])
            scale.append(_safe_scale(np.std(steps, axis=0)))
        self.scale_ = np.concatenate(scale)
        self.n_features_ = int(segments[0].shape[1])  # set again by fit; needed by _after_load
        if self.lead:
            from foreco.forecast.var import fit_var_ols

            self.lead_coef_, self.lead_intercept_, self.lead_sigma_u_ = fit_var_ols(
                segments, lags, "c", residual_cov=True)
        else:
            self.lead_coef_ = self.lead_intercept_ = self.lead_sigma_u_ = None
        self._index(segments)
        self._note_fit(f"{len(self.last_):,} windows indexed, k = {self.k}")

    def _index(self, segments: list[np.ndarray]) -> None:
        """Index the windows of ``segments`` (the newest ``recent`` of them), scale kept."""
        lags = int(self.lags)
        if self.recent is not None:
            segments = segments[-int(self.recent):]
        commands = segments[0] if len(segments) == 1 else np.vstack(segments)
        lengths = np.array([len(s) for s in segments], dtype=np.int64)
        first = np.concatenate(([0], np.cumsum(lengths)[:-1]))
        stops = first + lengths
        # windows whose last command has a next one in the same segment: last rows
        # first + R - 1 .. stop - 2 of each segment
        last = np.concatenate([np.arange(a + lags - 1, b - 1, dtype=np.int64)
                               for a, b in zip(first, stops)])
        stop = np.concatenate([np.full(max(int(b - 1 - (a + lags - 1)), 0), b, dtype=np.int64)
                               for a, b in zip(first, stops)])
        if len(last) < int(self.k):
            raise ConfigError(f"'k' is {self.k} but the training data give only {len(last)} "
                              f"windows of {lags} commands with a next command (fit on more "
                              f"data or choose k <= {len(last)})")
        self.commands_ = np.ascontiguousarray(commands, dtype=np.float64)
        self.last_, self.stop_ = last, stop
        self._after_load()

    def indexed_segments(self) -> list[np.ndarray]:
        """The segments whose windows are indexed, oldest first (views of ``commands_``).

        Every indexed segment has windows (fit and :meth:`extend` leave out those shorter
        than R + 2), so the distinct ``stop_`` rows are exactly the segments' ends."""
        check_is_fitted(self)
        ends = np.unique(self.stop_)
        starts = np.concatenate(([0], ends[:-1]))
        return [self.commands_[a:b] for a, b in zip(starts, ends)]

    def extend(self, y: Any) -> "MotionMatch":
        """Add the windows of new segments ``y`` (a Trajectory, an array (T, d) or a list of
        them: e.g. the episodes an agent received since the fit) to the index; return self.

        The key's scale stays the fit's (keys made before and after are comparable); with
        ``recent`` set, only the newest ``recent`` segments stay indexed. Segments shorter
        than R + 2 commands add nothing (as in fit); ``segments_added_`` counts those added.

        Raises
        ------
        DataError
            If a segment is malformed or has another number of joints than the fit's.
        """
        check_is_fitted(self)
        data = training_segments(y, "y")
        if data.arrays[0].shape[1] != self.n_features_:
            raise DataError(f"'y' has {data.arrays[0].shape[1]} joints but MotionMatch was "
                            f"fitted on {self.n_features_}")
        new = [np.ascontiguousarray(a, dtype=np.float64) for a in data.arrays
               if len(a) >= self.history_length + 2]
        if new:
            self._index(self.indexed_segments() + new)
            self.segments_added_ = getattr(self, "segments_added_", 0) + len(new)
        return self

    def _expected_state_shapes(self) -> dict[str, tuple[int, ...]]:
        return {"scale_": (self._key_size,)}

    def _after_load(self) -> None:
        commands, last, stop = self.commands_, self.last_, self.stop_
        d = self.n_features_
        if commands.ndim != 2 or commands.shape[1] != d or last.ndim != 1 \
                or stop.shape != last.shape or last.dtype.kind != "i" or stop.dtype.kind != "i":
            raise DataError(f"MotionMatch: inconsistent learned arrays (commands_ "
                            f"{commands.shape}, last_ {last.shape} {last.dtype}, stop_ "
                            f"{stop.shape} {stop.dtype})")
        if len(last) < int(self.k):
            raise DataError(f"MotionMatch: {len(last)} indexed windows, fewer than k = {self.k}")
        # every indexed window has its next command inside its own segment
        if len(last) and (last.min() < self.lags - 1 or np.any(last + 1 >= stop)
                          or stop.max() > len(commands)):
            raise DataError("MotionMatch: a window's future would leave its segment "
                            "(last_ + 1 must be < stop_ <= len(commands_))")
        if np.any(self.scale_ <= 0):
            raise DataError("MotionMatch: 'scale_' must be > 0")
        self._inverse = 1.0 / self.scale_
        offsets = np.arange(-int(self.lags) + 1, 1)
        keys = self._keys(commands[last[:, None] + offsets])
        self._tree = cKDTree(keys, leafsize=_LEAF_SIZE)
        self._moves = np.ascontiguousarray(commands[last + 1] - commands[last])
        self._flat: tuple | None = None  # the compiled search's arrays, built when first used
        self._follow_arrays: tuple | None = None  # and the compiled plan's
        self._lead_form = self._lead_spread = None
        if self.lead:
            self._load_lead()

    def _load_lead(self) -> None:
        """The lead VAR's lag-sum form (weights transposed, intercept) and chain spread."""
        from foreco.forecast.var import VAR, stacked_weights

        coef, intercept = getattr(self, "lead_coef_", None), getattr(self, "lead_intercept_", None)
        d, lags = self.n_features_, int(self.lags)
        if coef is None or intercept is None or np.shape(coef) != (lags, d, d) \
                or np.shape(intercept) != (d,):
            raise DataError(f"MotionMatch: 'lead' is {self.lead} but the lead VAR's arrays are "
                            f"missing or misshapen (lead_coef_ must be {(lags, d, d)}, "
                            f"lead_intercept_ {(d,)})")
        self._lead_form = (np.ascontiguousarray(stacked_weights(coef).T),
                           np.ascontiguousarray(intercept, dtype=np.float64))
        var = VAR(lags=lags)
        var.coef_, var.intercept_ = coef, intercept
        var.sigma_u_ = getattr(self, "lead_sigma_u_", None)
        self._lead_spread = var.chain_spread(int(self.lead))

    def _kernel_arrays(self) -> tuple | None:
        """The compiled search's arguments (after the window), or None for ``"scipy"``."""
        engine = self.query_engine
        if engine not in _QUERY_ENGINES:
            raise ConfigError(f"'query_engine' must be one of {_QUERY_ENGINES}, got {engine!r}")
        if engine == "scipy" or (engine == "auto" and _numba_match() is None):
            return None
        if _numba_match() is None:
            raise ConfigError("'query_engine' is 'numba' but numba is not installed "
                              "(pip install numba)")
        if self._flat is None:
            order = self._tree.indices
            nodes = _flatten(self._tree)
            keys = np.ascontiguousarray(self._tree.data[order])
            brute = keys.size <= self.brute_force_entries
            keys_t = np.ascontiguousarray(keys.T) if brute else np.empty((0, 0))
            self._flat = (self._inverse, int(self.lags), int(self.k), float(self.eps), keys,
                          keys_t, np.ascontiguousarray(self._moves[order]), *nodes)
        return self._flat

    def _plan_arrays(self) -> tuple | None:
        """:func:`_follow`'s arguments after the window (the compiled plan), or None for the
        ``"scipy"`` engine. Also what a compiled recovery kernel needs to plan a burst."""
        flat = self._kernel_arrays()
        if flat is None:
            return None
        if self._follow_arrays is None:
            inverse, lags, k, eps, keys, keys_t, _moves, *nodes = flat
            d = self.n_features_
            if self.lead:
                weights_t, intercept = self._lead_form
                lead_spread = (np.zeros((0, d)) if self._lead_spread is None
                               else np.ascontiguousarray(self._lead_spread))
            else:
                weights_t, intercept, lead_spread = np.zeros((1, d)), np.zeros(d), np.zeros((0, d))
            self._follow_arrays = (inverse, lags, k, eps, keys, keys_t, *nodes,
                                   np.ascontiguousarray(self._tree.indices, dtype=np.int64),
                                   self.last_, self.stop_, self.commands_, int(self.lead),
                                   weights_t, intercept, lead_spread)
        return self._follow_arrays

    # -- forecast -----------------------------------------------------------------------------
    def _keys(self, windows: np.ndarray) -> np.ndarray:
        """Keys of (N, R, d) windows -> (N, F): the pose, and the mean velocity over R."""
        pose = windows[:, -1]
        if self.lags > 1:
            velocity = (windows[:, -1] - windows[:, 0]) / (self.lags - 1)
            pose = np.concatenate([pose, velocity], axis=1)
        return pose * self._inverse

    def _forecast_rows(self, windows: np.ndarray, spread: bool) -> tuple[np.ndarray, np.ndarray]:
        """Forecasts (N, d) of (N, R, d) windows, and the spreads (N, d) (zeros unless asked)."""
        flat = self._kernel_arrays()
        n, d = len(windows), windows.shape[2]
        if flat is not None:
            out, spreads = np.empty((n, d)), np.zeros((n, d) if spread else (0, d))
            _numba_match()(windows, *flat, out, spreads)
            return out, spreads
        weight, index = self._nearest(windows)
        moves = self._moves[index]
        mean = np.cumsum(weight[:, :, None] * moves, axis=1)[:, -1]
        spreads = np.zeros((0, d))
        if spread:
            dev = moves - mean[:, None, :]
            spreads = np.sqrt(np.cumsum(weight[:, :, None] * dev * dev, axis=1)[:, -1])
        return windows[:, -1] + mean, spreads

    def _predict_next_batch(self, windows: np.ndarray) -> np.ndarray:
        return self._forecast_rows(windows, False)[0]

    def _predict_next(self, window: np.ndarray) -> np.ndarray:
        return self._forecast_rows(window[None], False)[0][0]

    def forecast_spread(self, history: Any) -> np.ndarray:
        """Per joint, the weighted standard deviation of the k neighbours' moves for the
        one-step forecast from ``history`` (array_like (R', d), last R rows used): shape (d,),
        in the commands' unit."""
        return self.predict_with_spread(history)[1]

    def predict_with_spread(self, history: Any) -> tuple[np.ndarray, np.ndarray]:
        """The one-step forecast (d,) from ``history`` (the same bits as ``predict(history)``)
        and its :meth:`forecast_spread` (d,)."""
        check_is_fitted(self)
        forecast, spread = self._forecast_rows(self._check_history(history)[None], True)
        return forecast[0], spread[0]


    def _plan(self, window: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray]:
        """The followed neighbours' futures (the module notes) and their weighted spread,
        after the lead VAR's chain for the first ``lead`` misses."""
        return self._plan_part(window, 0, steps)

    def _plan_part(self, window: np.ndarray, start: int, count: int
                   ) -> tuple[np.ndarray, np.ndarray]:
        """Rows ``start`` .. ``start + count - 1`` of ``_plan(window, ...)`` (a row does not
        depend on how many are made; compiled, only these rows are computed)."""
        arrays = self._plan_arrays()
        if arrays is not None:     # compiled: the search, the futures and the lead in one call
            plan, spread = np.empty((count, window.shape[1])), np.empty((count, window.shape[1]))
            _numba_follow()(np.ascontiguousarray(window)[None], *arrays, int(start), plan, spread)
            return plan, spread
        plan, spread = self._numpy_plan(window, start + count)
        return plan[start:], spread[start:]

    def _numpy_plan(self, window: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray]:
        """The plan by numpy (no compiled plan: the ``"scipy"`` engine, or numba missing)."""
        plan, spread = self._follow_plan(window, steps)
        if not self.lead:
            return plan, spread
        return lead_handover(window, plan, spread, *self._lead_form, int(self.lead),
                             self._lead_spread)

    def _follow_plan(self, window: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray]:
        """The neighbours followed from the first miss, numpy form (the plan for
        ``lead = 0``)."""
        weight, index = self._nearest(window[None])
        last, stop = self.last_[index[0]], self.stop_[index[0]]
        rows = np.minimum(last[:, None] + np.arange(1, steps + 1), stop[:, None] - 1)
        moves = self.commands_[rows] - self.commands_[last][:, None, :]   # (k, steps, d)
        a = weight[0][:, None, None]
        mean = np.cumsum(a * moves, axis=0)[-1]
        dev = moves - mean
        spread = np.sqrt(np.cumsum(a * dev * dev, axis=0)[-1])
        return window[-1] + mean, spread

    def _nearest(self, windows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Normalised weights (N, k) and indexed-window numbers (N, k) of the k nearest, by
        the same search the forecast uses (numba or scipy, ``query_engine``)."""
        flat = self._kernel_arrays()
        if flat is None:
            dist, index = self._tree.query(self._keys(windows), k=int(self.k))
            n = len(windows)
            dist, index = np.reshape(dist, (n, -1)), np.reshape(index, (n, -1))
        else:
            n, k = len(windows), int(self.k)
            dist, index = np.empty((n, k)), np.empty((n, k), dtype=np.int64)
            _numba_nearest()(windows, *flat[:3], flat[4], flat[5], *flat[7:], dist, index)
            index = self._tree.indices[index]      # leaf order -> window number
        weight = 1.0 / (dist + self.eps)
        # sequential sums (cumsum): the same bits for one window as for many
        weight /= np.cumsum(weight, axis=1)[:, -1:]
        return weight, index


def lead_handover(window: np.ndarray, plan: np.ndarray, spread: np.ndarray,
                  weights_t: np.ndarray, intercept: np.ndarray, lead: int,
                  lead_spread: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """The plan with its first ``lead`` steps replaced by the linear chain from ``window`` and
    the rest continued from there: ``out[h] = chain[a - 1] + (plan[h] - plan[a - 1])`` for
    h >= a = min(lead, steps). The chain is the fixed-order lag sum
    (:func:`~foreco.forecast.linear_form.lag_sum_step`, the compiled kernels' arithmetic); its
    spread is the lead VAR's chain spread (``lead_spread``; the plan's own where None), the
    continued steps keep the neighbours' spread."""
    from foreco.forecast.linear_form import lag_sum_step

    a = min(int(lead), len(plan))
    out, out_spread = plan.copy(), spread.copy()
    buffer = np.ascontiguousarray(window, dtype=np.float64).copy()
    for h in range(a):
        out[h] = lag_sum_step(buffer, weights_t, intercept)
        buffer[:-1] = buffer[1:]
        buffer[-1] = out[h]
    if a < len(plan):
        out[a:] = out[a - 1] + (plan[a:] - plan[a - 1])
    if lead_spread is not None:
        out_spread[:a] = lead_spread[:a]
    return out, out_spread


def _safe_scale(std: np.ndarray) -> np.ndarray:
    """A joint's deviation, or 1 where it is zero (a joint that never moves)."""
    return np.where(std > 0, std, 1.0)


_QUERY_ENGINES = ("auto", "numba", "scipy")
_LEAF_SIZE = 16


def _flatten(tree: cKDTree) -> tuple[np.ndarray, ...]:
    """A cKDTree's nodes as arrays (split dimension, -1 for a leaf; split value; lesser and
    greater child; first and last+1 position in ``tree.indices``), root first."""
    nodes, stack = [], [tree.tree]
    while stack:
        nodes.append(stack.pop())
        if nodes[-1].split_dim >= 0:
            stack += [nodes[-1].greater, nodes[-1].lesser]
    number = {id(node): i for i, node in enumerate(nodes)}
    dims = np.array([n.split_dim for n in nodes], dtype=np.int64)
    splits = np.array([n.split if n.split_dim >= 0 else 0.0 for n in nodes])
    lesser = np.array([number[id(n.lesser)] if n.split_dim >= 0 else -1 for n in nodes],
                      dtype=np.int64)
    greater = np.array([number[id(n.greater)] if n.split_dim >= 0 else -1 for n in nodes],
                       dtype=np.int64)
    start = np.array([n.start_idx for n in nodes], dtype=np.int64)
    end = np.array([n.end_idx for n in nodes], dtype=np.int64)
    return dims, splits, lesser, greater, start, end


def _window_key(windows, row, inverse, lags, key):  # noqa: ANN001
    """The key of ``windows[row]`` into ``key`` (the pose, then the mean velocity over R)."""
    d = windows.shape[2]
    for j in range(d):
        key[j] = windows[row, lags - 1, j] * inverse[j]
    if key.shape[0] > d:
        for j in range(d):
            key[d + j] = (windows[row, lags - 1, j] - windows[row, 0, j]) / (lags - 1) \
                * inverse[d + j]


def _insert(best, which, dist2, p):  # noqa: ANN001
    """Put ``dist2`` (key ``p``) into the sorted k best, dropping the last (call only when it
    is below the k-th): after the equal ones already there, so the first found stays first."""
    slot = best.shape[0] - 1
    while slot > 0 and best[slot - 1] > dist2:
        best[slot] = best[slot - 1]
        which[slot] = which[slot - 1]
        slot -= 1
    best[slot] = dist2
    which[slot] = p


def _search(key, k, keys, dims, splits, lesser, greater, start, end, best, which,  # noqa: ANN001
            stack_node, stack_bound):
    """Exact depth-first k-nearest search of ``key`` over the flattened tree: ``best`` gets
    the k squared distances, nearest first, ``which`` their rows in ``keys`` (leaf order). A
    subtree is skipped when the squared distance to its splitting plane, or its parent's
    bound, is not below the k-th best so far."""
    size = keys.shape[1]
    for m in range(k):
        best[m] = np.inf
        which[m] = -1
    top = 0
    stack_node[0] = 0
    stack_bound[0] = 0.0
    while top >= 0:
        node = stack_node[top]
        bound = stack_bound[top]
        top -= 1
        if bound >= best[k - 1]:
            continue
        dim = dims[node]
        if dim < 0:
            for p in range(start[node], end[node]):
                dist2 = 0.0
                for m in range(size):
                    diff = key[m] - keys[p, m]
                    dist2 += diff * diff
                if dist2 < best[k - 1]:
                    _insert(best, which, dist2, p)
            continue
        gap = key[dim] - splits[node]
        if gap < 0.0:
            near, far = lesser[node], greater[node]
        else:
            near, far = greater[node], lesser[node]
        top += 1
        stack_node[top] = far
        stack_bound[top] = max(bound, gap * gap)
        top += 1
        stack_node[top] = near
        stack_bound[top] = bound


def _scan(key, k, keys_t, squared, best, which):  # noqa: ANN001
    """Exhaustive k-nearest search of ``key`` over ``keys_t`` (F, N), the keys transposed: the
    squared distances of all N keys (each summed over the F entries in order, as
    :func:`_search` sums them), a vectorisable pass per entry, then the k smallest in key
    order (the first of equal distances kept first)."""
    size, n = keys_t.shape
    for p in range(n):
        squared[p] = 0.0
    for m in range(size):
        value = key[m]
        column = keys_t[m]
        for p in range(n):
            diff = value - column[p]
            squared[p] += diff * diff
    for m in range(k):
        best[m] = np.inf
        which[m] = -1
    for p in range(n):
        if squared[p] < best[k - 1]:
            _insert(best, which, squared[p], p)


def _nearest_rows(windows, inverse, lags, k, keys, keys_t, dims, splits, lesser,  # noqa: ANN001
                  greater, start, end, dist, index):
    """Distances (N, k) and leaf-order rows (N, k) of each window's k nearest keys: by an
    exhaustive scan when ``keys_t`` (the keys transposed) is given, else by the tree."""
    key = np.empty(keys.shape[1])
    best = np.empty(k)
    which = np.empty(k, dtype=np.int64)
    stack_node = np.empty(len(dims) + 1, dtype=np.int64)
    stack_bound = np.empty(len(dims) + 1)
    squared = np.empty(keys_t.shape[1])
    for row in range(windows.shape[0]):
        _window_key(windows, row, inverse, lags, key)
        if keys_t.shape[0] > 0:
            _scan(key, k, keys_t, squared, best, which)
        else:
            _search(key, k, keys, dims, splits, lesser, greater, start, end, best, which,
                    stack_node, stack_bound)
        for m in range(k):
            dist[row, m] = np.sqrt(best[m])
            index[row, m] = which[m]


def _inverse_weights(dist, row, eps, weight):  # noqa: ANN001
    """``weight[m] = u_m / sum(u)``, ``u_m = 1 / (dist[row, m] + eps)``, summed in neighbour
    order (the numpy form's cumsum order)."""
    total = 0.0
    for m in range(weight.shape[0]):
        weight[m] = 1.0 / (dist[row, m] + eps)
        total += weight[m]
    for m in range(weight.shape[0]):
        weight[m] = weight[m] / total


def _match(windows, inverse, lags, k, eps, keys, keys_t, moves, dims, splits,  # noqa: ANN001
           lesser, greater, start, end, out, spreads):
    """Compiled k-nearest forecast of each window (numba source; see the module notes).

    ``keys``/``moves`` are in the tree's leaf order. For each window: the k nearest keys
    (:func:`_nearest_rows`), then the inverse-distance weights and the weighted move, summed in
    neighbour order (nearest first). ``spreads`` of shape (N, d) also gets the weighted
    standard deviation; (0, d): not asked.
    """
    n, d = windows.shape[0], windows.shape[2]
    dist = np.empty((n, k))
    which = np.empty((n, k), dtype=np.int64)
    _nearest_rows(windows, inverse, lags, k, keys, keys_t, dims, splits, lesser, greater, start,
                  end, dist, which)
    weight = np.empty(k)
    for row in range(n):
        _inverse_weights(dist, row, eps, weight)
        for j in range(d):
            mean = 0.0
            for m in range(k):
                mean += weight[m] * moves[which[row, m], j]
            out[row, j] = windows[row, lags - 1, j] + mean
            if spreads.shape[0]:
                var = 0.0
                for m in range(k):
                    dev = moves[which[row, m], j] - mean
                    var += weight[m] * dev * dev
                spreads[row, j] = np.sqrt(var)


def _follow(windows, inverse, lags, k, eps, keys, keys_t, dims, splits, lesser,  # noqa: ANN001
            greater, start, end, order, last, stop, commands, lead, lead_weights_t, lead_intercept,
            lead_spread, first_step, plan, spread):
    """Compiled plan of ``windows[0]``, its rows ``first_step`` .. ``first_step + len(plan) - 1``
    (numba source; the module notes, "Plan").

    The k nearest keys (:func:`_nearest_rows`, leaf order; ``order`` maps them to window
    numbers), their inverse-distance weights, then per step h = 1 .. len(plan) the weighted
    move of each neighbour's own future ``commands[min(last + h, stop - 1)] - commands[last]``
    added to the window's last pose, and the weighted standard deviation of those moves into
    ``spread``. With ``lead`` > 0 the first ``lead`` steps are then the linear chain
    (``lead_weights_t``, ``lead_intercept``) and the rest continue from it
    (:func:`lead_handover`; ``lead_spread`` (lead, d) its spread, (0, d): keep the plan's).
    The same operations in the same order as the numpy form of ``_plan``; a row's value does
    not depend on how many rows are made.
    """
    d = windows.shape[2]
    dist = np.empty((1, k))
    which = np.empty((1, k), dtype=np.int64)
    _nearest_rows(windows, inverse, lags, k, keys, keys_t, dims, splits, lesser, greater, start,
                  end, dist, which)
    weight = np.empty(k)
    _inverse_weights(dist, 0, eps, weight)
    # each neighbour's last row, segment end and pose, once; then per step its row's joints
    # read contiguously. Each (step, joint) sum still runs over the neighbours in order, as
    # the numpy form's cumsum does (the same bits).
    first = np.empty(k, dtype=np.int64)
    final = np.empty(k, dtype=np.int64)
    base = np.empty((k, d))
    for m in range(k):
        w = order[which[0, m]]
        first[m], final[m] = last[w], stop[w] - 1
        for j in range(d):
            base[m, j] = commands[last[w], j]
    move = np.empty((k, d))
    for h in range(plan.shape[0]):
        _follow_row(windows, lags, commands, weight, first, final, base, move, first_step + h,
                    plan[h], spread[h])
    if lead > 0:
        _hand_over(windows, lags, lead, lead_weights_t, lead_intercept, lead_spread, first_step,
                   plan, spread, weight, first, final, base, move, commands)


def _follow_row(windows, lags, commands, weight, first, final, base, move, h,  # noqa: ANN001
                row_out, spread_out):
    """Row ``h`` (0: the first miss) of the followed futures: the weighted mean move and its
    weighted standard deviation, per joint."""
    k, d = move.shape
    for j in range(d):
        row_out[j] = 0.0
        spread_out[j] = 0.0
    for m in range(k):
        row = min(first[m] + h + 1, final[m])
        for j in range(d):
            move[m, j] = commands[row, j] - base[m, j]
            row_out[j] += weight[m] * move[m, j]
    for m in range(k):
        for j in range(d):
            dev = move[m, j] - row_out[j]
            spread_out[j] += weight[m] * dev * dev
    for j in range(d):
        row_out[j] = windows[0, lags - 1, j] + row_out[j]
        spread_out[j] = np.sqrt(spread_out[j])


def _hand_over(windows, lags, lead, weights_t, intercept, lead_spread, first_step,  # noqa: ANN001
               plan, spread, weight, first, final, base, move, commands):
    """:func:`lead_handover` in place on rows ``first_step ..`` (numba source, the same
    operations in the same order): the chain's lag sum ``acc = intercept[j]; acc +=
    weights_t[m, j] * window[m]``; a row past the chain continues from the chain's last row by
    the followed futures' move since row ``a - 1`` (made again here if not in ``plan``)."""
    steps, d = plan.shape
    a = min(lead, first_step + steps)
    buffer = np.empty((lags, d))
    for r in range(lags):
        for j in range(d):
            buffer[r, j] = windows[0, r, j]
    chain = np.empty((a, d))
    for h in range(a):
        for j in range(d):
            acc = intercept[j]
            for r in range(lags):
                for c in range(d):
                    acc += weights_t[r * d + c, j] * buffer[r, c]
            chain[h, j] = acc
        for r in range(lags - 1):
            for j in range(d):
                buffer[r, j] = buffer[r + 1, j]
        for j in range(d):
            buffer[lags - 1, j] = chain[h, j]
    pivot = np.empty(d)            # the followed futures' row a - 1
    if a - 1 >= first_step:
        for j in range(d):
            pivot[j] = plan[a - 1 - first_step, j]
    else:
        unused = np.empty(d)
        _follow_row(windows, lags, commands, weight, first, final, base, move, a - 1, pivot,
                    unused)
    for h in range(steps):
        hh = first_step + h
        for j in range(d):
            if hh >= a:
                plan[h, j] = chain[a - 1, j] + (plan[h, j] - pivot[j])
            else:
                plan[h, j] = chain[hh, j]
                if lead_spread.shape[0] >= a:
                    spread[h, j] = lead_spread[hh, j]


def _compiled() -> Any:
    """(match, nearest) compiled, or None without numba (imported lazily)."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return None
    from foreco.jit import njit_cached, rebind

    insert = njit_cached(_insert)
    key = njit_cached(_window_key)
    search = njit_cached(rebind(_search, _insert=insert))
    scan = njit_cached(rebind(_scan, _insert=insert))
    nearest = njit_cached(rebind(_nearest_rows, _window_key=key, _search=search, _scan=scan))
    weights = njit_cached(_inverse_weights)
    match = njit_cached(rebind(_match, _nearest_rows=nearest, _inverse_weights=weights))
    row = njit_cached(_follow_row)
    follow = njit_cached(rebind(_follow, _nearest_rows=nearest, _follow_row=row,
                                _inverse_weights=weights,
                                _hand_over=njit_cached(rebind(_hand_over, _follow_row=row))))
    return match, nearest, follow, weights


_COMPILED: Any = None


def _numba_match() -> Any:
    """:func:`_match` compiled, or None without numba."""
    global _COMPILED
    if _COMPILED is None:
        _COMPILED = _compiled() or False
    return _COMPILED[0] if _COMPILED else None


def _numba_nearest() -> Any:
    """:func:`_nearest_rows` compiled (call only after :func:`_numba_match` found numba)."""
    _numba_match()
    return _COMPILED[1]


def _numba_inverse_weights() -> Any:
    """:func:`_inverse_weights` compiled (call only after :func:`_numba_match` found numba)."""
    _numba_match()
    return _COMPILED[3]


def _numba_follow() -> Any:
    """:func:`_follow` compiled (call only after :func:`_numba_match` found numba)."""
    _numba_match()
    return _COMPILED[2]
