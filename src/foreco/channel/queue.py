"""The access-point queue: per-command delays from the 802.11 model's service law.

Commands of one robot arrive at the access point (AP) every ``period_s`` (Omega) and wait in a
FIFO with one server, the AP's MAC. Two service laws (``service=``, :func:`service_law`):

``"exact"`` (:class:`ExactService`; the default, :data:`DEFAULT_SERVICE`)
    The service a frame can have: delivered after j retransmissions, ``T_s + j T_c`` plus the
    backoff counters it drew (``c_k ~ U{0..W_k - 1}`` per stage) times the model's decrement
    duration; dropped, ``R T_c`` plus every stage's counters. Sampled by a numba kernel with a
    bit-identical numpy fallback.

``"hexp"`` (:class:`ServiceMixture`)
    The paper's hyperexponential: with
    probability ``a[j]`` the frame is delivered after exactly ``j`` retransmissions and its service
    is exponential with mean ``E_j``; with probability ``a[-1]`` the retry limit is exceeded, the
    frame is dropped, and the MAC still spent an exponential time of mean ``loss_service_s`` on it.
    This is the G/HEXP/1/Q system of the FoReCo paper (D/HEXP/1/Q here: the arrivals are
    deterministic).

What ``Q`` (``queue_size``) counts
    Q is the most commands **in the system**, the one in service included (Kendall's K).
    A command that arrives while Q commands are in the system is dropped (buffer full).
    Q = 1 means no waiting room: a command is admitted only if the MAC is idle. A departure
    at the very instant of an arrival frees its place first.

Delay of a command
    ``transport_delay_s + waiting + own service`` (its sojourn plus the fixed wired/processing
    delay D); ``inf`` if it was dropped for buffer full or its service took the loss branch.

Two implementations of the same recursion: a numba kernel (compiled lazily, cached on disk)
and a pure-Python fallback that gives bit-identical results; ``engine="auto"`` takes numba
when it is installed. The reference is Ciw (:func:`ciw_queue_delays`,
:func:`ciw_command_delays`); see ``docs/queue.md`` for its conventions and the agreement.
"""

from __future__ import annotations

import importlib.util
import random
from dataclasses import dataclass
from typing import Any

import numpy as np

from foreco.channel.losses import _check_count, _check_rng
from foreco.errors import ConfigError

__all__ = [
    "ExactService",
    "ServiceMixture",
    "service_law",
    "sample_service",
    "queue_delays",
    "command_delays",
    "ciw_queue_delays",
    "ciw_command_delays",
]

_ENGINES = ("auto", "numba", "python")
_SUM_TOL = 1e-6


# --------------------------------------------------------------------------- service mixture
def _positive_float(value: object, name: str, *, allow_zero: bool = False) -> float:
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ConfigError(f"'{name}' must be a finite number, got {value!r}") from None
    if not np.isfinite(x) or x < 0.0 or (x == 0.0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ConfigError(f"'{name}' must be a finite number {bound}, got {value!r}")
    return x


def _float_vector(value: object, name: str) -> np.ndarray:
    try:
        x = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"'{name}' must be a 1-D array of numbers, got {value!r}") from None
    if x.ndim != 1:
        raise ConfigError(f"'{name}' must be a 1-D array, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ConfigError(f"'{name}' must be finite, got {x!r}")
    return x


class _BranchLaw:
    """What a service law with branch probabilities ``a`` (delivered after j retransmissions,
    the loss branch last) and ``branch_means_s`` derives from them."""

    a: np.ndarray

    @property
    def loss_probability(self) -> float:
        """``a[-1]``: probability that the retry limit is exceeded."""
        return float(self.a[-1])

    @property
    def mean_service_s(self) -> float:
        """Mean MAC time per frame, lost ones included: ``sum_j a_j mean_j``."""
        return float(self.a @ self.branch_means_s)

    @property
    def mean_delivered_service_s(self) -> float:
        """Mean service of delivered frames: ``sum_{j<m} a_j mean_j / (1 - a_loss)`` (nan if
        none)."""
        delivered = 1.0 - self.loss_probability
        if delivered <= 0.0:
            return float("nan")
        return float(self.a[:-1] @ self.branch_means_s[:-1] / delivered)


@dataclass(frozen=True, eq=False)  # array fields: compare the arrays, not the objects
class ServiceMixture(_BranchLaw):
    """Hyperexponential MAC service time of one frame.

    Attributes
    ----------
    a : ndarray of shape (m + 1,)
        ``a[j]`` (j < m): probability that a frame is delivered after exactly j
        retransmissions; ``a[m]``: probability that it is dropped (retry limit exceeded).
        Non-negative and sums to 1 (within 1e-6; it is renormalised).
    mean_delay_s : ndarray of shape (m,)
        ``E_j``: mean service time of a frame delivered after j retransmissions, > 0.
    loss_service_s : float
        Mean time the MAC spends on a frame it drops (> 0 when ``a[m] > 0``).
    """

    a: np.ndarray
    mean_delay_s: np.ndarray
    loss_service_s: float

    def __post_init__(self) -> None:
        a = _float_vector(self.a, "a")
        e = _float_vector(self.mean_delay_s, "mean_delay_s")
        if a.size < 2:
            raise ConfigError(f"'a' needs at least 2 entries (delivered ..., lost), got {a!r}")
        if np.any(a < 0.0):
            raise ConfigError(f"'a' must be non-negative, got {a!r}")
        if abs(a.sum() - 1.0) > _SUM_TOL:
            raise ConfigError(f"'a' must sum to 1, got sum {a.sum()!r} for a={a!r}")
        if e.shape != (a.size - 1,):
            raise ConfigError(
                f"'mean_delay_s' must have len(a) - 1 = {a.size - 1} entries, got {e.size}")
        if np.any(e <= 0.0):
            raise ConfigError(f"'mean_delay_s' must be > 0, got {e!r}")
        loss_s = _positive_float(self.loss_service_s, "loss_service_s", allow_zero=a[-1] == 0)
        a = a / a.sum()
        a.setflags(write=False)
        e.setflags(write=False)
        object.__setattr__(self, "a", a)
        object.__setattr__(self, "mean_delay_s", e)
        object.__setattr__(self, "loss_service_s", loss_s)

    @classmethod
    def from_model(cls, model: Any) -> ServiceMixture:
        """Take ``a``, ``mean_delay_s`` and ``loss_service_s`` from a model result (duck-typed)."""
        if isinstance(model, cls):
            return model
        values = {}
        for field in ("a", "mean_delay_s", "loss_service_s"):
            if not hasattr(model, field):
                raise ConfigError(
                    f"'model' must have attribute {field!r} (a, mean_delay_s, loss_service_s), "
                    f"got {type(model).__name__}")
            values[field] = getattr(model, field)
        return cls(**values)

    @property
    def branch_means_s(self) -> np.ndarray:
        """ndarray of shape (m + 1,): mean of every branch, the loss branch last."""
        return np.append(self.mean_delay_s, self.loss_service_s)


def sample_service(mixture: ServiceMixture | Any, n: int, rng: np.random.Generator, *,
                   service: str | None = None,
                   engine: str = "auto") -> tuple[np.ndarray, np.ndarray]:
    """Draw n MAC service times.

    Parameters
    ----------
    mixture : 802.11 model result, ExactService or ServiceMixture
        (any object with ``a``, ``mean_delay_s``, ``loss_service_s`` for ``"hexp"``).
    n : int
    rng : numpy.random.Generator
    service : {"exact", "hexp"}, optional
        The law (:func:`service_law`); None: the law object given, else :data:`DEFAULT_SERVICE`.
    engine : {"auto", "numba", "python"}
        Of the exact sampler (both give identical results from the same draws).

    Returns
    -------
    service_s : ndarray of shape (n,)
        ``"exact"``: ``T_s + j T_c`` plus the drawn backoff counters times the decrement
        duration (:class:`ExactService`). ``"hexp"``: branch j (probability ``a[j]``) is
        exponential with mean ``E_j``, the loss branch has mean ``loss_service_s``.
    lost : ndarray of bool, shape (n,)
        True where the loss branch was drawn (retry limit exceeded).
    """
    law = service_law(mixture, service)
    n = _check_count(n, "n")
    rng = _check_rng(rng)
    return _sample_law(law, n, rng, _resolve_engine(engine))


def _sample_service(mix: ServiceMixture, n: int,
                    rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    cdf = np.cumsum(mix.a[:-1])
    branch = np.searchsorted(cdf, rng.random(n), side="right")  # 0 .. m, m = loss
    service = rng.standard_exponential(n) * mix.branch_means_s[branch]
    return service, branch == mix.a.size - 1


# --------------------------------------------------------------------------- exact service law
_SERVICES = ("exact", "hexp")
#: the law a model result gets when none is named: the service a frame can actually have (the
#: paper's hyper-exponential, "hexp", overstates the tail; docs/queue.md compares the two)
DEFAULT_SERVICE = "exact"


@dataclass(frozen=True, eq=False)  # array fields: compare the arrays, not the objects
class ExactService(_BranchLaw):
    """The service time a frame can actually have under the 802.11 model's backoff law.

    A frame is delivered after exactly ``j`` retransmissions with probability ``a[j]``
    (j < R, R = the retry limit = attempts per frame) and dropped with probability ``a[R]``.
    Its stage-k backoff counter is ``c_k ~ U{0 .. W_k - 1}`` and every decrement of stage k
    lasts ``sigma_k = decrement_s[k]`` (the model's mean wall-clock duration of one backoff
    decrement), so

    * delivered after j retransmissions: ``T_s + j T_c + sum_{k<=j} sigma_k c_k``;
    * dropped (all R attempts failed): ``R T_c + sum_{k<R} sigma_k c_k``, the time the
      frame held the MAC.

    No branch can exceed its backoff windows: a delivered frame's service lies in
    ``[T_s, T_s + j T_c + sum_{k<=j} sigma_k (W_k - 1)]``.

    Attributes
    ----------
    a : ndarray of shape (R + 1,)
        Branch probabilities, the loss last (non-negative, sum 1 within 1e-6; renormalised).
    windows : ndarray of int, shape (R,)
        ``W_k``: backoff values of stage k (>= 1).
    success_s, collision_s : float
        ``T_s`` and ``T_c`` (> 0).
    decrement_s : ndarray of shape (R,)
        ``sigma_k``: duration of one backoff decrement of stage k (>= 0); a number is the
        same for every stage.
    """

    a: np.ndarray
    windows: np.ndarray
    success_s: float
    collision_s: float
    decrement_s: np.ndarray

    def __post_init__(self) -> None:
        a = _float_vector(self.a, "a")
        if a.size < 2:
            raise ConfigError(f"'a' needs at least 2 entries (delivered ..., lost), got {a!r}")
        if np.any(a < 0.0):
            raise ConfigError(f"'a' must be non-negative, got {a!r}")
        if abs(a.sum() - 1.0) > _SUM_TOL:
            raise ConfigError(f"'a' must sum to 1, got sum {a.sum()!r} for a={a!r}")
        w = _float_vector(self.windows, "windows")
        if w.shape != (a.size - 1,):
            raise ConfigError(f"'windows' must have len(a) - 1 = {a.size - 1} entries, "
                              f"got {w.size}")
        if np.any(w < 1.0) or np.any(w != np.round(w)):
            raise ConfigError(f"'windows' must be integers >= 1, got {w!r}")
        ts = _positive_float(self.success_s, "success_s")
        tc = _positive_float(self.collision_s, "collision_s")
        sigma = np.array(self.decrement_s, dtype=float) if np.ndim(self.decrement_s) else \
            np.full(w.size, _positive_float(self.decrement_s, "decrement_s", allow_zero=True))
        sigma = _float_vector(sigma, "decrement_s")
        if sigma.shape != w.shape or np.any(sigma < 0.0):
            raise ConfigError(f"'decrement_s' must be a number >= 0 or {w.size} of them "
                              f"(one per stage), got {self.decrement_s!r}")
        a = a / a.sum()
        w = w.astype(np.int64)
        for x in (a, w, sigma):
            x.setflags(write=False)
        object.__setattr__(self, "a", a)
        object.__setattr__(self, "windows", w)
        object.__setattr__(self, "success_s", ts)
        object.__setattr__(self, "collision_s", tc)
        object.__setattr__(self, "decrement_s", sigma)

    @classmethod
    def from_model(cls, model: Any) -> ExactService:
        """The law of an 802.11 model result (duck-typed): ``a``, the windows, ``T_s``, ``T_c``
        of ``model.profile`` and the decrement duration: ``model.sigma_by_stage_s`` (one per
        backoff stage) where the model has it, else ``model.sigma_avg_s`` (the mean
        wall-clock duration of one decrement over a frame's decrements) for every stage."""
        if isinstance(model, cls):
            return model
        for field in ("a", "profile", "sigma_avg_s"):
            if not hasattr(model, field):
                raise ConfigError(
                    f"'model' must have attribute {field!r} (a, profile, sigma_avg_s) for "
                    f"service='exact', got {type(model).__name__}")
        prof = model.profile
        a = np.asarray(model.a, dtype=float)
        sigma = getattr(model, "sigma_by_stage_s", None)
        return cls(a=a, windows=[prof.window(k) for k in range(a.size - 1)],
                   success_s=prof.success_s, collision_s=prof.collision_s,
                   decrement_s=model.sigma_avg_s if sigma is None else sigma)

    @property
    def retry_limit(self) -> int:
        """R: attempts per frame (``len(a) - 1``)."""
        return int(self.a.size - 1)

    def _branch(self, backoff: np.ndarray) -> np.ndarray:
        r = self.retry_limit
        cum = np.cumsum(backoff * self.decrement_s)
        delivered = self.success_s + np.arange(r) * self.collision_s + cum
        return np.append(delivered, r * self.collision_s + cum[-1])

    @property
    def branch_means_s(self) -> np.ndarray:
        """ndarray (R + 1,): mean service of each branch, ``T_s + j T_c + sum_{k<=j} sigma_k
        (W_k - 1) / 2``, the loss branch ``R T_c + sum_k sigma_k (W_k - 1) / 2`` last."""
        return self._branch((self.windows - 1) / 2.0)

    @property
    def branch_max_s(self) -> np.ndarray:
        """ndarray (R + 1,): the longest service of each branch (every counter at W_k - 1)."""
        return self._branch((self.windows - 1).astype(float))

    @property
    def max_service_s(self) -> float:
        """No frame's service exceeds ``T_s + R T_c + sum_k sigma_k (W_k - 1)``."""
        return float(self.success_s + self.branch_max_s[-1])


def service_law(model: Any, service: str | None = None) -> ServiceMixture | ExactService:
    """The service law of ``model`` that the AP queue samples.

    Parameters
    ----------
    model : 802.11 model result, :class:`ExactService` or :class:`ServiceMixture`
    service : {"exact", "hexp"}, optional
        ``"exact"``: :class:`ExactService` (the backoff counters a frame draws; needs
        ``model.profile`` and ``model.sigma_avg_s``). ``"hexp"``: the paper's
        hyper-exponential :class:`ServiceMixture` (G/HEXP/1/Q). None (default): a law object
        given as ``model`` is used as it is, any other model gets :data:`DEFAULT_SERVICE`
        (``"hexp"`` for now).
    """
    if service is not None and service not in _SERVICES:
        raise ConfigError(f"'service' must be one of {_SERVICES}, got {service!r}")
    if service is None:
        if isinstance(model, (ServiceMixture, ExactService)):
            return model
        service = DEFAULT_SERVICE
    if service == "exact":
        if isinstance(model, ServiceMixture):
            raise ConfigError("'service' is 'exact' but the model is a ServiceMixture (the "
                              "hyper-exponential law has no backoff windows); pass the 802.11 "
                              "model result, an ExactService, or service='hexp'")
        return ExactService.from_model(model)
    if isinstance(model, ExactService):
        raise ConfigError("'service' is 'hexp' but the model is an ExactService; pass the "
                          "802.11 model result or a ServiceMixture")
    return ServiceMixture.from_model(model)


def _exact_kernel(branch, u, windows, success_s, collision_s, decrement_s,
                  service, lost):  # noqa: ANN001
    """Sum the drawn backoff counters of each frame; one source for numba and for Python.

    ``u`` holds, frame after frame, one uniform per stage the frame went through
    (``min(branch + 1, R)``); the counter of stage k is ``floor(u * W_k)``, uniform on
    ``0 .. W_k - 1``. The backoff ``sum_k sigma_k c_k`` is accumulated stage by stage from
    0.0, so the numpy fallback (:func:`_exact_numpy`) does the same floating-point operations
    in the same order.
    """
    r = len(windows)
    pos = 0
    for i in range(len(branch)):
        b = branch[i]
        stages = b + 1 if b < r else r
        backoff = 0.0
        for k in range(stages):
            backoff += decrement_s[k] * np.floor(u[pos] * windows[k])
            pos += 1
        if b < r:
            service[i] = (success_s + b * collision_s) + backoff
            lost[i] = False
        else:
            service[i] = r * collision_s + backoff
            lost[i] = True


def _numba_exact() -> Any:
    from foreco.jit import njit_cached

    return njit_cached(_exact_kernel)


def _exact_numpy(branch: np.ndarray, u: np.ndarray, windows: np.ndarray, success_s: float,
                 collision_s: float, decrement_s: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_exact_kernel` vectorised (the fallback without numba; identical results)."""
    r = windows.size
    stages = np.minimum(branch + 1, r)
    starts = np.cumsum(stages) - stages
    backoff = np.zeros(branch.size)
    for k in range(r):   # stage by stage, as the kernel adds them (+ 0.0 past a frame's last)
        here = stages > k
        step = np.zeros(branch.size)
        step[here] = decrement_s[k] * np.floor(u[starts[here] + k] * windows[k])
        backoff += step
    lost = branch >= r
    service = np.where(lost, r * collision_s + backoff,
                       (success_s + branch * collision_s) + backoff)
    return service, lost


def _exact_draws(law: ExactService, n: int,
                 rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The random draws of n exact service times: the branch, then one uniform per stage."""
    cdf = np.cumsum(law.a[:-1])
    branch = np.searchsorted(cdf, rng.random(n), side="right").astype(np.int64)  # R = loss
    total = int(np.minimum(branch + 1, law.retry_limit).sum())
    return branch, rng.random(total)


def _sample_exact(law: ExactService, n: int, rng: np.random.Generator,
                  engine: str) -> tuple[np.ndarray, np.ndarray]:
    branch, u = _exact_draws(law, n, rng)
    windows = law.windows.astype(float)
    sigma = np.ascontiguousarray(law.decrement_s)
    if engine == "numba":
        service = np.empty(n)
        lost = np.empty(n, dtype=np.bool_)
        _numba_exact()(branch, u, windows, law.success_s, law.collision_s, sigma, service, lost)
        return service, lost
    return _exact_numpy(branch, u, windows, law.success_s, law.collision_s, sigma)


def _sample_law(law: ServiceMixture | ExactService, n: int, rng: np.random.Generator,
                engine: str) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(law, ExactService):
        return _sample_exact(law, n, rng, engine)
    return _sample_service(law, n, rng)


# --------------------------------------------------------------------------- the recursion
def _lindley_kernel(arrivals, service, queue_size, ring, departures, admitted):  # noqa: ANN001
    """Finite-buffer FIFO Lindley recursion; one source for numba and for plain Python.

    ``ring`` holds the departure times of the last ``len(ring)`` admitted commands
    (``len(ring) == min(queue_size, n)``); departures of a FIFO single server are
    non-decreasing, so the system is full exactly when the command admitted ``queue_size``
    admissions ago has not left yet.
    """
    n = len(arrivals)
    size = len(ring)
    count = 0
    head = 0
    last = -np.inf
    for i in range(n):
        t = arrivals[i]
        if count >= queue_size and ring[head] > t:
            admitted[i] = False
            departures[i] = np.inf
            continue
        start = t if t > last else last
        last = start + service[i]
        departures[i] = last
        admitted[i] = True
        ring[head] = last
        head += 1
        if head == size:
            head = 0
        count += 1


def _numba_kernel() -> Any:
    from foreco.jit import njit_cached

    return njit_cached(_lindley_kernel)


def _resolve_engine(engine: object) -> str:
    if engine not in _ENGINES:
        raise ConfigError(f"'engine' must be one of {_ENGINES}, got {engine!r}")
    if engine == "auto":
        return "numba" if importlib.util.find_spec("numba") is not None else "python"
    if engine == "numba" and importlib.util.find_spec("numba") is None:
        raise ConfigError("'engine' is 'numba' but numba is not installed (pip install numba)")
    return str(engine)


def _departures(arrivals: np.ndarray, service: np.ndarray, queue_size: int,
                engine: str) -> tuple[np.ndarray, np.ndarray]:
    n = arrivals.size
    size = max(1, min(queue_size, n))
    if engine == "numba":
        departures = np.empty(n)
        admitted = np.empty(n, dtype=np.bool_)
        _numba_kernel()(arrivals, service, queue_size, np.empty(size), departures, admitted)
        return departures, admitted
    dep = [0.0] * n
    adm = [False] * n
    _lindley_kernel(arrivals.tolist(), service.tolist(), queue_size, [0.0] * size, dep, adm)
    return np.array(dep, dtype=float), np.array(adm, dtype=bool)


def _check_queue_inputs(arrivals_s: object, service_s: object,
                        queue_size: object) -> tuple[np.ndarray, np.ndarray, int]:
    arrivals = np.ascontiguousarray(_float_vector(arrivals_s, "arrivals_s"))
    service = np.ascontiguousarray(_float_vector(service_s, "service_s"))
    if service.shape != arrivals.shape:
        raise ConfigError(f"'service_s' must have the shape of 'arrivals_s' {arrivals.shape}, "
                          f"got {service.shape}")
    if np.any(np.diff(arrivals) < 0.0):
        i = int(np.flatnonzero(np.diff(arrivals) < 0.0)[0])
        raise ConfigError(f"'arrivals_s' must be non-decreasing, got arrivals_s[{i + 1}]="
                          f"{arrivals[i + 1]!r} < arrivals_s[{i}]={arrivals[i]!r}")
    if np.any(service < 0.0):
        raise ConfigError(f"'service_s' must be >= 0, got min {service.min()!r}")
    return arrivals, service, _check_count(queue_size, "queue_size", 1)


def queue_delays(arrivals_s: np.ndarray, service_s: np.ndarray, queue_size: int, *,
                 engine: str = "auto") -> tuple[np.ndarray, np.ndarray]:
    """Sojourn times in a finite-buffer FIFO single-server queue (Lindley recursion).

    Parameters
    ----------
    arrivals_s : ndarray of shape (n,)
        Arrival times, non-decreasing.
    service_s : ndarray of shape (n,)
        Service time each command would get if admitted (>= 0).
    queue_size : int
        Q >= 1, the most commands in the system, the one in service included. A command that
        arrives while Q are in the system is dropped; a departure at the same instant as an
        arrival leaves first.
    engine : {"auto", "numba", "python"}
        "auto" uses numba when installed; both give identical results.

    Returns
    -------
    sojourn_s : ndarray of shape (n,)
        Waiting plus service time; ``inf`` for dropped commands.
    admitted : ndarray of bool, shape (n,)
    """
    arrivals, service, q = _check_queue_inputs(arrivals_s, service_s, queue_size)
    departures, admitted = _departures(arrivals, service, q, _resolve_engine(engine))
    return departures - arrivals, admitted


# --------------------------------------------------------------------------- command delays
def _check_common(n_commands: object, period_s: object, queue_size: object,
                  transport_delay_s: object, rng: object, shared_queue: object,
                  n_stations: object, model: Any) -> tuple[int, float, int, float, int]:
    n = _check_count(n_commands, "n_commands", 1)
    period = _positive_float(period_s, "period_s")
    q = _check_count(queue_size, "queue_size", 1)
    transport = _positive_float(transport_delay_s, "transport_delay_s", allow_zero=True)
    _check_rng(rng)
    if not isinstance(shared_queue, (bool, np.bool_)):
        raise ConfigError(f"'shared_queue' must be a bool, got {shared_queue!r}")
    stations = 1
    if shared_queue:
        if n_stations is None:
            n_stations = getattr(model, "n_stations", None)
            if n_stations is None:
                raise ConfigError("'n_stations' is required with shared_queue=True "
                                  "(the model has no 'n_stations'), got None")
        stations = _check_count(n_stations, "n_stations", 1)
    elif n_stations is not None:
        _check_count(n_stations, "n_stations", 1)
    return n, period, q, transport, stations


def _shared_arrivals(n: int, period: float, phases: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All robots' arrivals in time order, and the index in that order of robot 0's commands."""
    grid = np.arange(n)[:, None] * period + phases[None, :]  # (n, n_stations)
    flat = grid.ravel()
    order = np.argsort(flat, kind="stable")
    position = np.empty_like(order)
    position[order] = np.arange(order.size)
    return flat[order], position.reshape(grid.shape)[:, 0]


def command_delays(model: Any, n_commands: int, period_s: float, queue_size: int,
                   transport_delay_s: float, rng: np.random.Generator, *,
                   shared_queue: bool = False, n_stations: int | None = None,
                   engine: str = "auto", service: str | None = None) -> np.ndarray:
    """Delay of each command of one robot through the AP queue (fast path).

    Parameters
    ----------
    model : 802.11 model result, :class:`ExactService` or :class:`ServiceMixture`
    n_commands : int
        Commands of the robot, sent at ``k * period_s`` (k = 0 .. n_commands - 1).
    period_s : float
        Omega, > 0.
    queue_size : int
        Q >= 1 commands in the AP, the one in service included.
    transport_delay_s : float
        D >= 0, added to every delivered command.
    rng : numpy.random.Generator
    shared_queue : bool
        False (the paper): only this robot's commands use the AP queue; the other robots act
        through contention, already in ``a`` and ``E_j``. True: the commands of all
        ``n_stations`` robots (period ``period_s`` each, phases uniform in [0, period_s),
        drawn once) go through one AP queue; the delays of robot 0 are returned.
    n_stations : int, optional
        Robots sharing the queue; default ``model.n_stations``. Used only if ``shared_queue``.
    engine : {"auto", "numba", "python"}
    service : {"exact", "hexp"}, optional
        The service law (:func:`service_law`): ``"exact"`` the
        backoff counters a frame draws, ``"hexp"`` the paper's hyper-exponential.

    Returns
    -------
    ndarray of shape (n_commands,)
        Seconds; ``inf`` = lost (buffer full, or retry limit exceeded).
    """
    law = service_law(model, service)
    n, period, q, transport, stations = _check_common(
        n_commands, period_s, queue_size, transport_delay_s, rng, shared_queue, n_stations,
        model)
    eng = _resolve_engine(engine)
    if shared_queue:
        phases = rng.uniform(0.0, period, stations)
        arrivals, mine = _shared_arrivals(n, period, phases)
    else:
        arrivals, mine = np.arange(n) * period, slice(None)
    service_s, lost = _sample_law(law, arrivals.size, rng, eng)
    departures, admitted = _departures(arrivals, service_s, q, eng)
    delays = transport + (departures - arrivals)
    delays[~admitted | lost] = np.inf
    return delays[mine]


# --------------------------------------------------------------------------- Ciw reference
def _import_ciw() -> Any:
    try:
        import ciw  # lazy: optional heavy dependency
    except ImportError:
        raise ConfigError(
            "the Ciw reference path needs ciw (pip install 'foreco[queue]')") from None
    return ciw


_CIW_CLASSES: dict[str, type] = {}


def _ciw_classes() -> dict[str, type]:
    """Ciw distributions built on ``ciw.dists.Distribution`` (defined once ciw is imported)."""
    if _CIW_CLASSES:
        return _CIW_CLASSES
    ciw = _import_ciw()

    class Stream(ciw.dists.Distribution):
        """Inter-arrivals from ``dist``, the first one optionally ``first``; inf after n."""

        def __init__(self, dist: Any, n: int, first: float | None = None) -> None:
            self.dist, self.left, self.first = dist, n, first

        def sample(self, t: Any = None, ind: Any = None) -> float:
            if self.left <= 0:
                return float("inf")
            self.left -= 1
            if self.first is not None:
                first, self.first = self.first, None
                return first
            return self.dist.sample(t=t, ind=ind)

    class Replay(ciw.dists.Distribution):
        """Inter-arrivals that put Ciw's arrival dates on given times (no cumulative drift).

        Ciw dates an arrival as previous date + sample; returning ``a_k - previous`` with
        ``previous`` tracked exactly as Ciw computes it keeps every date within one rounding
        of ``a_k``; a plain Sequential of differences would drift by a cumulative sum.
        """

        def __init__(self, times: list[float]) -> None:
            self.times, self.k, self.prev = times, 0, 0.0

        def sample(self, t: Any = None, ind: Any = None) -> float:
            if self.k >= len(self.times):
                return float("inf")
            gap = max(self.times[self.k] - self.prev, 0.0)
            self.prev = self.prev + gap
            self.k += 1
            return gap

    class ByCustomer(ciw.dists.Distribution):
        """Service time of customer i = given[i - 1] (Ciw numbers customers from 1 on arrival).

        Sequential would hand the k-th value to the k-th customer *served*, so every rejected
        customer would shift the rest; indexing by id keeps one service time per command.
        """

        def __init__(self, values: list[float]) -> None:
            self.values = values

        def sample(self, t: Any = None, ind: Any = None) -> float:
            return self.values[ind.id_number - 1]

    _CIW_CLASSES.update(Stream=Stream, Replay=Replay, ByCustomer=ByCustomer)
    return _CIW_CLASSES


def _run_ciw(ciw: Any, arrivals: dict[str, Any], services: dict[str, Any], queue_size: int,
             n_total: int, seed: int) -> list[Any]:
    network = ciw.create_network(
        arrival_distributions={k: [v] for k, v in arrivals.items()},
        service_distributions={k: [v] for k, v in services.items()},
        number_of_servers=[1],
        queue_capacities=[int(queue_size) - 1],  # Ciw counts the waiting room only
    )
    py_state = random.getstate()
    ciw_rng = getattr(ciw, "rng", None)
    try:
        ciw.seed(seed)
        sim = ciw.Simulation(network)
        # every customer either leaves after service or is rejected: stop when all n have
        sim.simulate_until_max_customers(n_total, method="Finish")
        return sim.get_all_records(only=["service", "rejection"])
    finally:  # Ciw samples from the global `random` module: leave it as we found it
        random.setstate(py_state)
        if ciw_rng is not None:
            ciw.rng = ciw_rng


def ciw_queue_delays(arrivals_s: np.ndarray, service_s: np.ndarray,
                     queue_size: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`queue_delays` computed by Ciw (reference; slow, about 30k commands/s).

    Same parameters and returns as :func:`queue_delays`. Ciw's queue capacity is set to
    ``queue_size - 1`` (it counts the waiting room only) with one server; arrivals are
    replayed at ``arrivals_s`` (shifted so the first is >= 0) and customer i gets
    ``service_s[i]``. At exact ties between a departure and an arrival Ciw picks the order at
    random, whereas :func:`queue_delays` lets the departure go first.
    """
    arrivals, service, q = _check_queue_inputs(arrivals_s, service_s, queue_size)
    n = arrivals.size
    if n == 0:
        return np.empty(0), np.empty(0, dtype=bool)
    ciw = _import_ciw()
    cls = _ciw_classes()
    shift = max(0.0, -float(arrivals[0]))
    records = _run_ciw(ciw, {"c": cls["Replay"]((arrivals + shift).tolist())},
                       {"c": cls["ByCustomer"](service.tolist())}, q, n, seed=0)
    sojourn = np.full(n, np.inf)
    admitted = np.zeros(n, dtype=bool)
    for r in records:
        if r.record_type == "service":
            sojourn[r.id_number - 1] = r.waiting_time + r.service_time
            admitted[r.id_number - 1] = True
    return sojourn, admitted


def ciw_command_delays(model: Any, n_commands: int, period_s: float, queue_size: int,
                       transport_delay_s: float, rng: np.random.Generator, *,
                       shared_queue: bool = False, n_stations: int | None = None,
                       service: str | None = None) -> np.ndarray:
    """Reference for :func:`command_delays`: Ciw's own simulation of the AP queue.

    ``service`` picks the law as in :func:`command_delays` (:func:`service_law`).

    ``"exact"``: Ciw has no distribution for the backoff law, so the service times are drawn
    from ``rng`` exactly as :func:`command_delays` draws them (same order: the phases, then
    the service times) and Ciw gets customer i's own (by id, as in
    :func:`ciw_queue_delays`); Ciw runs the queue (``Deterministic`` arrivals per robot).
    A lost frame still holds the server; its command is ``inf`` as in the fast path (Ciw is
    told which frames drew the loss branch), so with the same seed the two agree command by
    command (to rounding).

    ``"hexp"`` (the paper's D/HEXP/1/Q): arrivals are ``ciw.dists.Deterministic(period_s)``
    (Ciw's first arrival is at ``period_s``; the dates are shifted back so command k is sent at
    ``k * period_s``), the service is ``ciw.dists.HyperExponential`` over every branch of the
    mixture, the loss branch included, so a lost frame holds the server as in the fast path.
    Ciw's sampler does not say which branch a customer drew, so **only buffer-full drops are
    ``inf`` here**: the result is the reference for the sojourn of admitted commands and the
    drop fraction (a retry-limit loss is independent of the queue state, so the fast path's
    loss fraction is ``p_drop + (1 - p_drop) * a_loss``). With ``shared_queue=True`` every
    robot is a Ciw customer class with its own phase, as in :func:`command_delays`. Ciw is
    seeded from ``rng``; the global ``random`` state is restored afterwards.

    Returns
    -------
    ndarray of shape (n_commands,)
        ``transport_delay_s`` + sojourn; ``inf`` = dropped, buffer full (``"hexp"``), or
        buffer full or retry limit exceeded (``"exact"``).
    """
    law = service_law(model, service)
    n, period, q, transport, stations = _check_common(
        n_commands, period_s, queue_size, transport_delay_s, rng, shared_queue, n_stations,
        model)
    ciw = _import_ciw()
    cls = _ciw_classes()
    names = [f"robot {r}" for r in range(stations)]
    if isinstance(law, ExactService):
        phases = rng.uniform(0.0, period, stations) if shared_queue else np.zeros(1)
        total = n * stations
        service_s, lost = _sample_exact(law, total, rng, _resolve_engine("auto"))
        arrivals = {name: cls["Stream"](ciw.dists.Deterministic(period), n,
                                        first=period + float(ph) if shared_queue else None)
                    for name, ph in zip(names, phases)}
        by_id = cls["ByCustomer"](service_s.tolist())  # Ciw numbers customers on arrival
        records = _run_ciw(ciw, arrivals, {name: by_id for name in names}, q, total, seed=0)
        mine = sorted((r for r in records if r.customer_class == names[0]),
                      key=lambda r: (r.arrival_date, r.id_number))
        delays = np.full(n, np.inf)
        for k, r in enumerate(mine[:n]):
            if r.record_type == "service" and not lost[r.id_number - 1]:
                delays[k] = transport + r.waiting_time + r.service_time
        return delays
    mix = law
    keep = mix.a > 0.0  # Ciw wants positive rates; zero-probability branches are dropped
    probs = (mix.a[keep] / mix.a[keep].sum()).tolist()  # Python lists: Ciw does `probs + [0]`
    rates = (1.0 / mix.branch_means_s[keep]).tolist()
    phases = rng.uniform(0.0, period, stations) if shared_queue else np.zeros(1)
    seed = int(rng.integers(2**63))
    arrivals = {name: cls["Stream"](ciw.dists.Deterministic(period), n,
                                    first=period + float(ph) if shared_queue else None)
                for name, ph in zip(names, phases)}
    services = {name: ciw.dists.HyperExponential(rates, probs) for name in names}
    records = _run_ciw(ciw, arrivals, services, q, n * stations, seed)
    mine = sorted((r for r in records if r.customer_class == names[0]),
                  key=lambda r: (r.arrival_date, r.id_number))
    delays = np.full(n, np.inf)
    for k, r in enumerate(mine[:n]):
        if r.record_type == "service":
            delays[k] = transport + r.waiting_time + r.service_time
    return delays
