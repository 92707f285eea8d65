"""The ns-3 backend: argument checks (no ns-3 needed) and short real ns-3 runs (skipped
unless the 'ns3' extra is installed; run them with the ns-3 venv, e.g.
``PYTHONPATH=src /tmp/ns3venv/bin/python -m pytest tests/channel/test_ns3_backend.py``)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from foreco.channel.ns3_backend import check_ns3_args, ns3_available, run_ns3, write_trace
from foreco.cli import main
from foreco.errors import ConfigError

NS3, WHY = ns3_available()
needs_ns3 = pytest.mark.skipif(not NS3, reason=f"ns-3 backend unavailable: {WHY}")


@pytest.mark.parametrize("name, value", [
    ("n_stations", 0), ("n_stations", 2.5), ("n_stations", True), ("p_if", -0.1),
    ("p_if", 1.5), ("p_if", math.nan), ("t_if_s", 0.0), ("duration_s", -1.0),
    ("period_s", 0.0), ("queue_size", 0), ("transport_delay_s", -1e-3), ("mode", "fast"),
    ("seed", -1), ("warmup_s", -0.1), ("profile", "802.11n"), ("deadline_s", -1.0),
    ("replications", 0)])
def test_bad_arguments_name_the_field_and_value(name, value):
    with pytest.raises(ConfigError) as err:
        check_ns3_args(**{name: value})
    assert f"'{name}'" in str(err.value) and repr(value) in str(err.value)


def test_bad_arguments_fail_before_ns3_is_imported():
    with pytest.raises(ConfigError, match="'warmup_s'"):
        run_ns3(duration_s=0.4, warmup_s=0.5)
    with pytest.raises(ConfigError, match="'mode'"):
        run_ns3(mode="immediate")


def test_defaults_are_valid():
    args = check_ns3_args()
    assert args["mode"] == "forced" and args["deadline_s"] == 0.02


@pytest.mark.skipif(NS3, reason="checks the message shown when ns-3 is missing")
def test_missing_ns3_says_how_to_install(capsys):
    assert main(["channel", "--backend", "ns3", "--stations", "5", "--duration-s", "1"]) == 2
    assert "pip install 'foreco[ns3]'" in capsys.readouterr().err


@pytest.mark.parametrize("argv, flag", [
    (["--backend", "ns-3"], "--backend"), (["--backend", "ns3", "--ns3-mode", "x"], "--ns3-mode"),
    (["--backend", "ns3", "--duration-s", "0"], "--duration-s"),
    (["--backend", "ns3", "--stations", "0"], "--stations"),
    (["--backend", "ns3", "--load", "2"], "--load"),
    (["--trace-out", "t.csv"], "--trace-out")])
def test_cli_rejects_bad_values_naming_the_flag(argv, flag, capsys, tmp_path):
    assert main(["channel", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("foreco: error: ") and flag in err[0]


# -- real ns-3 ---------------------------------------------------------------------------
# tolerances: with 5 stations and no interferer the model gives p_fail 0.0018; ns-3 (one set
# of phases per replication, 4 x 2 s) must stay below 0.02 (a frame a collision-free phase
# draw never collides; a close pair collides every period, ~1/16 of its attempts).
# p_if 0.3, 10 ms windows: model 0.651 (5 stations); ns-3 within 0.08 (4 x 2 s gives a batch
# standard error of ~0.02; the model and Monte Carlo agree within 0.01 there).


@pytest.fixture(scope="module")
def quiet():
    return run_ns3(n_stations=5, p_if=0.0, duration_s=2.0, seed=3, replications=4)


@needs_ns3
def test_no_interference_no_loss_few_collisions(quiet):
    from foreco.channel.ieee80211 import ieee80211_model

    model = ieee80211_model("802.11g", 5, 0.0, t_if_s=0.01)
    assert quiet.ns3["mpdu_bytes"] == 134 and quiet.ns3["retry_limit"] == 7
    assert quiet.ns3["slot_s"] == pytest.approx(9e-6) and quiet.ns3["cw_min"] == 15
    assert quiet.n_frames == 4 * 5 * 75            # 1.5 s measured per replication, 50 Hz
    assert quiet.loss == 0.0 and quiet.a[-1] == 0.0 and quiet.p_interference == 0.0
    assert quiet.p_fail < 0.02 and abs(quiet.p_fail - model.p_fail) < 0.02
    assert quiet.p_unexplained == 0.0              # every failure overlapped another frame


@needs_ns3
def test_lone_frame_service_time(quiet):
    """Frames delivered at the first attempt: 50 us data (44 us + 6 us signal extension) +
    SIFS + 34 us ACK after the start, the start c slots after the send for a forced counter
    c = 1..15, one DIFS for c = 0 (each about 1/16 of the frames)."""
    first = (quiet.attempts == 1) & np.isfinite(quiet.delay_s)
    d = quiet.delay_s[first] * 1e6 - 94.0         # minus data + SIFS + ACK
    tol = 0.05                                      # propagation: a few ns each way
    assert 9.0 - tol <= d.min() <= 9.0 + tol        # counter 0: one slot of alignment
    k = np.round(d / 9.0)
    clean = (np.abs(d - 9.0 * k) < tol) & (k <= 16)  # no other frame froze the counter
    assert clean.mean() > 0.9
    # counter c >= 1: c slots from the send (the medium was idle for more than DIFS, the
    # countdown starts at once); c = 0: ns-3 waits one DIFS (28 us); never 16 slots (CWmin 15)
    counts = np.bincount(k[clean].astype(int), minlength=17)
    difs = np.abs(d - 28.0) < tol
    assert counts[0] == 0 and counts[1:16].min() > 0 and counts[16] == 0
    share = (clean.sum() + difs.sum()) / 16
    assert counts[1:16].max() < 2 * share and 0.5 * share < difs.sum() < 2 * share


@needs_ns3
def test_same_seed_same_numbers(quiet):
    again = run_ns3(n_stations=5, p_if=0.0, duration_s=2.0, seed=3, replications=4)
    np.testing.assert_array_equal(again.delay_s, quiet.delay_s)
    other = run_ns3(n_stations=5, p_if=0.0, duration_s=2.0, seed=4, replications=4)
    assert not np.array_equal(other.send_s, quiet.send_s)


@needs_ns3
def test_interference_matches_the_model():
    from foreco.channel.ieee80211 import ieee80211_model

    model = ieee80211_model("802.11g", 5, 0.3, t_if_s=0.01)
    r = run_ns3(n_stations=5, p_if=0.3, t_if_s=0.01, duration_s=2.0, seed=1, replications=4)
    assert abs(r.p_fail - model.p_fail) < 0.08, (r.p_fail, model.p_fail)
    assert 0 < r.loss < 0.3 and r.a[-1] > 0            # long windows: some frames dropped
    assert r.attempts.max() == 7                        # the retry limit is 7 attempts
    assert r.p_interference > 0.4 and r.p_unexplained < 0.01
    assert abs(sum(r.a) - 1) < 1e-12


@needs_ns3
def test_trace_round_trips(quiet, tmp_path):
    from foreco.channel.trace import load_delay_trace

    path = write_trace(quiet, tmp_path / "ns3.csv", station=0)
    trace = load_delay_trace(path)
    mine = quiet.station == 0
    np.testing.assert_allclose(np.sort(trace.delays_s), np.sort(quiet.delay_s[mine]), atol=1e-12)
    assert trace.period_s == pytest.approx(0.02, rel=1e-6)
    meta = json.loads((tmp_path / "ns3.csv.json").read_text())
    assert meta["scenario"]["seed"] == 3 and meta["ns3_version"]


@needs_ns3
def test_cli_ns3_backend(tmp_path, capsys):
    out = tmp_path / "t.csv"
    assert main(["channel", "--backend", "ns3", "--stations", "5", "--p-if", "0",
                 "--duration-s", "1.5", "--trace-out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "per-attempt failure" in text and "lost" in text and "a_j" in text
    assert out.exists() and (tmp_path / "t.csv.json").exists()
