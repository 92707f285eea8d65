"""The R = 1..20 controlled table: every record carries the three policies, and the default
beats Hold on the synthetic operator at the R it is run with."""

from __future__ import annotations

import json

from foreco.experiments.controlled_lags import SPACINGS, lag_markdown, run_lag_table


def test_lag_table_records_and_markdown(tmp_path):
    out = tmp_path / "lags.json"
    records = run_lag_table(lags=(3,), out=out, sizes=(6000, 8000), runs=3)
    saved = json.loads(out.read_text())
    assert saved["rows"] == records and saved["meta"]["foreco_version"]
    keys = {(r["spacing"], r["burst_len"], r["policy"]) for r in records}
    assert keys == {(s, k, p) for s in SPACINGS for k in (5, 10, 25)
                    for p in ("hold", "var", "var+auto")}
    for spacing in SPACINGS:
        for k in (5, 10, 25):
            got = {r["policy"]: r for r in records if r["spacing"] == spacing
                   and r["burst_len"] == k}
            assert got["var+auto"]["rmse_mm_mean"] < got["hold"]["rmse_mm_mean"]
            assert got["var+auto"]["arm_rmse_mm_mean"] < got["hold"]["arm_rmse_mm_mean"]
            assert got["var+auto"]["violations"] == 0
    table = lag_markdown(records)
    assert "| 3 |" in table and "**close**" in table and "**spaced**" in table
