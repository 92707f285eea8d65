"""The AP queue: exact agreement with Ciw, statistical agreement, invariants, Lemma 1, errors."""

from __future__ import annotations

import subprocess
import sys
from importlib.util import find_spec
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from foreco.channel.queue import (
    ServiceMixture,
    _departures,
    ciw_command_delays,
    ciw_queue_delays,
    command_delays,
    queue_delays,
    sample_service,
)
from foreco.errors import ConfigError

needs_ciw = pytest.mark.skipif(find_spec("ciw") is None, reason="ciw is not installed")
HAVE_NUMBA = find_spec("numba") is not None
PERIOD = 0.02
BATCHES = 20
Z_MAX = 4.0  # see test_hyperexponential_statistics_agree_with_ciw


def mixture(rho: float = 0.05, a_loss: float = 0.02, period: float = PERIOD) -> ServiceMixture:
    """An 802.11-shaped mixture (7 attempts, doubling windows) scaled to utilisation ``rho``.

    ``a_j`` decays geometrically (per-attempt failure 0.3), E_j follows the channel-model
    formula E_j = T_s + j T_c + sigma sum_{k<=j} (W_k - 1) / 2; the loss branch spends all
    seven attempts. The times are then scaled so that mean service = rho * period.
    """
    m, p_fail = 7, 0.3
    ts = tc = 100e-6
    sigma = 20e-6
    w = np.minimum(2 ** np.arange(m) * 16, 1024)
    backoff = sigma * np.cumsum((w - 1) / 2)
    e = ts + np.arange(m) * tc + backoff
    loss_s = m * tc + backoff[-1]
    a = p_fail ** np.arange(m) * (1 - p_fail)
    a = np.append(a / a.sum() * (1 - a_loss), a_loss)
    raw = ServiceMixture(a, e, loss_s)
    scale = rho * period / raw.mean_service_s
    return ServiceMixture(a, e * scale, loss_s * scale)


def batch_stats(values: list[np.ndarray]) -> tuple[float, float]:
    """Mean of per-batch statistics and its standard error."""
    x = np.asarray(values, dtype=float)
    return float(x.mean()), float(x.std(ddof=1) / np.sqrt(x.size))


@pytest.mark.parametrize("engine", ["python"] + (["numba"] if HAVE_NUMBA else []))
def test_hand_computed_queue(engine):
    """Q counts the command in service; a departure at an arrival's instant leaves first."""
    sojourn, admitted = queue_delays([0.0, 1.0, 2.0, 3.0], [2.5, 1.0, 1.0, 1.0], 2, engine=engine)
    # t=2: commands 0 (leaves 2.5) and 1 (leaves 3.5) are in the system -> dropped
    np.testing.assert_array_equal(admitted, [True, True, False, True])
    np.testing.assert_array_equal(sojourn, [2.5, 2.5, np.inf, 1.5])
    sojourn, admitted = queue_delays([0.0, 1.0], [1.0, 1.0], 1, engine=engine)
    assert admitted.all() and np.array_equal(sojourn, [1.0, 1.0])  # tie: departure first
    sojourn, admitted = queue_delays([0.0, 0.5], [1.0, 1.0], 1, engine=engine)
    np.testing.assert_array_equal(admitted, [True, False])  # Q = 1: no waiting room
    if find_spec("ciw") is not None:  # Ciw agrees where there is no exact tie
        ref = ciw_queue_delays([0.0, 1.0, 2.0, 3.0], [2.5, 1.0, 1.0, 1.0], 2)
        np.testing.assert_array_equal(ref[1], [True, True, False, True])
        np.testing.assert_allclose(ref[0], [2.5, 2.5, np.inf, 1.5], rtol=0, atol=1e-12)


def test_engine_auto_falls_back_without_numba(monkeypatch):
    import foreco.channel.queue as queue_module

    monkeypatch.setattr(queue_module.importlib.util, "find_spec", lambda name: None)
    assert queue_module._resolve_engine("auto") == "python"
    with pytest.raises(ConfigError, match="'engine'"):
        queue_module._resolve_engine("numba")


# --------------------------------------------------------------------------- (a) exact vs Ciw
@needs_ciw
@pytest.mark.parametrize("rho", [0.3, 0.97, 1.6], ids=["light", "near1", "overloaded"])
@pytest.mark.parametrize("q", [1, 2, 5, 50])
def test_given_service_times_fast_path_equals_ciw_exactly(rho, q):
    n = 2500
    rng = np.random.default_rng(1000 + q)
    mix = mixture(rho=rho)
    arrivals = np.arange(n) * PERIOD
    service, _ = sample_service(mix, n, rng)
    fast_sojourn, fast_admitted = queue_delays(arrivals, service, q)
    ciw_sojourn, ciw_admitted = ciw_queue_delays(arrivals, service, q)
    np.testing.assert_array_equal(fast_admitted, ciw_admitted)  # every drop decision
    ok = fast_admitted
    np.testing.assert_allclose(fast_sojourn[ok] - service[ok], ciw_sojourn[ok] - service[ok],
                               rtol=0, atol=1e-9)  # waits
    np.testing.assert_allclose(fast_sojourn[ok], ciw_sojourn[ok], rtol=0, atol=1e-9)
    assert np.all(np.isinf(ciw_sojourn[~ok])) and np.all(np.isinf(fast_sojourn[~ok]))
    if q == 1 or rho > 1:  # the cases were chosen so that the buffer does fill
        assert not ok.all()


@needs_ciw
def test_ciw_exact_with_irregular_arrivals():
    rng = np.random.default_rng(7)
    arrivals = 3.0 + np.cumsum(rng.exponential(0.01, 3000))
    service = rng.exponential(0.011, 3000)
    for q in (1, 3):
        fast = queue_delays(arrivals, service, q)
        ref = ciw_queue_delays(arrivals, service, q)
        np.testing.assert_array_equal(fast[1], ref[1])
        np.testing.assert_allclose(fast[0][fast[1]], ref[0][ref[1]], rtol=0, atol=1e-9)


# --------------------------------------------------------------------- (b) statistics vs Ciw
@needs_ciw
@pytest.mark.parametrize(("rho", "q"), [(0.3, 5), (0.95, 10), (1.5, 5)],
                         ids=["light", "near1", "overloaded"])
def test_hyperexponential_statistics_agree_with_ciw(rho, q):
    """Fast path vs Ciw's own HyperExponential, every branch (loss included) as service.

    Ciw cannot report which branch a customer drew, so both sides are compared on what they
    share: the sojourn of admitted commands (mean, p90, p99) and the buffer-full drop
    fraction. Each statistic is computed on each of 20 consecutive batches of 2000 commands
    (batch means absorb the queue's autocorrelation); the two batch averages must agree
    within Z_MAX = 4 combined standard errors: a two-sided 4-sigma band (about 1e-4 false
    alarms per statistic under normality; t with about 38 degrees of freedom: about 3e-4),
    loose enough that a correct implementation essentially never fails, tight enough to
    catch a wrong branch mean or probability (an error of a few per cent of the mean). The
    exact test above pins the meaning of Q; this one checks Ciw's own service sampler.
    """
    n = 40_000
    mix = mixture(rho=rho, a_loss=0.02)
    arrivals = np.arange(n) * PERIOD
    rng = np.random.default_rng(11)
    service, lost = sample_service(mix, n, rng)
    sojourn, admitted = queue_delays(arrivals, service, q)
    ref = ciw_command_delays(mix, n, PERIOD, q, 0.0, np.random.default_rng(12))

    def stats(soj: np.ndarray, adm: np.ndarray) -> dict[str, tuple[float, float]]:
        out: dict[str, list[float]] = {"mean": [], "p90": [], "p99": [], "drop": []}
        for s, a in zip(np.array_split(soj, BATCHES), np.array_split(adm, BATCHES)):
            out["mean"].append(s[a].mean())
            out["p90"].append(np.quantile(s[a], 0.90))
            out["p99"].append(np.quantile(s[a], 0.99))
            out["drop"].append(1.0 - a.mean())
        return {k: batch_stats(v) for k, v in out.items()}

    fast, ciw = stats(sojourn, admitted), stats(ref, np.isfinite(ref))
    for key in ("mean", "p90", "p99", "drop"):
        (m1, s1), (m2, s2) = fast[key], ciw[key]
        se = np.hypot(s1, s2)
        if key == "drop" and se == 0.0:  # light load: neither drops anything
            assert m1 == m2 == 0.0
            continue
        assert abs(m1 - m2) <= Z_MAX * se, (key, m1, m2, se)

    # the same seed through command_delays gives exactly these sojourns, losses marked inf
    delays = command_delays(mix, n, PERIOD, q, 0.001, np.random.default_rng(11))
    expected = np.where(admitted & ~lost, 0.001 + sojourn, np.inf)
    np.testing.assert_array_equal(delays, expected)
    # a retry-limit loss is independent of the queue state: P(inf) = p_drop + (1-p_drop) a_loss
    p_drop, se_drop = ciw["drop"]
    inf_frac, se_inf = batch_stats([np.isinf(d).mean() for d in np.array_split(delays, BATCHES)])
    predicted = p_drop + (1 - p_drop) * mix.loss_probability
    assert abs(inf_frac - predicted) <= Z_MAX * np.hypot(se_inf, se_drop) + 1e-12


@needs_ciw
@pytest.mark.parametrize("shared", [False, True], ids=["own-queue", "shared-queue"])
def test_command_delays_agree_with_ciw_without_losses(shared):
    """With a_loss = 0 both paths mean the same thing by inf (buffer full): compare delays."""
    n, stations, q = 6000, 4, 6
    period = 0.05
    mix = mixture(rho=0.22, a_loss=0.0, period=period)  # shared: total load 4 * 0.22 = 0.88
    kwargs = {"shared_queue": shared, "n_stations": stations}
    fast = command_delays(mix, n, period, q, 0.002, np.random.default_rng(5), **kwargs)
    ref = ciw_command_delays(mix, n, period, q, 0.002, np.random.default_rng(5), **kwargs)
    assert fast.shape == ref.shape == (n,)
    for stat in (np.mean, lambda x: np.quantile(x, 0.9), lambda x: np.quantile(x, 0.99)):
        m1, s1 = batch_stats([stat(b[np.isfinite(b)]) for b in np.array_split(fast, BATCHES)])
        m2, s2 = batch_stats([stat(b[np.isfinite(b)]) for b in np.array_split(ref, BATCHES)])
        assert abs(m1 - m2) <= Z_MAX * np.hypot(s1, s2)
    assert np.all(fast[np.isfinite(fast)] >= 0.002)


# ------------------------------------------------------------------------- (c) invariants
arrival_gaps = st.lists(st.one_of(st.just(0.0), st.floats(0.0, 0.05)), min_size=1, max_size=60)


@settings(max_examples=150, deadline=None)
@given(gaps=arrival_gaps, data=st.data(), q=st.integers(1, 6))
def test_queue_invariants(gaps, data, q):
    arrivals = np.cumsum(gaps)
    service = np.array(data.draw(st.lists(st.one_of(st.just(0.0), st.floats(0.0, 0.1)),
                                          min_size=len(gaps), max_size=len(gaps))))
    dep_py, adm_py = _departures(arrivals, service, q, "python")
    if HAVE_NUMBA:
        dep_numba, adm_numba = _departures(arrivals, service, q, "numba")
        np.testing.assert_array_equal(dep_numba, dep_py)  # the two engines agree bit for bit
        np.testing.assert_array_equal(adm_numba, adm_py)
    sojourn, admitted = queue_delays(arrivals, service, q)
    np.testing.assert_array_equal(admitted, adm_py)
    assert np.all(sojourn[admitted] >= 0.0) and np.all(np.isinf(sojourn[~admitted]))
    assert np.all(dep_py[admitted] - arrivals[admitted] >= service[admitted] - 1e-12)
    assert np.all(np.diff(dep_py[admitted]) >= 0.0)  # FIFO: departures in admission order
    assert admitted[0]
    # brute force: an arrival is dropped iff Q admitted commands are still in the system
    for i in range(arrivals.size):
        earlier = np.flatnonzero(admitted[:i])
        in_system = int(np.sum(dep_py[earlier] > arrivals[i]))
        assert in_system <= q
        assert admitted[i] == (in_system < q)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), q=st.integers(1, 8), rho=st.floats(0.01, 2.0),
       shared=st.booleans(), transport=st.floats(0.0, 0.01))
def test_command_delays_are_at_least_transport_or_inf(seed, q, rho, shared, transport):
    mix = mixture(rho=rho / 3 if shared else rho)
    d = command_delays(mix, 300, PERIOD, q, transport, np.random.default_rng(seed),
                       shared_queue=shared, n_stations=3)
    assert d.shape == (300,)
    assert np.all((d >= transport) | np.isinf(d))
    assert not np.any(np.isnan(d))
    again = command_delays(mix, 300, PERIOD, q, transport, np.random.default_rng(seed),
                           shared_queue=shared, n_stations=3, engine="python")
    np.testing.assert_array_equal(d, again)  # same seed, same bytes, either engine


def test_sample_service_branches_and_moments():
    mix = mixture(rho=0.5, a_loss=0.1)
    service, lost = sample_service(mix, 400_000, np.random.default_rng(3))
    assert service.shape == lost.shape == (400_000,) and lost.dtype == bool
    assert np.all(service >= 0)
    assert abs(lost.mean() - 0.1) < 4 * np.sqrt(0.1 * 0.9 / lost.size)
    se = service.std() / np.sqrt(service.size)
    assert abs(service.mean() - mix.mean_service_s) < 4 * se
    se_lost = service[lost].std() / np.sqrt(lost.sum())
    assert abs(service[lost].mean() - mix.loss_service_s) < 4 * se_lost


def test_from_model_duck_typing_and_shared_default():
    mix = mixture()
    model = SimpleNamespace(a=mix.a, mean_delay_s=mix.mean_delay_s,
                            loss_service_s=mix.loss_service_s, loss_probability=mix.a[-1],
                            n_stations=3)
    got = ServiceMixture.from_model(model)
    assert ServiceMixture.from_model(mix) is mix
    np.testing.assert_array_equal(got.a, mix.a)
    np.testing.assert_array_equal(got.mean_delay_s, mix.mean_delay_s)
    assert got.loss_service_s == mix.loss_service_s
    # a duck-typed model with only the mixture's fields: the hyper-exponential law by name
    # (the default law, "exact", needs the model's profile and decrement duration)
    d1 = command_delays(model, 200, PERIOD, 4, 0.0, np.random.default_rng(1), shared_queue=True,
                        service="hexp")
    d2 = command_delays(mix, 200, PERIOD, 4, 0.0, np.random.default_rng(1), shared_queue=True,
                        n_stations=3)
    np.testing.assert_array_equal(d1, d2)


# ------------------------------------------------------------------ (d) theory: Lemma 1
def _delivered_mean(rho: float, d_s: float, seed: int) -> tuple[float, float, float]:
    mix = mixture(rho=rho, a_loss=0.02)
    delays = command_delays(mix, 200_000, PERIOD, 10, d_s, np.random.default_rng(seed))
    mean, se = batch_stats([b[np.isfinite(b)].mean() for b in np.array_split(delays, BATCHES)])
    return mean, se, d_s + mix.mean_delivered_service_s


def test_lemma1_mean_delay_at_light_load():
    """E[delay | delivered] <= D + sum_j a_j E_j / (1 - a_loss), within Monte Carlo error.

    The delay of a delivered command is D + W + S, so its mean is the bound plus the mean
    wait E[W] >= 0: the bound is an equality when nothing waits, i.e. at light load. At
    rho = 0.005 (E_6 = 2.3 ms << Omega) the wait is below the Monte Carlo error and the mean
    matches the bound within 4 batch standard errors, from both sides. At rho = 0.02 (the
    unscaled 802.11 numbers of this mixture; E_6 = 9 ms) a frame with many retransmissions
    now and then delays the next command: the mean exceeds the bound by that wait, well
    under 2 %. At rho = 0.9 the waiting term dominates and the bound clearly fails.
    """
    d_s = 0.003
    mix = mixture(rho=0.005, a_loss=0.02)
    assert d_s + float(mix.a[:-1] @ mix.mean_delay_s) / (1 - mix.a[-1]) == pytest.approx(
        d_s + mix.mean_delivered_service_s)
    mean, se, bound = _delivered_mean(0.005, d_s, seed=2)
    assert bound - Z_MAX * se <= mean <= bound + Z_MAX * se
    mean, se, bound = _delivered_mean(0.02, d_s, seed=3)
    assert mean >= bound - Z_MAX * se and (mean - bound) / bound < 0.02
    mean, se, bound = _delivered_mean(0.9, d_s, seed=4)
    assert mean > bound + Z_MAX * se  # Lemma 1 is a light-load statement


def test_lemma1_tail_never_vanishes_with_losses():
    mix = mixture(rho=0.05, a_loss=0.02)
    delays = command_delays(mix, 100_000, PERIOD, 10, 0.003, np.random.default_rng(4))
    inf_frac = np.isinf(delays).mean()
    assert abs(inf_frac - 0.02) < 4 * np.sqrt(0.02 * 0.98 / delays.size)
    assert inf_frac > 0.0  # so P(delay > K) >= inf_frac > 0 for every K


@pytest.mark.parametrize("p_if", [0.05, 0.3])
def test_any_interference_makes_the_delay_unbounded(p_if):
    # the paper's Corollary: with an interferer, the retry limit is exceeded with probability
    # > 0, so no deadline K is met with certainty
    from foreco.channel import ieee80211_model

    model = ieee80211_model("802.11g", 25, p_if, 1111)
    assert model.loss_probability > 0
    delays = command_delays(model, 200_000, PERIOD, 10, 0.0, np.random.default_rng(5))
    lost = np.isinf(delays).mean()
    assert lost > 0
    assert abs(lost - model.loss_probability) < 5 * np.sqrt(model.loss_probability / delays.size) + 1e-4
    # without losses and with room in the buffer, large deadlines are always met
    clean = command_delays(mixture(rho=0.05, a_loss=0.0), 100_000, PERIOD, 1000, 0.003,
                           np.random.default_rng(4))
    assert np.all(np.isfinite(clean)) and np.mean(clean > 1.0) == 0.0


# ------------------------------------------------------------------------------ (e) errors
@pytest.mark.parametrize(("kwargs", "field"), [
    ({"a": [0.5, 0.4], "mean_delay_s": [0.001], "loss_service_s": 0.01}, "'a'"),
    ({"a": [0.5, -0.1, 0.6], "mean_delay_s": [1e-3, 2e-3], "loss_service_s": 0.01}, "'a'"),
    ({"a": [[0.5, 0.5]], "mean_delay_s": [1e-3], "loss_service_s": 0.01}, "'a'"),
    ({"a": [1.0], "mean_delay_s": [], "loss_service_s": 0.01}, "'a'"),
    ({"a": [0.5, 0.5], "mean_delay_s": [1e-3, 2e-3], "loss_service_s": 0.01}, "'mean_delay_s'"),
    ({"a": [0.5, 0.5], "mean_delay_s": [0.0], "loss_service_s": 0.01}, "'mean_delay_s'"),
    ({"a": [0.5, 0.5], "mean_delay_s": [np.nan], "loss_service_s": 0.01}, "'mean_delay_s'"),
    ({"a": [0.5, 0.5], "mean_delay_s": [1e-3], "loss_service_s": 0.0}, "'loss_service_s'"),
    ({"a": [0.5, 0.5], "mean_delay_s": [1e-3], "loss_service_s": "x"}, "'loss_service_s'"),
])
def test_mixture_errors_name_the_field(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        ServiceMixture(**kwargs)


def test_zero_loss_branch_may_have_zero_time():
    mix = ServiceMixture([1.0, 0.0], [1e-3], 0.0)
    assert mix.loss_probability == 0.0


def test_call_errors_name_the_field():
    mix = mixture()
    rng = np.random.default_rng(0)
    arr = np.arange(5) * 0.1
    cases = [
        (lambda: ServiceMixture.from_model(SimpleNamespace(a=[1.0, 0.0])), "'mean_delay_s'"),
        (lambda: sample_service(mix, -1, rng), "'n'"),
        (lambda: sample_service(mix, 10, 42), "'rng'"),
        (lambda: queue_delays(arr, np.ones(4), 2), "'service_s'"),
        (lambda: queue_delays(arr[::-1], np.ones(5), 2), "'arrivals_s'"),
        (lambda: queue_delays(arr, -np.ones(5), 2), "'service_s'"),
        (lambda: queue_delays(arr, np.ones(5), 0), "'queue_size'"),
        (lambda: queue_delays(arr, np.ones(5), True), "'queue_size'"),
        (lambda: queue_delays(arr, np.ones(5), 2, engine="cuda"), "'engine'"),
        (lambda: command_delays(mix, 0, PERIOD, 5, 0.0, rng), "'n_commands'"),
        (lambda: command_delays(mix, 10, 0.0, 5, 0.0, rng), "'period_s'"),
        (lambda: command_delays(mix, 10, PERIOD, 5, -1.0, rng), "'transport_delay_s'"),
        (lambda: command_delays(mix, 10, PERIOD, 5, 0.0, rng, shared_queue=True),
         "'n_stations'"),
        (lambda: command_delays(mix, 10, PERIOD, 5, 0.0, rng, shared_queue=True, n_stations=0),
         "'n_stations'"),
        (lambda: command_delays(mix, 10, PERIOD, 5, 0.0, rng, shared_queue="yes"),
         "'shared_queue'"),
        (lambda: command_delays(object(), 10, PERIOD, 5, 0.0, rng), "'model'"),
        (lambda: ciw_command_delays(mix, 10, PERIOD, 0, 0.0, rng), "'queue_size'"),  # no ciw
        (lambda: ciw_queue_delays(arr, np.ones(5), 0), "'queue_size'"),  # needed to fail
    ]
    for call, field in cases:
        with pytest.raises(ConfigError, match=field):
            call()


def test_importing_the_queue_loads_neither_numba_nor_ciw():
    code = ("import sys, foreco.channel.queue; "
            "print(','.join(m for m in ('numba', 'ciw') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == ""
