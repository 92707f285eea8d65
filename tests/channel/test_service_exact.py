"""The AP queue's exact service law (issue 15, item 1): the backoff counters a frame draws.

For a frame delivered after j retransmissions the service is ``T_s + j T_c + sum_{k<=j}
sigma_k c_k`` with ``c_k ~ U{0 .. W_k - 1}`` and sigma_k the model's mean duration of one
backoff decrement (``sigma_by_stage_s`` where the model has it, else ``sigma_avg_s``); a
dropped frame held the MAC for ``R T_c + sum_{k<R} sigma_k c_k``.
Checked here against the model's own quantities, and the numba kernel against its numpy twin.
"""

from __future__ import annotations

import json
from functools import lru_cache
from importlib.util import find_spec

import numpy as np
import pytest

from foreco.channel import ieee80211_model
from foreco.channel.queue import (
    ExactService,
    ServiceMixture,
    _exact_draws,
    _exact_kernel,
    _exact_numpy,
    _numba_exact,
    ciw_command_delays,
    command_delays,
    sample_service,
    service_law,
)
from foreco.errors import ConfigError

HAVE_NUMBA = find_spec("numba") is not None
needs_ciw = pytest.mark.skipif(find_spec("ciw") is None, reason="ciw is not installed")
needs_numba = pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")
Z = 4.5  # two-sided 4.5 sigma: about 7e-6 false alarms per statistic
N = 400_000
PERIOD = 0.02

#: the paper's case (25 stations, p_if 0.3, T_if 10 ms), few stations with the same
#: interferer, and short windows
CASES = {"paper": (25, 0.3, 0.010), "5-stations": (5, 0.3, 0.010), "short": (15, 0.1, 0.001)}


@lru_cache(maxsize=None)
def model(case: str):
    n, p_if, t_if = CASES[case]
    return ieee80211_model("802.11g", n, p_if, t_if_s=t_if)


def sigmas(m) -> np.ndarray:
    """The model's decrement duration of each backoff stage."""
    by_stage = getattr(m, "sigma_by_stage_s", None)
    if by_stage is not None:
        return np.asarray(by_stage, dtype=float)
    return np.full(m.profile.retry_limit, m.sigma_avg_s)


def model_formula(m) -> tuple[np.ndarray, float]:
    """The model's own branch means, computed here from the model's quantities:
    E_j = T_s + j T_c + sum_{k<=j} sigma_k (W_k - 1) / 2 (the model's ``paper_delay_s`` when
    sigma_k = sigma_avg) and, for a dropped frame, every stage's mean backoff plus R T_c (the
    model's own fallback for ``loss_service_s``)."""
    p = m.profile
    r = p.retry_limit
    windows = np.array([p.window(k) for k in range(r)], dtype=float)
    backoff = np.cumsum(sigmas(m) * (windows - 1) / 2)
    delivered = p.success_s + np.arange(r) * p.collision_s + backoff
    if getattr(m, "sigma_by_stage_s", None) is None:
        np.testing.assert_allclose(delivered, m.paper_delay_s, rtol=1e-12)
    return delivered, float(r * p.collision_s + backoff[-1])


def draw(case: str, seed: int = 0, n: int = N):
    m = model(case)
    return m, *sample_service(m, n, np.random.default_rng(seed), service="exact")


# ------------------------------------------------------------------- the law vs the model
def test_law_takes_the_models_quantities():
    m = model("paper")
    law = service_law(m, "exact")
    assert isinstance(law, ExactService) and law is not None
    p = m.profile
    np.testing.assert_array_equal(law.a, m.a / m.a.sum())
    np.testing.assert_array_equal(law.windows, [p.window(k) for k in range(p.retry_limit)])
    assert law.windows.tolist() == [16, 32, 64, 128, 256, 512, 1024]
    assert law.success_s == p.success_s and law.collision_s == p.collision_s
    np.testing.assert_array_equal(law.decrement_s, sigmas(m))
    delivered, loss = model_formula(m)
    np.testing.assert_allclose(law.branch_means_s, np.append(delivered, loss), rtol=1e-12)


@pytest.mark.parametrize("case", list(CASES))
def test_mean_is_the_models_mean_service_time(case):
    m, service, lost = draw(case, seed=1)
    delivered, loss = model_formula(m)
    expected = float(m.a[:-1] @ delivered + m.a[-1] * loss)   # E[S], the model's formula
    se = service.std(ddof=1) / np.sqrt(service.size)
    assert abs(service.mean() - expected) <= Z * se, (service.mean(), expected, se)
    assert service_law(m, "exact").mean_service_s == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("case", list(CASES))
def test_branch_probabilities_are_a_j_and_the_loss_is_the_models(case):
    m = model(case)
    law = service_law(m, "exact")
    branch, _ = _exact_draws(law, N, np.random.default_rng(2))
    counts = np.bincount(branch, minlength=law.a.size)
    assert counts.size == law.a.size
    for j, (k, a_j) in enumerate(zip(counts, m.a)):
        se = np.sqrt(a_j * (1 - a_j) / N)
        assert abs(k / N - a_j) <= Z * se + 1e-12, (j, k / N, a_j)
    # Pearson chi-square over the branches with expected count >= 5
    expected = N * m.a
    ok = expected >= 5
    chi2 = float(np.sum((counts[ok] - expected[ok]) ** 2 / expected[ok]))
    from scipy.stats import chi2 as chi2_dist

    assert chi2_dist.sf(chi2, ok.sum() - 1) > 1e-4
    # the delivered / dropped split of the sampled service times is the model's loss
    _, service, lost = draw(case, seed=3)
    p = m.loss_probability
    assert abs(lost.mean() - p) <= Z * np.sqrt(p * (1 - p) / N)


@pytest.mark.parametrize("case", list(CASES))
def test_no_service_time_a_frame_cannot_have(case):
    m, service, lost = draw(case, seed=4)
    p = m.profile
    law = service_law(m, "exact")
    r, ts, tc, sigma = p.retry_limit, p.success_s, p.collision_s, sigmas(m)
    windows = np.array([p.window(k) for k in range(r)], dtype=float)
    physical_max = float(np.sum((windows - 1) * sigma)) + r * tc + ts
    assert law.max_service_s == pytest.approx(physical_max, rel=1e-12)
    assert service.min() >= ts and service.max() <= physical_max
    # a dropped frame: all R exchanges and at least zero backoff, at most every window
    assert np.all(service[lost] >= r * tc)
    assert np.all(service[lost] <= r * tc + np.sum(sigma * (windows - 1)) * (1 + 1e-12))
    # delivered after j retransmissions: at least T_s + j T_c, at most every window of its
    # stages; reconstruct j from the same draws
    branch, _ = _exact_draws(law, N, np.random.default_rng(4))
    assert np.array_equal(branch == r, lost)
    for j in range(r):
        s = service[branch == j]
        if s.size == 0:
            continue
        assert np.all(s >= ts + j * tc)
        assert np.all(s <= law.branch_max_s[j] * (1 + 1e-12))
        if np.all(sigma == sigma[0]):   # one decrement duration: a whole number of them
            dec = (s - ts - j * tc) / sigma[0]
            np.testing.assert_allclose(dec, np.round(dec), rtol=0, atol=1e-6)


def test_stage_counters_are_uniform():
    """Frames delivered at the first attempt: their counter c_0 = (S - T_s) / sigma is uniform
    on 0 .. W_0 - 1 (the floor of u W is exact for a power-of-two W)."""
    m, service, lost = draw("5-stations", seed=5)
    law = service_law(m, "exact")
    branch, _ = _exact_draws(law, N, np.random.default_rng(5))
    c0 = np.round((service[branch == 0] - law.success_s) / law.decrement_s[0]).astype(int)
    counts = np.bincount(c0, minlength=law.windows[0])
    assert counts.size == law.windows[0]
    expected = c0.size / law.windows[0]
    chi2 = float(np.sum((counts - expected) ** 2 / expected))
    from scipy.stats import chi2 as chi2_dist

    assert chi2_dist.sf(chi2, law.windows[0] - 1) > 1e-4


def test_hexp_gives_service_times_the_exact_law_excludes():
    """Why the hyper-exponential overstates the tail: its exponential branches put mass above
    the longest service any frame can have."""
    m = model("paper")
    exact = service_law(m, "exact")
    hexp, _ = sample_service(m, N, np.random.default_rng(6), service="hexp")
    assert np.mean(hexp > exact.max_service_s) > 1e-3
    s, _ = sample_service(m, N, np.random.default_rng(6), service="exact")
    assert np.all(s <= exact.max_service_s)


# ---------------------------------------------------------------------------- the engines
@needs_numba
def test_numba_and_numpy_are_bit_identical_on_the_same_draws():
    law = service_law(model("paper"), "exact")
    windows = law.windows.astype(float)
    per_stage = ExactService(law.a, law.windows, law.success_s, law.collision_s,
                             law.decrement_s * np.linspace(0.7, 1.9, law.windows.size))
    for seed in range(6):
        if seed == 3:   # a different decrement duration per stage from here on
            law = per_stage
        sigma = np.ascontiguousarray(law.decrement_s)
        rng = np.random.default_rng(seed)
        n = int(rng.integers(0, 5000))
        branch, u = _exact_draws(law, n, rng)
        numba_s, numba_l = np.empty(n), np.empty(n, dtype=np.bool_)
        _numba_exact()(branch, u, windows, law.success_s, law.collision_s, sigma,
                       numba_s, numba_l)
        py_s, py_l = np.empty(n), np.empty(n, dtype=np.bool_)
        _exact_kernel(branch.tolist(), u.tolist(), windows.tolist(), law.success_s,
                      law.collision_s, sigma.tolist(), py_s, py_l)
        np_s, np_l = _exact_numpy(branch, u, windows, law.success_s, law.collision_s, sigma)
        np.testing.assert_array_equal(numba_s, np_s)   # bit for bit
        np.testing.assert_array_equal(numba_l, np_l)
        np.testing.assert_array_equal(py_s, np_s)
        np.testing.assert_array_equal(py_l, np_l)
    # through the public API: the same seed gives the same bytes with either engine
    m = model("short")
    a = sample_service(m, 20_000, np.random.default_rng(9), engine="numba", service="exact")
    b = sample_service(m, 20_000, np.random.default_rng(9), engine="python", service="exact")
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    d1 = command_delays(m, 5000, PERIOD, 10, 0.001, np.random.default_rng(3), engine="numba",
                        service="exact")
    d2 = command_delays(m, 5000, PERIOD, 10, 0.001, np.random.default_rng(3), engine="python",
                        service="exact")
    np.testing.assert_array_equal(d1, d2)


def test_empty_and_edge_draws():
    law = ExactService([0.0, 0.0, 1.0], [4, 8], 1e-4, 1e-4, 1e-5)   # always dropped
    s, lost = sample_service(law, 1000, np.random.default_rng(0), engine="python")
    assert lost.all() and np.all((s >= 2e-4) & (s <= 2e-4 + 10 * 1e-5 + 1e-15))
    s, lost = sample_service(law, 0, np.random.default_rng(0), engine="python")
    assert s.shape == lost.shape == (0,)
    law = ExactService([1.0, 0.0], [1], 1e-4, 2e-4, 0.0)   # no backoff: always T_s
    s, lost = sample_service(law, 100, np.random.default_rng(0))
    assert np.all(s == 1e-4) and not lost.any()


# ------------------------------------------------------------------------ the queue, Ciw
@needs_ciw
@pytest.mark.parametrize("shared", [False, True], ids=["own-queue", "shared-queue"])
@pytest.mark.parametrize("q", [1, 10])
def test_ciw_agrees_with_command_delays_on_the_same_service_times(shared, q):
    """The exact law through both paths with one seed: Ciw runs the queue on the service
    times the fast path draws (Ciw has no distribution for the backoff law), so every drop
    and every delay must agree; retry-limit losses are inf on both sides."""
    m = model("paper")
    kwargs = {"shared_queue": shared, "n_stations": 4, "service": "exact"}
    fast = command_delays(m, 4000, PERIOD, q, 0.002, np.random.default_rng(5), **kwargs)
    ref = ciw_command_delays(m, 4000, PERIOD, q, 0.002, np.random.default_rng(5), **kwargs)
    assert fast.shape == ref.shape == (4000,)
    np.testing.assert_array_equal(np.isinf(fast), np.isinf(ref))
    ok = np.isfinite(fast)
    np.testing.assert_allclose(fast[ok], ref[ok], rtol=0, atol=1e-9)
    assert 0 < np.isinf(fast).mean() < 0.5
    assert np.all(fast[ok] >= 0.002 + m.profile.success_s - 1e-12)
    if q == 1:   # no waiting room: some commands find the MAC busy
        lost_mac = m.loss_probability
        assert np.isinf(fast).mean() > lost_mac


def test_hexp_option_is_the_old_path_bit_for_bit():
    m = model("paper")
    mix = ServiceMixture.from_model(m)
    for shared in (False, True):
        old = command_delays(mix, 3000, PERIOD, 10, 0.0, np.random.default_rng(8),
                             shared_queue=shared, n_stations=3)
        new = command_delays(m, 3000, PERIOD, 10, 0.0, np.random.default_rng(8),
                             shared_queue=shared, n_stations=3, service="hexp")
        np.testing.assert_array_equal(old, new)
    exact = command_delays(m, 3000, PERIOD, 10, 0.0, np.random.default_rng(8), service="exact")
    assert not np.array_equal(exact, command_delays(m, 3000, PERIOD, 10, 0.0,
                                                    np.random.default_rng(8), service="hexp"))


# ------------------------------------------------------------------------------ options
def test_service_option_errors_name_the_field():
    m = model("short")
    mix = ServiceMixture.from_model(m)
    law = service_law(m, "exact")
    rng = np.random.default_rng(0)
    assert service_law(mix) is mix and service_law(law) is law
    assert isinstance(service_law(m, "hexp"), ServiceMixture)
    for call in (lambda: service_law(m, "erlang"),
                 lambda: command_delays(m, 10, PERIOD, 5, 0.0, rng, service="HEXP")):
        with pytest.raises(ConfigError, match="'service'"):
            call()
    with pytest.raises(ConfigError, match="'service' is 'exact'"):
        service_law(mix, "exact")
    with pytest.raises(ConfigError, match="'service' is 'hexp'"):
        service_law(law, "hexp")
    with pytest.raises(ConfigError, match="'model' must have attribute"):
        service_law(object())
    for kwargs, field in [
        ({"a": [0.5, 0.6], "windows": [16]}, "'a'"),
        ({"a": [0.5, 0.5], "windows": [16, 32]}, "'windows'"),
        ({"a": [0.5, 0.5], "windows": [0]}, "'windows'"),
        ({"a": [0.5, 0.5], "windows": [1.5]}, "'windows'"),
        ({"a": [0.5, 0.5], "windows": [16], "success_s": 0.0}, "'success_s'"),
        ({"a": [0.5, 0.5], "windows": [16], "decrement_s": -1.0}, "'decrement_s'"),
        ({"a": [0.5, 0.5], "windows": [16], "decrement_s": [1e-5, 2e-5]}, "'decrement_s'"),
        ({"a": [0.5, 0.5], "windows": [16], "decrement_s": [-1e-5]}, "'decrement_s'"),
    ]:
        args = {"success_s": 1e-4, "collision_s": 1e-4, "decrement_s": 1e-5, **kwargs}
        with pytest.raises(ConfigError, match=field):
            ExactService(**args)


def test_sweep_and_channel_scenario_carry_the_option():
    import dataclasses

    from foreco.experiments.channel_report import ChannelScenario
    from foreco.experiments.sweep import SweepSpec, spec_hash

    # the exact law is the default everywhere; the paper's stays an option with its own hash
    assert SweepSpec().service == "exact" and ChannelScenario().service == "exact"
    from foreco.channel.queue import DEFAULT_SERVICE, service_law
    assert DEFAULT_SERVICE == "exact" and isinstance(service_law(model("short")), ExactService)
    assert spec_hash(SweepSpec()) == "e55d188064d2"      # the documented sweep (docs/results.md)
    assert spec_hash(SweepSpec()) != spec_hash(dataclasses.replace(SweepSpec(), service="hexp"))
    with pytest.raises(ConfigError, match="sweep.service"):
        SweepSpec(service="gamma")
    with pytest.raises(ConfigError, match="'service'"):
        ChannelScenario(service="gamma")


@pytest.mark.parametrize("service", ["exact", "hexp"])
def test_channel_cli_service_flag(tmp_path, capsys, service):
    from foreco.cli import main

    out = tmp_path / service
    assert main(["channel", "--stations", "5", "--p-if", "0.3", "--t-if-ms", "10",
                 "--n-commands", "3000", "--no-figure", "--service", service,
                 "-o", str(out)]) == 0
    assert f"service {service}" in capsys.readouterr().out
    payload = json.loads((out / "channel.json").read_text())
    assert payload["scenario"]["service"] == service
    from foreco.experiments.channel_report import ChannelScenario, analyse_channel

    ref = analyse_channel(ChannelScenario(n_stations=5, p_if=0.3, t_if_s=0.01,
                                          n_commands=3000, service=service))
    assert payload["lost_fraction"] == ref["lost_fraction"]
