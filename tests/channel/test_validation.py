"""The analytical 802.11 model agrees with the independent Monte Carlo (docs/channel_model.md).

Stated tolerances (the Monte Carlo uses 40 replications of 1 s here, 120 in the docs' table):
- every a_j (loss included) and the per-attempt failure probability: within 0.02 + 3 standard
  errors, 0.05 + 3 se for p_if >= 0.5 with 10 ms windows (queueing couples successive frames
  inside a long burst and the others' retry rate ramps up; the model leaves both out);
- collisions without interference: within 20 % + 3 se relative, which pins the unsaturated
  correction (a time-fraction correction doubles them, a saturated chain is 40x too high);
- the loss probability: within 25 % + 3 se relative for windows up to 1 ms, within 15 % + 3 se
  with 10 ms windows (measured, seed 1: 0.91 to 1.03 of the Monte Carlo; before the model timed
  a long backoff in decrements across fresh windows and let the others' retries ramp up in a
  burst, issue 15, it was up to 1.58);
- E_j, where the Monte Carlo saw at least 200 frames of that class: within 20 % + 3 se; with
  10 ms windows and n >= 15 within 30 % + 3 se: the model's E_1..E_4 are short there (measured
  0.72 to 0.88 of the Monte Carlo at n = 25, p_if = 0.3: the frames that fail in a burst and
  get out of it see a busier medium than the active and inactive averages; open, see
  docs/channel_model.md), while the mean delivered delay and P(delay > 20 ms) through the
  queue agree within a few per cent.
"""

from __future__ import annotations

import numpy as np
import pytest

from foreco.channel.validation import compare_case, markdown

CASES = [(n, p, t) for n in (5, 15, 25) for p, t in ((0.0, 1), (0.05, 11), (0.2, 111),
                                                    (0.3, 1111), (0.5, 1111))]


@pytest.fixture(scope="module", params=CASES, ids=lambda c: f"n{c[0]}-p{c[1]}-t{c[2]}")
def row(request):
    n, p_if, t_if = request.param
    return compare_case("802.11g", n, p_if, t_if, replications=40, duration_s=1.0, seed=1)


def test_a_j_and_failure_probability(row):
    tol = 0.05 if (row["p_if"] >= 0.5 and row["t_if_slots"] >= 1000) else 0.02
    assert abs(row["p_fail_model"] - row["p_fail_mc"]) <= tol + 3 * row["p_fail_se"]
    a_mc = np.asarray(row["a_mc"])
    se_a = np.sqrt(np.maximum(a_mc * (1 - a_mc), 1e-12) / row["frames"])
    diffs = np.abs(np.asarray(row["a_model"]) - a_mc)
    assert np.all(diffs <= tol + 3 * np.maximum(se_a, row["loss_se"]))
    assert row["frames"] > 1000


@pytest.mark.parametrize("n", [5, 15, 25])
def test_collisions_without_interference(n):
    # collisions are checked where they are the only failure
    row = compare_case("802.11g", n, 0.0, 1, replications=40, duration_s=1.0, seed=1)
    model, mc, se = row["p_collision_model"], row["p_collision_mc"], row["p_collision_se"]
    assert abs(model - mc) <= 0.2 * mc + 3 * se
    assert model > 0


def test_loss_probability(row):
    model, mc, se = row["loss_model"], row["loss_mc"], row["loss_se"]
    if row["t_if_slots"] >= 1000:
        assert abs(model - mc) <= 0.15 * mc + 3 * se + 1e-4
    else:
        assert abs(model - mc) <= 0.25 * mc + 3 * se + 1e-4  # floor: both ~0 without bursts


def test_mean_delay_per_retransmission_count(row):
    e_model, e_mc = np.asarray(row["e_model_ms"]), np.asarray(row["e_mc_ms"])
    se = np.asarray(row["e_se_ms"])
    sampled = np.asarray(row["e_counts"]) >= 200
    assert sampled[0]
    rel = 0.3 if row["t_if_slots"] >= 1000 and row["n"] >= 15 else 0.2
    bound = rel * e_mc[sampled] + 3 * np.nan_to_num(se[sampled])
    assert np.all(np.abs(e_model[sampled] - e_mc[sampled]) <= bound)


def test_markdown_table_has_one_row_per_case():
    rows = [compare_case("802.11g", 5, 0.2, 111, replications=4, duration_s=0.5)]
    table = markdown(rows)
    assert table.count("\n") == 2 and "| 5 | 0.2 |" in table
