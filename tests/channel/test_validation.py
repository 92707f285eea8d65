"""The analytical 802.11 model agrees with the independent Monte Carlo (docs/channel_model.md).

Tolerance: |model - Monte Carlo| <= 0.02 + 3 standard errors on the per-attempt failure
probability and on every a_j (loss included), except for long (10 ms) interferer windows with
p_if = 0.5, where the model's known simplifications (queueing couples successive frames inside
a long burst; the others' retry rate ramps up during it) allow 0.05 + 3 standard errors.
"""

from __future__ import annotations

import numpy as np
import pytest

from foreco.channel.validation import compare_case, markdown

CASES = [(n, p, t) for n in (5, 15, 25) for p, t in ((0.0, 1), (0.05, 11), (0.2, 111),
                                                    (0.2, 1111), (0.5, 1111))]


def tolerance(p_if: float, t_if_slots: int) -> float:
    return 0.05 if (p_if >= 0.5 and t_if_slots >= 1000) else 0.02


@pytest.mark.parametrize("n, p_if, t_if", CASES)
def test_model_agrees_with_monte_carlo(n, p_if, t_if):
    row = compare_case("802.11g", n, p_if, t_if, replications=40, duration_s=1.0, seed=1)
    tol = tolerance(p_if, t_if)
    assert abs(row["p_fail_model"] - row["p_fail_mc"]) <= tol + 3 * row["p_fail_se"]
    assert abs(row["loss_model"] - row["loss_mc"]) <= tol + 3 * row["loss_se"]
    # every a_j; the Monte Carlo error of a_j is at most that of a Bernoulli over frames
    se_a = np.sqrt(np.maximum(np.asarray(row["a_mc"]) * (1 - np.asarray(row["a_mc"])), 1e-12)
                   / row["frames"])
    diffs = np.abs(np.asarray(row["a_model"]) - np.asarray(row["a_mc"]))
    assert np.all(diffs <= tol + 3 * np.maximum(se_a, row["loss_se"]))
    assert row["frames"] > 1000


def test_markdown_table_has_one_row_per_case():
    rows = [compare_case("802.11g", 5, 0.2, 111, replications=4, duration_s=0.5)]
    table = markdown(rows)
    assert table.count("\n") == 2 and "| 5 | 0.2 |" in table
