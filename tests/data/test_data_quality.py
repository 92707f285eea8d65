"""Quality check: counts, gaps, duplicates, limits, and lag orders against statsmodels."""

from __future__ import annotations

import numpy as np
import pytest

from foreco.data import QualityReport, Trajectory, check_quality, synthetic_operator
from foreco.data.quality import select_var_order, var_from_factor
from foreco.errors import ConfigError, DataError


def simulated_var(n: int = 800, seed: int = 0) -> np.ndarray:
    """A stable VAR(2) in 3 variables with Gaussian noise."""
    rng = np.random.default_rng(seed)
    a1 = np.array([[0.5, 0.1, 0.0], [0.0, 0.4, 0.2], [0.1, 0.0, 0.3]])
    a2 = np.array([[0.2, 0.0, 0.0], [0.1, -0.2, 0.0], [0.0, 0.1, 0.2]])
    y = np.zeros((n + 50, 3))
    for t in range(2, n + 50):
        y[t] = 0.1 + a1 @ y[t - 1] + a2 @ y[t - 2] + 0.1 * rng.standard_normal(3)
    return y[50:]


@pytest.mark.parametrize("max_lags", [4, 8])
def test_criteria_match_statsmodels_on_a_var_process(max_lags):
    from statsmodels.tsa.api import VAR

    y = simulated_var()
    report = check_quality(Trajectory(y, 0.02), max_lags=max_lags)
    reference = VAR(y).select_order(max_lags)
    # statsmodels also evaluates p = 0; foreco starts at 1
    for name in ("aic", "bic", "hqic"):
        np.testing.assert_allclose(getattr(report, name), reference.ics[name][1:], rtol=1e-6)
    assert report.selected_aic == reference.selected_orders["aic"] == 2
    assert report.selected_bic == reference.selected_orders["bic"]
    assert report.stable and report.spectral_radius_aic < 1.0
    assert report.out_of_limits is None                    # d = 3: no default limits


def test_criteria_match_statsmodels_on_synthetic_operator():
    from statsmodels.tsa.api import VAR

    traj = synthetic_operator("experienced", n_commands=3000, seed=2)
    report = check_quality(traj, max_lags=6)
    moving = [traj.joint_names.index(n) for n in report.var_joints]
    reference = VAR(traj.q[:, moving]).select_order(6)
    np.testing.assert_allclose(report.aic, reference.ics["aic"][1:], rtol=1e-6)
    np.testing.assert_allclose(report.bic, reference.ics["bic"][1:], rtol=1e-6)
    assert report.selected_aic == reference.selected_orders["aic"]
    assert report.selected_bic == reference.selected_orders["bic"]


def test_common_sample_coefficients_match_least_squares():
    y = simulated_var(400, seed=3)
    max_lags, lags = 5, 2
    _, factor, n = select_var_order([y], max_lags)
    coef, intercept = var_from_factor(factor, lags, 3, max_lags)
    rows = np.arange(max_lags, len(y))
    z = np.hstack([np.ones((n, 1)), y[rows - 1], y[rows - 2]])
    params = np.linalg.lstsq(z, y[rows], rcond=None)[0]
    np.testing.assert_allclose(intercept, params[0], atol=1e-10)
    np.testing.assert_allclose(coef[0], params[1:4].T, atol=1e-10)
    np.testing.assert_allclose(coef[1], params[4:7].T, atol=1e-10)


def test_segments_never_share_lags():
    y = simulated_var(600, seed=4)
    a, b = y[:300], y[300:]
    crit_split, _, n_split = select_var_order([a, b], 3)
    crit_whole, _, n_whole = select_var_order([y], 3)
    assert n_split == n_whole - 3
    assert not np.allclose(crit_split["aic"], crit_whole["aic"], rtol=1e-9, atol=0)


def test_counts_duplicates_and_limits():
    q = np.zeros((10, 6))
    q[:, 0] = [0, 0, 0, 1, 2, 2, 3, 3, 3, 3]          # duplicates at rows 2, 3, 6, 8, 9, 10
    q[:, 1] = np.linspace(-0.1, 0.2, 10)
    q[9, 1] = 0.7                                       # above joint 2's 0.628 limit
    q[:, 3] = -3.0                                      # below joint 4's -2.618 limit
    q[2:, 3] = 0.0
    report = check_quality(Trajectory(q, 0.02), max_lags=1)
    assert report.n_commands == 10 and report.period_s == 0.02
    assert report.duration_s == pytest.approx(0.2)
    assert report.n_duplicates == 0                     # joint 2 changes on every row
    assert report.out_of_limits == (0, 1, 0, 2, 0, 0)
    assert report.within_limits is False
    dup = Trajectory(np.repeat(np.arange(5.0), [1, 3, 1, 4, 1])[:, None], 0.1)
    dup_report = check_quality(dup, max_lags=1)
    assert dup_report.n_duplicates == 5
    assert dup_report.duplicate_fraction == pytest.approx(0.5)
    assert dup_report.longest_duplicate_run == 3


def test_gaps_from_log_segments_and_text():
    segments = [
        Trajectory(simulated_var(200, seed=k), 0.15, metadata={"gap_before_s": gap})
        for k, gap in enumerate([0.0, 2.5, 7.0])
    ]
    report = check_quality(segments, max_lags=3)
    assert report.n_segments == 3 and report.n_commands == 600
    assert report.n_gaps == 2 and report.longest_gap_s == 7.0 and report.total_gap_s == 9.5
    text = report.to_text()
    for fragment in ("600 in 3 segment(s)", "period 150 ms", "gaps             2", "longest 7 s",
                     "AIC -> R =", "max |eigenvalue|", "not checked"):
        assert fragment in text
    assert str(report) == text


def test_operator_report_on_niryo_like_data():
    traj = synthetic_operator("inexperienced", n_commands=4000, seed=0)
    report = check_quality(traj, max_lags=5)
    assert isinstance(report, QualityReport)
    assert report.within_limits is True and report.n_gaps == 0
    assert 0.05 < report.duplicate_fraction < 0.8          # pauses repeat the last command
    assert report.lags == (1, 2, 3, 4, 5) and 1 <= report.selected_bic <= 5
    constant = [n for k, n in enumerate(traj.joint_names) if np.ptp(traj.q[:, k]) == 0]
    assert set(report.var_joints) == set(traj.joint_names) - set(constant)


def test_constant_joint_is_left_out_and_noted():
    y = np.hstack([simulated_var(300), np.full((300, 1), 0.5)])
    report = check_quality(Trajectory(y, 0.02), max_lags=2)
    assert report.var_joints == ("joint_1", "joint_2", "joint_3")
    assert any("joint_4" in note for note in report.notes)


def test_rejections():
    y = simulated_var(100)
    with pytest.raises(ConfigError, match="'max_lags'.*0"):
        check_quality(Trajectory(y, 0.02), max_lags=0)
    with pytest.raises(DataError, match="period_s 0.1"):
        check_quality([Trajectory(y, 0.02), Trajectory(y, 0.1)], max_lags=2)
    with pytest.raises(DataError, match="Trajectory"):
        check_quality(y, max_lags=2)
    with pytest.raises(DataError, match="VAR\\(30\\)"):
        check_quality(Trajectory(y, 0.02), max_lags=30)
    short = check_quality(Trajectory(y[:3], 0.02), max_lags=5)
    assert short.selected_aic is None and "not computed" in short.to_text()
