"""DCF Monte Carlo: determinism, exact cases, mechanisms, a slot-stepping reference, errors."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from foreco.channel import get_profile
from foreco.channel import montecarlo as mc
from foreco.channel.montecarlo import (ATTEMPT_COLLISION, ATTEMPT_INTERFERENCE, ATTEMPT_SUCCESS,
                                       binomial_se, simulate_dcf)
from foreco.errors import ConfigError

G = get_profile("802.11g")
ARRAYS = ("replication", "station", "arrival_s", "hol_s", "completion_s", "attempts", "outcome",
          "attempt_outcome", "service_s", "queue_delay_s", "backoff_s", "backoff_slots")


def rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)


def same(s1, s2) -> None:
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(s1, name), getattr(s2, name), err_msg=name)
    for name in ("n_slots", "tau_per_slot", "tau_backlogged", "sigma_avg_s", "n_censored"):
        assert getattr(s1, name) == getattr(s2, name) or (
            math.isnan(getattr(s1, name)) and math.isnan(getattr(s2, name))), name


# -- determinism and engines ----------------------------------------------------------------
def test_same_seed_same_bytes_other_seed_differs():
    kw = dict(n_stations=6, p_if=0.2, t_if_slots=7, load=2.0, duration_s=1.0, replications=2)
    s1, s2 = simulate_dcf(rng=rng(3), **kw), simulate_dcf(rng=rng(3), **kw)
    same(s1, s2)
    assert s1.n_frames > 0 and s1.engine in ("numba", "python")
    s3 = simulate_dcf(rng=rng(4), **kw)
    assert not np.array_equal(s1.arrival_s[:10], s3.arrival_s[:10])


def test_python_fallback_equals_numba():
    pytest.importorskip("numba")
    kw = dict(n_stations=5, p_if=0.3, t_if_slots=3, load=3.0, duration_s=0.4)
    same(simulate_dcf(rng=rng(1), engine="numba", **kw),
         simulate_dcf(rng=rng(1), engine="python", **kw))


def test_importing_the_module_does_not_import_numba():
    code = "import sys, foreco.channel.montecarlo; print('numba' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "False"


# -- an independent slot-by-slot reference on the same random draws -------------------------
def stepping_kernel(arrivals, first, last, counters, bits, mode, win_s, slot_s, ts_s, tc_s,
                    data_s, retry_limit, warmup_s, duration_s, stop_s,
                    hol, armed0, done, n_att, delivered, att_out, bo_time, bo_slots, stats):
    """Plain DCF: advance one slot at a time, no jumps; windows checked one by one."""
    n = len(first)
    nxt = [int(first[i]) for i in range(n)]   # next frame of station i to become HOL
    frame = [None] * n                        # current HOL frame
    cnt, stage, since, free_at = [0] * n, [0] * n, [0] * n, [0] * n
    t = 0  # integer nanoseconds, like the kernel
    while t < stop_s:
        for i in range(n):
            if frame[i] is None and nxt[i] < last[i] and arrivals[nxt[i]] <= t:
                f = nxt[i]
                frame[i], stage[i], cnt[i], since[i] = f, 0, int(counters[f, 0]), t
                hol[f], armed0[f] = max(arrivals[f], free_at[i]), t
        if t >= duration_s and all(f is None or hol[f] >= duration_s for f in frame):
            break
        busy = [i for i in range(n) if frame[i] is not None]
        tx = [i for i in busy if cnt[i] == 0]
        in_window = warmup_s <= t < duration_s
        if in_window:
            stats[0] += 1
            stats[1] += len(busy)
        if not tx:
            if not busy and all(nxt[i] >= last[i] for i in range(n)):
                break
            for i in busy:
                cnt[i] -= 1
            t += slot_s
            continue
        if len(tx) > 1:
            result = ATTEMPT_COLLISION
        else:
            hit = False
            w = 0 if mode != 2 else int(t // win_s) - 1
            while mode == 2 and w * win_s < t + data_s:
                if (w + 1) * win_s > t and np.unpackbits(bits)[w]:
                    hit = True
                w += 1
            result = ATTEMPT_INTERFERENCE if (hit or mode == 1) else ATTEMPT_SUCCESS
        if in_window:
            stats[2] += len(tx)
            stats[4] += 1
        end = t + (ts_s if result == ATTEMPT_SUCCESS else tc_s)
        for i in tx:
            f = frame[i]
            att_out[f, stage[i]] = result
            n_att[f] = stage[i] + 1
            bo_time[f] += t - since[i]
            bo_slots[f] += counters[f, stage[i]]
            if result == ATTEMPT_SUCCESS or stage[i] + 1 == retry_limit:
                delivered[f], done[f] = result == ATTEMPT_SUCCESS, end
                frame[i], nxt[i], free_at[i] = None, f + 1, end
            else:
                stage[i] += 1
                cnt[i], since[i] = int(counters[f, stage[i]]), end
        t = end
    stats[3] = t


@pytest.mark.parametrize("p_if, t_if, n, load", [(0.0, 1, 4, 4.0), (0.4, 2, 3, 6.0),
                                                 (0.5, 300, 5, 3.0)])
def test_event_jumps_match_slot_stepping(monkeypatch, p_if, t_if, n, load):
    kw = dict(n_stations=n, p_if=p_if, t_if_slots=t_if, load=load, duration_s=0.12,
              warmup_s=0.01, replications=2)
    fast = simulate_dcf(rng=rng(7), **kw)
    monkeypatch.setattr(mc, "_kernel", lambda engine: (stepping_kernel, "python"))
    ref = simulate_dcf(rng=rng(7), **kw)
    for name in ARRAYS:
        a, b = getattr(fast, name), getattr(ref, name)
        if a.dtype.kind == "f":
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12, err_msg=name)
        else:
            np.testing.assert_array_equal(a, b, err_msg=name)
    assert fast.n_slots == ref.n_slots and fast.n_frames > 30
    assert fast.tau_per_slot == pytest.approx(ref.tau_per_slot, rel=1e-12)
    assert fast.tau_backlogged == pytest.approx(ref.tau_backlogged, rel=1e-12)


# -- exact small cases ----------------------------------------------------------------------
def test_single_station_without_interference_never_fails():
    s = simulate_dcf(n_stations=1, p_if=0.0, load=5.0, duration_s=20.0, rng=rng(2))
    assert s.n_frames > 4000 and s.p_fail == 0.0 and s.n_censored == 0
    assert s.a[0] == 1.0 and np.all(s.a[1:] == 0)
    assert np.all(np.isnan(s.mean_delay_s[1:]))
    slot, w0 = G.slot_s, G.window(0)
    # alone, a decrement is exactly one idle slot
    assert s.sigma_avg_s == pytest.approx(slot, rel=1e-9)
    # E_0 = T_s + sigma (W_0 - 1) / 2, plus the wait for the first slot boundary (uniform)
    assert abs(s.mean_delay_s[0] - (G.success_s + slot * (w0 - 1) / 2)) < slot
    se = s.standard_errors()["mean_delay_s"][0]
    expected = G.success_s + slot * (w0 - 1) / 2 + s.mean_hol_wait_s
    assert abs(s.mean_delay_s[0] - expected) < 4 * se
    assert abs(s.mean_hol_wait_s - slot / 2) < 4 * slot / math.sqrt(12 * s.n_frames)
    # service: T_s plus a whole number of slots plus the alignment wait
    assert np.all(s.service_s >= G.success_s - 1e-12)
    assert np.all(s.service_s <= G.success_s + slot * w0 + 1e-12)
    # one attempt per station per (counter + 1) virtual slots while backlogged
    assert s.tau_backlogged == pytest.approx(1 / (1 + (w0 - 1) / 2), rel=0.03)


def test_always_on_interferer_drops_every_frame():
    s = simulate_dcf(n_stations=3, p_if=1.0, duration_s=2.0, rng=rng(5))
    r = G.retry_limit
    assert s.a[-1] == 1.0 and s.loss_probability == 1.0
    assert np.all(s.attempts == r) and s.n_attempts == r * s.n_frames
    assert s.p_fail == 1.0 and s.p_collision + s.p_interference == pytest.approx(1.0)
    assert np.all(np.isnan(s.mean_delay_s))
    # a dropped frame spends retry_limit failed exchanges on the medium
    assert np.all(s.service_s >= r * G.collision_s - 1e-12)


def test_collisions_grow_with_the_number_of_stations():
    p = [simulate_dcf(n_stations=n, duration_s=0.5, replications=30, rng=rng(n)).p_collision
         for n in (2, 10, 25)]
    assert p[0] < p[1] < p[2]
    assert p[2] > 0.005 and p[0] < 0.003


def test_interference_matches_the_single_attempt_overlap_probability():
    # small frames; a SIFS that is no multiple of 1 us moves each transmission's phase
    # against the slot-long interferer windows, so the phase is uniform in the long run
    prof = G.replace(payload_bytes=20, sifs_s=10e-6 + math.sqrt(2) / 3 * 1e-6)
    p_if, L, D = 0.05, prof.slot_s, prof.data_s
    # [t, t + D) touches q + 1 windows if its phase (t mod L) <= L - r0, else q + 2
    q = math.floor(D / L)
    r0 = D - q * L
    exact = ((1 - r0 / L) * (1 - (1 - p_if) ** (q + 1))
             + (r0 / L) * (1 - (1 - p_if) ** (q + 2)))
    s = simulate_dcf(prof, n_stations=1, p_if=p_if, t_if_slots=1, load=10.0, duration_s=40.0,
                     rng=rng(11))
    assert s.p_collision == 0.0 and s.n_attempts > 20000
    assert abs(s.p_interference - exact) < 4 * s.standard_errors()["p_interference"]
    # per attempt the windows are fresh: a_j is geometric in the failure probability
    p = s.p_interference
    assert s.a[1] == pytest.approx((1 - p) * p, abs=4 * binomial_se(s.a_counts[1], s.n_frames))


def conditional_failure(s) -> tuple[float, float]:
    """P(first attempt fails by interference), P(second fails | first failed by interference)."""
    first = s.attempt_outcome[:, 0] == ATTEMPT_INTERFERENCE
    return first.mean(), (s.attempt_outcome[first, 1] != ATTEMPT_SUCCESS).mean()


def test_long_interference_correlates_retransmissions():
    long = simulate_dcf(n_stations=1, p_if=0.3, t_if_slots=1111, load=2.0, duration_s=40.0,
                        rng=rng(8))
    p1, cond = conditional_failure(long)
    assert 0.2 < p1 < 0.45
    assert cond > 0.85 and cond > long.p_interference + 0.15 and cond > 2 * p1
    assert long.a[-1] > 0.05  # bursts longer than all backoffs drop frames
    # a slot-long interferer: successive attempts see independent windows
    short = simulate_dcf(n_stations=1, p_if=0.05, t_if_slots=1, load=2.0, duration_s=40.0,
                         rng=rng(8))
    p1, cond = conditional_failure(short)
    assert abs(cond - p1) < 0.06


def test_heavy_load_builds_a_queue():
    light = simulate_dcf(n_stations=25, load=1.0, duration_s=1.0, rng=rng(9))
    heavy = simulate_dcf(n_stations=25, load=6.0, duration_s=1.0, rng=rng(9))
    assert heavy.mean_queue_delay_s > 20 * light.mean_queue_delay_s
    assert light.mean_queue_delay_s < 2 * np.nanmean(light.service_s)
    # overloaded: the queueing delay keeps growing over the run
    late = heavy.hol_s > 0.6
    early = heavy.hol_s < 0.4
    assert heavy.queue_delay_s[late].mean() > 1.5 * heavy.queue_delay_s[early].mean()
    assert heavy.busy_fraction > light.busy_fraction
    assert heavy.tau_per_slot > light.tau_per_slot


# -- invariants -----------------------------------------------------------------------------
@settings(max_examples=15, deadline=None)
@given(n=st.integers(1, 12), p_if=st.sampled_from([0.0, 0.1, 0.5, 0.9]),
       t_if=st.sampled_from([1, 5, 200]), load=st.sampled_from([0.5, 1.0, 4.0]),
       seed=st.integers(0, 2**31))
def test_invariants(n, p_if, t_if, load, seed):
    s = simulate_dcf(n_stations=n, p_if=p_if, t_if_slots=t_if, load=load, duration_s=0.3,
                     rng=rng(seed))
    r = G.retry_limit
    assert s.a.sum() == pytest.approx(1.0) and s.a_counts.sum() == s.n_frames
    used = s.attempt_outcome >= 0
    assert np.array_equal(used.sum(axis=1), s.attempts)
    assert np.all(used[:, :-1] >= used[:, 1:])  # attempts are a prefix
    delivered = s.outcome < r
    # exactly the last attempt of a delivered frame succeeds
    assert np.sum(s.attempt_outcome == ATTEMPT_SUCCESS) == delivered.sum()
    assert s.p_fail == pytest.approx(1 - delivered.sum() / s.n_attempts)
    assert np.all(s.attempts[~delivered] == r)
    assert np.all(s.service_s[delivered] >= G.success_s + (s.attempts[delivered] - 1)
                  * G.collision_s - 1e-12)
    assert np.all(s.hol_s >= s.arrival_s) and np.all(s.queue_delay_s >= s.service_s - 1e-15)
    assert s.n_decrements == 0 or s.sigma_avg_s >= G.slot_s * (1 - 1e-12)
    for i in range(n):
        mine = s.station == i
        # FIFO: a frame becomes HOL no earlier than its predecessor completes
        assert np.all(s.hol_s[mine][1:] >= s.completion_s[mine][:-1] - 1e-15)
    assert 0.0 <= s.tau_per_slot <= 1.0 and s.n_censored == 0


# -- standard errors ------------------------------------------------------------------------
def test_standard_errors():
    assert binomial_se(25, 100) == pytest.approx(math.sqrt(0.25 * 0.75 / 100))
    np.testing.assert_allclose(binomial_se(np.array([0, 50]), 100), [0.0, 0.05])
    assert math.isnan(binomial_se(0, 0))
    s = simulate_dcf(n_stations=10, p_if=0.2, t_if_slots=50, duration_s=0.5, replications=8,
                     rng=rng(1))
    b = s.standard_errors()
    assert b["p_fail"] == pytest.approx(binomial_se(s.n_collisions + s.n_interference,
                                                    s.n_attempts))
    assert b["a"].shape == (G.retry_limit + 1,) and b["mean_delay_s"].shape == (G.retry_limit,)
    bt = s.standard_errors("batch", n_batches=4)
    assert np.isfinite(bt["p_fail"]) and bt["p_fail"] > 0 and np.isfinite(bt["sigma_avg_s"])
    one = simulate_dcf(n_stations=10, p_if=0.2, t_if_slots=50, duration_s=2.0, rng=rng(1))
    assert np.isfinite(one.standard_errors("batch")["p_fail"])
    with pytest.raises(ConfigError, match="'method'"):
        s.standard_errors("bootstrap")
    with pytest.raises(ConfigError, match="'n_batches'"):
        s.standard_errors("batch", n_batches=1)


# -- parameter errors -----------------------------------------------------------------------
@pytest.mark.parametrize("field, value", [
    ("n_stations", 0), ("n_stations", 2.5), ("n_stations", True), ("p_if", -0.1),
    ("p_if", 1.5), ("p_if", float("nan")), ("p_if", "x"), ("t_if_slots", 0), ("load", 0.0),
    ("load", float("inf")), ("period_s", -0.02), ("duration_s", 0.0), ("warmup_s", -1.0),
    ("warmup_s", 5.0), ("replications", 0), ("engine", "gpu"), ("rng", 42), ("rng", None),
    ("profile", "802.11x"),
])
def test_parameter_errors_name_the_field(field, value):
    kw = dict(n_stations=2, duration_s=1.0, rng=rng())
    kw[field] = value
    with pytest.raises(ConfigError, match=field if field != "profile" else "profile"):
        simulate_dcf(**kw)
