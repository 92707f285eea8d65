"""A short run of benchmarks/bench_load.py's scenario: agents in their own processes execute the
batch form's commands bit for bit (no timing asserted)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_load.py"


def test_a_short_scenario_executes_the_batch_form(tmp_path):
    spec = importlib.util.spec_from_file_location("bench_load", BENCH)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    result = bench.run_scenario("smoke", 2, 0.02, 2.0, 0, str(tmp_path), train_n=3000)
    assert result["ok"], result["checks"]
    assert result["fast_tick"]
    assert result["ticks"] >= 2 * 100
    assert result["statuses"]["forecast"] > 0            # the dropped bursts were forecast
    assert result["controller"]["dropped"] > 0
    assert all(c["sessions"] == 1 and c["slots_differing"] == 0 for c in result["checks"])
    assert result["misses"] == result["agent_caused_misses"] + result["host_caused_misses"]
    assert result["probe"]["ticks"] == 100
