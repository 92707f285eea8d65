"""Figures: distinct colours per name, a line style per family, the PNGs written, the live
figure's shaded misses."""

from __future__ import annotations

import types

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from matplotlib.colors import to_hex  # noqa: E402

from foreco.data import Trajectory  # noqa: E402
from foreco.experiments import plots  # noqa: E402
from foreco.experiments.accuracy import AccuracyConfig, run_accuracy  # noqa: E402
from foreco.experiments.controlled import (ControlledConfig, run_controlled,  # noqa: E402
                                           summarise_controlled)
from foreco.experiments.demo import DemoConfig  # noqa: E402
from foreco.forecast import VAR, Hold  # noqa: E402

from ..conftest import smooth_stream  # noqa: E402

PNG = b"\x89PNG\r\n\x1a\n"


def identity_fk(q: np.ndarray) -> np.ndarray:
    return np.asarray(q)[:, :3]


def _distinct(names):
    colours = plots._colours(names)
    assert set(colours) == set(names)
    hexes = [to_hex(colours[n]) for n in names]
    assert len(set(hexes)) == len(hexes), dict(zip(names, hexes))
    return colours


def test_the_demo_policies_get_distinct_colours_and_the_fixed_ones():
    names = list(DemoConfig().policies)
    assert len(names) == 13
    colours = _distinct(names)
    assert to_hex(colours["hold"]) == to_hex("tab:red")
    assert to_hex(colours["var"]) == to_hex("tab:blue")
    assert to_hex(colours["ma"]) == to_hex("tab:orange")
    # with the ideal trajectory in the figure too, still no colour twice
    _distinct(["ideal", *names])


@pytest.mark.parametrize("n", [1, 2, 5, 13, 20, 40])
def test_any_list_of_names_gets_distinct_colours(n):
    _distinct([f"model{k}+x" for k in range(n)])
    _distinct(["hold", "var", "ma", "var+auto", "ideal"] + [f"p{k}" for k in range(n)])
    # the colour of a name does not depend on the names of other figures
    assert plots._colours(["hold", "p1"])["hold"] == plots._colours(["p1", "hold", "p2"])["hold"]


def test_line_style_per_family():
    assert plots._linestyle("var") == plots._linestyle("var+fade+limits")
    assert plots._linestyle("hold") != plots._linestyle("var")
    families = ["hold", "ma", "var", "cv", "kalman", "es", "online_var", "seq2seq"]
    assert len({repr(plots._linestyle(f)) for f in families}) == len(families)
    assert plots._linestyle("unknown_model+x") == plots._linestyle("unknown_model")


@pytest.fixture(scope="module")
def controlled():
    q = Trajectory(smooth_stream(3000, seed=3), 0.02)
    policies = {"hold": Hold().fit(q), "var": VAR(lags=3).fit(smooth_stream(2000, seed=4)),
                "var+fade": VAR(lags=3).fit(smooth_stream(2000, seed=4))}
    config = ControlledConfig(burst_lengths=(5, 10), runs=2, run_duration_s=8.0)
    return q, policies, run_controlled(q, policies, identity_fk, config, show_progress=False)


def test_figures_are_written(tmp_path, controlled):
    q, policies, result = controlled
    summary = summarise_controlled(result.rows)
    out = plots.plot_controlled(summary, tmp_path / "controlled.png", "caption")
    assert out.read_bytes().startswith(PNG)
    plan = max(result.plans, key=lambda p: p.burst_len)
    out = plots.plot_burst_trajectory(q, plan, policies, identity_fk, tmp_path / "burst.png")
    assert out.read_bytes().startswith(PNG)
    train = Trajectory(smooth_stream(2000, seed=1), 0.02)
    accuracy = run_accuracy(train, Trajectory(smooth_stream(1500, seed=2), 0.02), identity_fk,
                            AccuracyConfig(models=("hold", "var", "cv"), lags=(1, 3),
                                           max_horizon=5, n_origins=50), show_progress=False)
    out = plots.plot_accuracy(accuracy, tmp_path / "accuracy.png", "caption")
    assert out.read_bytes().startswith(PNG)
    scores = [{"policy": p, "a, b /hold": r, "c /hold": r * 1.1, "geomean /hold": r,
               "worst /hold": r, "eligible": r <= 1} for p, r in
              (("var", 0.5), ("hold", 1.0), ("var+fade", 0.7), ("ma", 1.2))]
    out = plots.plot_gains(scores, tmp_path / "gains.png", "caption")
    assert out.read_bytes().startswith(PNG)


def test_miss_spans():
    from foreco.runtime.live_report import _union_spans, miss_spans

    status = ["ON_TIME", "FORECAST", "FORECAST", "ON_TIME", "HOLD", "REJOIN", "STOPPED",
              "FORECAST"]
    assert miss_spans(status) == [(1, 3), (4, 5), (6, 8)]
    assert miss_spans([]) == [] and miss_spans(["ON_TIME", "REJOIN"]) == []
    assert _union_spans([(6, 8), (1, 3), (2, 4), (4, 5)]) == [(1, 5), (6, 8)]


def _x_range(patch):
    """The data x range of an axvspan (a Rectangle, or a Polygon in older matplotlib)."""
    xy = np.asarray(patch.get_xy() if not hasattr(patch, "get_width")
                    else [(patch.get_x(), 0), (patch.get_x() + patch.get_width(), 0)])
    return float(xy[:, 0].min()), float(xy[:, 0].max())


def test_live_figure_shades_the_missed_slots(tmp_path):
    from foreco.robot.servo import ServoConfig
    from foreco.runtime.live_report import live_figure, miss_spans

    commands = 0.2 * smooth_stream(60, seed=7)
    servo = ServoConfig(n_joints=6, period_s=0.02, initial_position=tuple(commands[0]))
    on, miss = "ON_TIME", "FORECAST"
    statuses = {("bursts5", "hold"): [on] * 10 + [miss] * 5 + [on] * 20 + [miss] * 5 + [on] * 20,
                ("bursts5", "foreco"): [on] * 10 + [miss] * 5 + [on] * 45,
                ("perfect", "hold"): [on] * 60, ("perfect", "foreco"): [on] * 60}
    runs = []
    for (scenario, variant), status in statuses.items():
        np.savez(tmp_path / f"joint_states-{scenario}-{variant}.npz", q=commands)
        runs.append({"scenario": scenario, "variant": variant, "rmse_robot_mm": 0.0,
                     "missed_spans": [list(s) for s in miss_spans(status)]})
    fig = live_figure(types.SimpleNamespace(period_s=0.02), commands, servo, runs, tmp_path,
                      types.SimpleNamespace(forward_kinematics=identity_fk))
    axes = np.asarray(fig.axes[:6]).reshape(2, 3)
    assert all(len(ax.patches) == 2 for ax in axes[0])     # the two bursts of 5
    assert all(len(ax.patches) == 0 for ax in axes[1])     # perfect: nothing missed
    spans = sorted(_x_range(p) for p in axes[0, 0].patches)
    assert spans == [pytest.approx((0.2, 0.3)), pytest.approx((0.7, 0.8))]
    texts = [t.get_text() for legend in fig.legends for t in legend.get_texts()]
    assert texts.count("missed commands") == 1
