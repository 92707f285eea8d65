"""IEEE 802.11 analytical model: distributions, limits, monotonicity, saturation, errors."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from foreco.channel.ieee80211 import (
    CapacityError,
    Ieee80211Solution,
    ieee80211_model,
    saturated_collision_probability,
)
from foreco.channel.profiles import IEEE80211G, PROFILES
from foreco.errors import ConfigError, ForecoError

R = IEEE80211G.retry_limit


def check_distribution(sol: Ieee80211Solution) -> None:
    assert sol.a.shape == (R + 1,)
    assert sol.mean_delay_s.shape == (R,)
    assert sol.p_fail_by_attempt.shape == (R,)
    assert np.all(sol.a >= 0.0)
    assert sol.a.sum() == pytest.approx(1.0, abs=1e-12)
    assert sol.loss_probability == sol.a[-1]
    for name in ("tau", "tau_active", "tau_inactive", "p_collision", "p_interference",
                 "p_fail", "backlog_probability"):
        value = getattr(sol, name)
        assert 0.0 <= value <= 1.0 and math.isfinite(value), name
    assert np.all((sol.p_fail_by_attempt >= 0) & (sol.p_fail_by_attempt <= 1))
    # one identity ties the per-attempt failure to a: successes / attempts
    assert 1.0 - sol.p_fail == pytest.approx((1.0 - sol.loss_probability) / sol.mean_attempts,
                                             abs=1e-12)
    assert sol.p_fail >= max(sol.p_interference, 0.0) - 1e-12


@pytest.mark.parametrize("kwargs", [
    dict(n_stations=5),
    dict(n_stations=25, p_if=0.3, t_if_slots=1111),
    dict(profile="802.11n", n_stations=15, p_if=0.05, t_if_slots=11),
])
def test_a_is_a_distribution_and_delays_grow(kwargs):
    sol = ieee80211_model(**kwargs)
    check_distribution(sol)
    assert sol.mean_delay_s[0] >= sol.profile.success_s
    assert np.all(np.diff(sol.mean_delay_s) > 0)
    assert sol.loss_service_s > sol.mean_delay_s[-2]
    assert sol.mean_service_s == pytest.approx(
        float(np.dot(sol.a[:-1], sol.mean_delay_s) + sol.a[-1] * sol.loss_service_s))
    assert 0 < sol.utilisation < 1 and not sol.saturated


def test_no_interferer_means_no_interference_and_the_paper_formula():
    sol = ieee80211_model(n_stations=15, p_if=0.0, t_if_slots=1111)
    assert sol.p_interference == 0.0
    assert sol.p_fail == pytest.approx(sol.p_collision, abs=1e-15)
    assert sol.tau_active == sol.tau_inactive == pytest.approx(sol.tau, rel=1e-9)
    # geometric retransmissions with the collision probability
    p = sol.p_collision
    expected = np.append(p ** np.arange(R) * (1 - p), p ** R)
    np.testing.assert_allclose(sol.a, expected, rtol=1e-10, atol=1e-300)
    # E_j: the paper's formula plus the head-of-line wait (< one slot or one busy period)
    # plus, after collisions, the partners' retransmissions (< one exchange per collision)
    extra = sol.mean_delay_s - sol.paper_delay_s
    assert np.all(extra >= 0)
    assert np.all(extra <= sol.profile.success_s * (1 + np.arange(R)))
    # (the wait: half an idle slot or half a busy period, which is ~ 14 slots; 9.3 us here)
    assert extra[0] < 0.1 * sol.profile.success_s


def test_one_station_never_collides():
    sol = ieee80211_model(n_stations=1)
    assert sol.p_collision == 0.0 and sol.p_fail == 0.0
    np.testing.assert_array_equal(sol.a, np.eye(R + 1)[0])
    assert ieee80211_model(n_stations=1, p_if=0.4, t_if_slots=111).p_collision == 0.0


@pytest.mark.parametrize("n", [1, 4])
def test_an_interferer_always_on_fails_every_attempt(n):
    # 4 stations that always fail hold the medium half the time: above MAX_UTILISATION
    sol = ieee80211_model(n_stations=n, p_if=1.0, t_if_slots=11, allow_overload=True)
    check_distribution(sol)
    assert sol.loss_probability == 1.0
    assert sol.p_fail == 1.0 and sol.p_interference == 1.0
    np.testing.assert_array_equal(sol.p_fail_by_attempt, np.ones(R))
    assert sol.mean_attempts == R


@pytest.mark.parametrize("p_if, slots", [(0.2, 1), (0.5, 1), (0.3, 50_000)])
def test_first_attempt_interference_is_exact_for_one_station(p_if, slots):
    # data of length x windows at a uniform phase touches floor(x) + 1 or + 2 windows
    x = IEEE80211G.data_s / (slots * IEEE80211G.slot_s)
    m, f = math.floor(x), x - math.floor(x)
    clean = (1 - f) * (1 - p_if) ** (m + 1) + f * (1 - p_if) ** (m + 2)
    sol = ieee80211_model(n_stations=1, p_if=p_if, t_if_slots=slots)
    assert sol.p_fail_by_attempt[0] == pytest.approx(1 - clean, abs=1e-12)


def test_short_windows_fail_independently_long_ones_in_bursts():
    short = ieee80211_model(n_stations=5, p_if=0.3, t_if_slots=1)
    long = ieee80211_model(n_stations=5, p_if=0.3, t_if_slots=1111)
    # 1 slot: every attempt meets fresh windows, the failure probability is the same each time
    assert np.ptp(short.p_fail_by_attempt) < 0.005
    # 10 ms: a frame that failed is most likely still inside the same active window
    assert long.p_fail_by_attempt[0] == pytest.approx(0.3, abs=0.02)
    assert long.p_fail_by_attempt[1] > 0.9
    # so losses are far more likely than independent attempts (each failing like the first)
    # would make them
    assert long.loss_probability > 100 * long.p_fail_by_attempt[0] ** R
    assert short.loss_probability == pytest.approx(short.p_fail_by_attempt[0] ** R, rel=0.05)


def test_a_window_much_longer_than_a_frame_loses_it_with_probability_p_if():
    sol = ieee80211_model(n_stations=1, p_if=0.3, t_if_slots=10**6)   # 9 s windows
    assert sol.loss_probability == pytest.approx(0.3, abs=0.002)
    assert sol.a[0] == pytest.approx(0.7, abs=0.002)


def test_failure_grows_with_stations_and_with_interference():
    by_n = [ieee80211_model(n_stations=n, p_if=0.2, t_if_slots=11).p_fail for n in (5, 15, 25)]
    assert by_n[0] < by_n[1] < by_n[2]
    by_p = [ieee80211_model(n_stations=15, p_if=p, t_if_slots=111).p_fail
            for p in (0.0, 0.05, 0.2, 0.5)]
    assert all(x < y for x, y in zip(by_p, by_p[1:]))
    collisions = [ieee80211_model(n_stations=n).p_collision for n in (2, 5, 15, 25, 40)]
    assert all(x < y for x, y in zip(collisions, collisions[1:]))


@pytest.mark.parametrize("n", [5, 15, 25])
def test_unsaturated_collisions_are_far_below_the_saturated_model(n):
    unsat = ieee80211_model(n_stations=n).p_collision
    sat = saturated_collision_probability("802.11g", n)
    assert 0.2 < sat < 0.6
    assert unsat < 0.05 * sat
    if n == 25:
        assert 0.005 < unsat < 0.03 and sat > 0.5


@pytest.mark.parametrize("n", [2, 10, 25])
def test_under_overload_the_model_is_bianchis_saturated_chain(n):
    sol = ieee80211_model(n_stations=n, load=1e4, allow_overload=True)
    assert sol.saturated and sol.utilisation > 1
    assert sol.backlog_probability == pytest.approx(1.0, abs=1e-9)
    assert sol.p_collision == pytest.approx(saturated_collision_probability("g", n), rel=1e-8)


def test_overload_raises_with_the_numbers():
    with pytest.raises(CapacityError, match=r"exceeds capacity.*utilisation of") as exc:
        ieee80211_model(n_stations=200)
    assert isinstance(exc.value, ConfigError) and isinstance(exc.value, ForecoError)
    assert "200" in str(exc.value)


def test_saturated_collision_probability_of_one_station_is_zero():
    assert saturated_collision_probability("802.11n", 1) == 0.0
    assert saturated_collision_probability("g", 2) < saturated_collision_probability("g", 3)


def test_window_in_seconds_is_the_same_model():
    a = ieee80211_model(n_stations=25, p_if=0.3, t_if_s=0.01)
    b = ieee80211_model(n_stations=25, p_if=0.3, t_if_slots=1111)
    assert a.t_if_slots == 1111 and a.t_if_s == pytest.approx(9.999e-3)
    np.testing.assert_array_equal(a.a, b.a)


def test_deterministic_frozen_and_read_only():
    a = ieee80211_model(n_stations=15, p_if=0.2, t_if_slots=111)
    b = ieee80211_model(n_stations=15, p_if=0.2, t_if_slots=111)
    for field in dataclasses.fields(Ieee80211Solution):
        x, y = getattr(a, field.name), getattr(b, field.name)
        if isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y)
        else:
            assert x == y, field.name
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.p_fail = 0.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        a.a[0] = 0.5


def test_summary_is_a_readable_table():
    sol = ieee80211_model(n_stations=25, p_if=0.3, t_if_slots=1111)
    text = sol.summary()
    assert text == sol.to_text() == str(sol)
    for word in ("tau", "p_collision", "p_interference", "p_fail", "loss", "E_j (ms)"):
        assert word in text
    rows = [line.split() for line in text.splitlines() if line.strip()[:1].isdigit()]
    assert [int(r[0]) for r in rows] == list(range(R))
    np.testing.assert_allclose([float(r[1]) for r in rows], sol.a[:-1], atol=1e-6)
    np.testing.assert_allclose([float(r[2]) for r in rows], sol.mean_delay_s * 1e3, atol=1e-4)


def test_profiles_by_name_and_object():
    by_name = ieee80211_model("n", n_stations=3)
    by_obj = ieee80211_model(PROFILES["802.11n"], n_stations=3)
    assert by_name.profile == by_obj.profile
    slow = ieee80211_model(IEEE80211G.replace(data_rate_bps=6e6), n_stations=3)
    assert slow.mean_delay_s[0] > ieee80211_model("g", n_stations=3).mean_delay_s[0]


@pytest.mark.parametrize("kwargs, field", [
    (dict(n_stations=0), "n_stations"),
    (dict(n_stations=2.5), "n_stations"),
    (dict(n_stations=True), "n_stations"),
    (dict(p_if=-0.1), "p_if"),
    (dict(p_if=1.5), "p_if"),
    (dict(p_if=float("nan")), "p_if"),
    (dict(p_if="0.1"), "p_if"),
    (dict(t_if_slots=0), "t_if_slots"),
    (dict(t_if_slots=1.5), "t_if_slots"),
    (dict(t_if_s=-1e-3), "t_if_s"),
    (dict(t_if_slots=5, t_if_s=1e-3), "t_if_s"),
    (dict(load=0), "load"),
    (dict(load=-1.0), "load"),
    (dict(load=float("inf")), "load"),
    (dict(period_s=0.0), "period_s"),
    (dict(tol=0.0), "tol"),
    (dict(max_iter=0), "max_iter"),
    (dict(allow_overload="yes"), "allow_overload"),
])
def test_bad_parameters_name_the_field(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        ieee80211_model(**kwargs)


def test_unknown_profile_lists_the_valid_ones():
    with pytest.raises(ConfigError, match=r"802\.11x.*802\.11g.*802\.11n"):
        ieee80211_model("802.11x")
    with pytest.raises(ConfigError, match="n_stations"):
        saturated_collision_probability("g", 0)


@settings(max_examples=12, deadline=None)
@given(n=st.integers(1, 30), p_if=st.floats(0.0, 1.0), slots=st.integers(1, 3000),
       load=st.floats(0.05, 1.5), profile=st.sampled_from(["802.11g", "802.11n"]))
def test_any_valid_parameters_give_finite_probabilities(n, p_if, slots, load, profile):
    try:
        sol = ieee80211_model(profile, n, p_if, slots, load)
    except CapacityError:
        return
    check_distribution(sol)
    assert np.all(np.isfinite(sol.mean_delay_s)) and np.all(np.diff(sol.mean_delay_s) > 0)
    assert sol.mean_delay_s[0] >= sol.profile.success_s
    assert 0 < sol.sigma_avg_s and math.isfinite(sol.loss_service_s)
    assert sol.residual <= 1e-9


def test_non_convergence_is_a_clear_error():
    from foreco.channel import ConvergenceError, ieee80211_model

    with pytest.raises(ConvergenceError, match="converge"):
        ieee80211_model("802.11g", 25, 0.3, 1111, max_iter=1)


def test_burst_ramp_lowers_the_late_stage_failures_towards_the_monte_carlo():
    # 25 stations, p_if 0.3, 10 ms: the others' retries pile up during an active burst, so a
    # frame's late backoffs last longer and escape the burst more often. Monte Carlo (40 x 1 s,
    # seed 11): loss 0.0241 +- 0.0021, P(fail | attempt 6) 0.332; mean field 0.0392 / 0.423
    from foreco.channel.ieee80211 import _Problem, _solve
    from foreco.channel.ieee80211_chain import _burst_ramp, _grid

    old = ieee80211_model(n_stations=25, p_if=0.3, t_if_slots=1111, burst_ramp=False)
    new = ieee80211_model(n_stations=25, p_if=0.3, t_if_slots=1111, burst_ramp=True)
    assert new.loss_probability < 0.9 * old.loss_probability
    assert new.p_fail_by_attempt[-1] < old.p_fail_by_attempt[-1] - 0.01
    assert new.p_fail_by_attempt[0] == pytest.approx(old.p_fail_by_attempt[0], abs=1e-3)
    # the multipliers rise with the stage and are 1 without an interferer burst
    prof = IEEE80211G
    pb = _Problem(prof, 25, 0.3, 1111, 50.0, _grid(prof, 1111))
    taus = _solve(pb, 1e-12, 200)[0]
    _, ch, envs = pb.update(taus)
    rho = _burst_ramp(prof, 0.3, 1111 * prof.slot_s, envs[0], ch.att_env[0])
    assert np.all(np.diff(rho) > 0) and rho[0] == pytest.approx(1.0, abs=0.02)
    assert np.all(_burst_ramp(prof, 1.0, 0.01, envs[0], ch.att_env[0]) == 1.0)


def test_refuses_above_the_measured_utilisation_threshold():
    from foreco.channel.ieee80211 import MAX_UTILISATION

    sol = ieee80211_model(n_stations=15, p_if=0.9, t_if_slots=111, allow_overload=True)
    assert MAX_UTILISATION < sol.utilisation < 1.0        # 0.63: ns-3's p99 is twice the model's
    with pytest.raises(CapacityError, match=r"utilisation 0\.\d+ is above 0\.5\b.*allow_overload"):
        ieee80211_model(n_stations=15, p_if=0.9, t_if_slots=111)
    assert ieee80211_model(n_stations=5, p_if=0.9, t_if_slots=111).utilisation < 0.5


def test_the_decrement_walk_is_the_time_rule_when_both_states_decrement_alike():
    # equal decrement durations: the walk through fresh windows must give what folding the
    # backoff modulo the window gives (same masses, same time moments, p_if of them active)
    from foreco.channel.ieee80211_chain import _advance, _advance_walk, _env, _gap, _grid
    from foreco.channel.profiles import get_profile

    prof = get_profile("802.11g")
    rng = np.random.default_rng(0)
    for t_if, window in ((1111, 1024), (111, 256), (11, 1024)):
        grid = _grid(prof, t_if)
        mu = rng.random(grid.bins) / grid.bins
        nu = mu * rng.random(grid.bins) * 1e-3
        gap = _gap(prof, grid, window, _env(0.003, 25, prof))
        same, fresh, same_t, fresh_t = _advance(mu, nu, gap)
        w_same, w_same_t, w_fresh, w_fresh_t = _advance_walk(mu, nu, gap, grid.dt, prof.data_s,
                                                             0.3, (1.0, 1.0))
        assert np.allclose(w_same, same, rtol=0, atol=1e-15)
        assert np.allclose(w_same_t, same_t, rtol=0, atol=1e-18)
        assert np.allclose(w_fresh[0] + w_fresh[1], fresh, rtol=1e-3, atol=1e-12)
        assert w_fresh[0].sum() / fresh.sum() == pytest.approx(0.3, rel=1e-9)
        assert (w_fresh_t[0] + w_fresh_t[1]).sum() == pytest.approx(fresh_t.sum(), rel=5e-3)


def test_a_long_backoff_ends_in_an_active_window_by_the_decrement_weighted_share():
    # active windows decrement twice as slowly: a backoff spanning many windows ends in an
    # active one with p / 2 / (p / 2 + (1 - p)), not with p
    from foreco.channel.ieee80211_chain import _advance_walk, _env, _gap, _grid
    from foreco.channel.profiles import get_profile

    prof = get_profile("802.11g")
    grid = _grid(prof, 11)                      # 0.1 ms windows, a 1024-window backoff spans ~100
    mu = np.zeros(grid.bins)
    mu[0] = 1.0
    gap = _gap(prof, grid, 1024, _env(0.003, 25, prof))
    p = 0.3
    # start window inactive; active windows hold half as many decrements
    _, _, fresh, _ = _advance_walk(mu, mu * 0, gap, grid.dt, prof.data_s, p, (2.0, 1.0))
    share = fresh[0].sum() / (fresh[0].sum() + fresh[1].sum())
    assert share == pytest.approx(p / 2 / (p / 2 + 1 - p), rel=0.02)


def test_the_crossing_rule_is_an_option_and_named_in_errors():
    new = ieee80211_model(n_stations=25, p_if=0.3, t_if_slots=1111)
    old = ieee80211_model(n_stations=25, p_if=0.3, t_if_slots=1111, crossing="time",
                          burst_ramp=False)
    # the walk and the ramp lower the loss at many stations (measured Monte Carlo: 0.0247)
    assert new.loss_probability < 0.8 * old.loss_probability
    with pytest.raises(ConfigError, match="'crossing'"):
        ieee80211_model(n_stations=5, p_if=0.3, t_if_slots=111, crossing="slots")
