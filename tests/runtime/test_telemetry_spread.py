"""The forecast spread in the agent's telemetry (tick log, telemetry line, summary) and as a
band in the live figure; logs and summaries written before the spread existed still load."""

from __future__ import annotations

import json
import socket
import types

import numpy as np
import pytest

from foreco.forecast import VAR
from foreco.runtime.link import LinkConfig
from foreco.runtime.telemetry import read_tick_log
from tests.conftest import smooth_stream
from tests.runtime.live_helpers import Pipeline, commands, status_total

N = 150


@pytest.fixture(scope="module")
def var_file(tmp_path_factory):
    """VAR(5) on a smooth stream with a little noise (a residual spread to propagate)."""
    rng = np.random.default_rng(4)
    y = smooth_stream(3000) + 1e-3 * rng.standard_normal((3000, 6))
    path = tmp_path_factory.mktemp("spread") / "var5.npz"
    VAR(lags=5).fit(y).save(path)
    return path


def _runs(flags):
    """The contiguous runs of True in ``flags`` as index arrays."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], flags.astype(np.int8), [0]])))
    return [np.arange(a, b) for a, b in zip(edges[::2], edges[1::2])]


def test_agent_telemetry_has_a_spread_that_grows_with_the_burst(tmp_path, var_file):
    telemetry = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    telemetry.bind(("127.0.0.1", 0))
    telemetry.settimeout(0.01)
    host, port = telemetry.getsockname()
    link = LinkConfig(mode="bursts", n_commands=N, burst_len=8, n_bursts=2, min_gap=30,
                      margin=25, seed=5)
    pipe = Pipeline(commands(N), link, model_file=str(var_file), period_s=0.02, deadline_s=0.1,
                    log_file=str(tmp_path / "ticks.csv"), telemetry=f"{host}:{port}",
                    telemetry_interval_s=0.02)
    lines = []

    def listen():  # the telemetry lines, while the run lasts
        import time

        end = time.monotonic() + 6
        while time.monotonic() < end and (pipe.agent.ticks < N or len(lines) < 3):
            try:
                lines.append(json.loads(telemetry.recv(65536)))
            except (socket.timeout, BlockingIOError):
                pass

    try:
        summary = pipe.run(during=listen)
    finally:
        telemetry.close()
    assert summary["ticks"] == status_total(summary)
    log = read_tick_log(tmp_path / "ticks.csv")
    status, top, per_joint = log["status"], log["spread_max_rad"], log["spread_rad"]
    assert per_joint.shape == (len(status), 6)
    forecast = status == "FORECAST"
    # a spread on every forecast slot (VAR: its residual covariance), none on the others
    assert np.all(np.isfinite(top[forecast])) and np.all(np.isfinite(per_joint[forecast]))
    assert np.all(np.isnan(top[~forecast])) and np.all(np.isnan(per_joint[~forecast]))
    np.testing.assert_allclose(top[forecast], per_joint[forecast].max(axis=1))
    assert np.all(top[forecast] > 0)
    # the lost bursts: forecasts whose spread grows with the depth into the burst
    lost = np.isinf(pipe.link.delays_s)
    bursts = _runs(lost)
    assert len(bursts) == 2 and all(len(b) == 8 for b in bursts)
    for burst in bursts:
        assert np.all(status[burst] == "FORECAST")
        depth = top[burst]
        assert np.all(np.diff(depth) > 0), depth
        assert np.all(np.diff(per_joint[burst], axis=0) >= 0)
        assert depth[-1] > 2 * depth[0]
    # the same depth gives the same spread (a VAR's does not depend on the history)
    np.testing.assert_allclose(top[bursts[0]], top[bursts[1]], rtol=1e-12)
    # the summary: the run's largest, and the forecast slots with their spread
    record = summary["forecast_spread"]
    assert record["total"] == record["kept"] == int(forecast.sum())
    assert record["slot"] == np.flatnonzero(forecast).tolist()
    np.testing.assert_allclose(record["spread_rad"], per_joint[forecast])
    np.testing.assert_allclose(record["spread_max_rad"], top[forecast])
    assert summary["spread_max_rad"] == pytest.approx(float(np.nanmax(top)))
    # the telemetry lines: the field always there, null or the latest forecast slot's spread
    assert lines and all("spread_max_rad" in line and "spread_slot" in line for line in lines)
    for line in lines:
        if line["spread_max_rad"] is None:
            assert line["spread_slot"] is None
        else:
            assert status[line["spread_slot"]] == "FORECAST"
            assert line["spread_max_rad"] == pytest.approx(top[line["spread_slot"]])
    assert any(line["spread_max_rad"] is not None for line in lines)


def test_a_tick_log_without_the_spread_still_loads(tmp_path):
    old = tmp_path / "old.csv"
    old.write_text("slot,seq,status,received,lateness_us,q0,q1\n"
                   "0,7,ON_TIME,1,12.5,0.1,0.2\n"
                   "1,8,FORECAST,0,30.0,0.15,0.25\n"
                   "2,9,ON_TIME,1,11.0,0.2,")  # torn by a SIGKILL
    log = read_tick_log(old)
    assert log["slot"].tolist() == [0, 1] and log["status"].tolist() == ["ON_TIME", "FORECAST"]
    np.testing.assert_array_equal(log["q"], [[0.1, 0.2], [0.15, 0.25]])
    assert log["spread_max_rad"].shape == (2,) and np.all(np.isnan(log["spread_max_rad"]))
    assert log["spread_rad"].shape == (2, 2) and np.all(np.isnan(log["spread_rad"]))


def test_a_new_tick_log_round_trips_and_drops_a_torn_row(tmp_path):
    from foreco.runtime.telemetry import TickLog

    path = tmp_path / "ticks.csv"
    log = TickLog(path, 2)
    log.write(0, 0, "ON_TIME", True, 1000, np.array([0.1, 0.2]))
    log.write(1, 1, "FORECAST", False, 2000, np.array([0.3, 0.4]), np.array([1e-3, 4e-3]))
    log.close()
    with open(path, "a", encoding="ascii") as handle:
        handle.write("2,2,ON_TIME,1,3.0,0.5,0.6,,,")  # complete fields, no newline: torn
    back = read_tick_log(path)
    assert back["slot"].tolist() == [0, 1]
    np.testing.assert_array_equal(back["q"], [[0.1, 0.2], [0.3, 0.4]])
    assert np.isnan(back["spread_max_rad"][0]) and back["spread_max_rad"][1] == 4e-3
    assert np.all(np.isnan(back["spread_rad"][0]))
    np.testing.assert_array_equal(back["spread_rad"][1], [1e-3, 4e-3])


# ----------------------------------------------------------------------------------- figure
def _fk(q):
    return np.asarray(q)[:, :3]


def _figure(tmp_path, agents):
    from foreco.robot.servo import ServoConfig
    from foreco.runtime.live_report import live_figure, miss_spans

    q = 0.2 * smooth_stream(60, seed=7)
    servo = ServoConfig(n_joints=6, period_s=0.02, initial_position=tuple(q[0]))
    status = ["ON_TIME"] * 10 + ["FORECAST"] * 6 + ["ON_TIME"] * 20 + ["FORECAST"] + \
        ["ON_TIME"] * 23
    runs = []
    for variant, agent in agents.items():
        np.savez(tmp_path / f"joint_states-bursts-{variant}.npz", q=q, executed=q)
        run = {"scenario": "bursts", "variant": variant, "rmse_robot_mm": 0.0,
               "missed_spans": [list(s) for s in miss_spans(status)]}
        if agent is not None:
            run["agent"] = agent
        runs.append(run)
    return q, live_figure(types.SimpleNamespace(period_s=0.02), q, servo, runs, tmp_path,
                          types.SimpleNamespace(forward_kinematics=_fk))


def _bands(fig):
    from matplotlib.collections import PolyCollection

    from foreco.runtime.live_report import SPREAD_LABEL

    return [[c for c in ax.collections if isinstance(c, PolyCollection)
             and c.get_label() == SPREAD_LABEL] for ax in fig.axes]


def test_live_figure_draws_the_spread_band(tmp_path):
    import matplotlib.pyplot as plt

    slots = list(range(10, 16)) + [36]
    per_joint = [[0.001 * (k + 1) * (j + 1) for j in range(6)] for k in range(6)] + [[0.002] * 6]
    agent = {"forecast_spread": {"slot": slots, "spread_rad": per_joint,
                                 "spread_max_rad": [max(v) for v in per_joint],
                                 "total": 7, "kept": 7}}
    q, fig = _figure(tmp_path, {"hold": {"events": []}, "foreco": agent})
    bands = _bands(fig)
    assert [len(b) for b in bands[:3]] == [1, 1, 1]   # one band per axes, FoReCo's only
    assert "forecast spread (1 sd)" in axes_labels(fig.axes[2])
    band = bands[0][0]
    paths = band.get_paths()
    assert len(paths) == 2                           # the burst of 6 and the single slot
    xs = sorted((float(p.vertices[:, 0].min()), float(p.vertices[:, 0].max())) for p in paths)
    assert xs == [pytest.approx((0.2, 0.32)), pytest.approx((0.72, 0.74))]
    # +- the spread around the executed command (identity kinematics: joint 0 -> x, in mm)
    ys = paths[0].vertices[:, 1]
    assert ys.max() == pytest.approx(max(q[k, 0] * 1e3 + (k - 9) for k in range(10, 16)),
                                     rel=1e-6)
    plt.close(fig)


def axes_labels(ax):
    return ax.get_legend_handles_labels()[1]


def test_live_figure_band_from_the_max_only_and_without_a_spread(tmp_path):
    import matplotlib.pyplot as plt

    # only the largest joint recorded: the band uses it for every joint
    agent = {"forecast_spread": {"slot": [10, 11], "spread_max_rad": [0.01, 0.02]}}
    _, fig = _figure(tmp_path, {"foreco": agent})
    assert [len(b) for b in _bands(fig)[:3]] == [1, 1, 1]
    plt.close(fig)
    # no spread recorded (an older summary, no agent, an empty record): no band, no failure
    empty = {"forecast_spread": {"slot": [], "spread_rad": [], "spread_max_rad": [],
                                 "total": 0, "kept": 0}}
    _, fig = _figure(tmp_path, {"hold": None, "foreco": {"events": []}, "third": empty})
    assert all(not b for b in _bands(fig))
    assert "forecast spread (1 sd)" not in axes_labels(fig.axes[2])
    plt.close(fig)


def test_spread_per_slot_reads_old_and_new_summaries():
    from foreco.runtime.live_report import spread_per_slot

    assert spread_per_slot({"ticks": 5}, 5, 2) is None
    assert spread_per_slot(None, 5, 2) is None
    out = spread_per_slot({"forecast_spread": {"slot": [1, 9], "spread_rad": [[0.1, 0.2],
                                                                              [0.3, 0.4]]}}, 5, 2)
    assert np.all(np.isnan(out[[0, 2, 3, 4]])) and out[1].tolist() == [0.1, 0.2]
