"""A short run of benchmarks/bench_live.py: every tick is accounted for (no timing asserted)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_live.py"


def test_short_load_benchmark_counts_add_up(tmp_path):
    spec = importlib.util.spec_from_file_location("bench_live", BENCH)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    result = bench.main(["--pairs", "2", "--duration", "2", "--json", str(tmp_path / "b.json")])
    slow, fast = result["groups"]
    assert slow["pairs"] == 2 and fast["pairs"] == 1
    for group in (slow, fast):
        assert group["ticks"] == group["accounted"] > 0
        assert group["sent"] > 0 and group["on_time"] <= group["sent"]
    assert (tmp_path / "b.json").is_file()
