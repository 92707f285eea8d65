"""The sweep's wall time: the default spec's work per cell, and the whole grid's estimate.

Runs ``--cells`` cells of the default :class:`~foreco.experiments.sweep.SweepSpec` (spread over
the grid: every ``300 / cells``-th cell, so every robot count, duration and probability band is
in the sample) with ``--repetitions`` repetitions, in this process, twice in the same run:

- baseline: Hold alone (the channel draw, the stock robot and its metrics: what any sweep
  pays),
- the default policies (hold, var, var+fade, var+auto), with the command and arm metrics.

Reported: seconds per cell-repetition of each, their ratio, where the time goes in the
default run (the cell's 802.11 model solve, simulation, command metrics, violations, arm), and
the full grid's estimated wall time on ``--workers`` cores (cells x 40 repetitions, the
802.11 solve once per cell). The context (fits, calibration, reference arm) is built before
any timing and reported apart. Both runs are timed the same way (one pass over the same cells,
after the same warm-up). The Hold rows of the two runs must be identical (same seeds, same
channel draws): the benchmark exits 1 when they are not. Target (issue 13): the full default
sweep under 15 minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import time
from typing import Any

from timing import Checks


def _timed_cells(spec: Any, ctx: Any, cells: list[int],
                 rows: list | None = None) -> tuple[float, dict[str, float]]:
    """Seconds per cell-repetition (802.11 solve excluded) and a breakdown, by wrapping the
    sweep's own functions."""
    import foreco.experiments.sweep as sw

    spent = {"802.11 solve": 0.0, "metrics (command, violations, arm)": 0.0,
             "of which the arm": 0.0}
    originals = (sw.cell_model, sw._run_metrics, sw.arm_error)

    def clock(name, fn):  # noqa: ANN001, ANN202
        def wrapped(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                spent[name] += time.perf_counter() - t0
        return wrapped

    sw.cell_model = clock("802.11 solve", originals[0])
    sw._run_metrics = clock("metrics (command, violations, arm)", originals[1])
    sw.arm_error = clock("of which the arm", originals[2])
    try:
        t0 = time.perf_counter()
        for cell in cells:
            out = sw.cell_rows(spec, ctx, cell)
            if rows is not None:
                rows.extend(out)
        total = time.perf_counter() - t0
    finally:
        sw.cell_model, sw._run_metrics, sw.arm_error = originals
    reps = len(cells) * spec.repetitions
    return (total - spent["802.11 solve"]) / reps, {k: v / reps for k, v in spent.items()} | {
        "802.11 solve per cell": spent["802.11 solve"] / len(cells)}


def main() -> None:
    from foreco import __version__
    from foreco.experiments.sweep import SweepSpec, sweep_context

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cells", type=int, default=12)
    parser.add_argument("--repetitions", type=int, default=2)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    base = SweepSpec()
    step = max(1, base.n_cells // args.cells)
    cells = list(range(step // 2, base.n_cells, step))[:args.cells]
    print(f"foreco {__version__}, Python {platform.python_version()}; default sweep "
          f"({base.n_cells} cells x {base.repetitions} repetitions), sampled cells {cells}, "
          f"{args.repetitions} repetitions each")
    results, rows = {}, {}
    for label, policies in (("baseline: hold alone", ("hold",)),
                            ("default policies", base.policies)):
        spec = dataclasses.replace(base, policies=policies, repetitions=args.repetitions)
        t0 = time.perf_counter()
        ctx = sweep_context(spec)
        from foreco.experiments.sweep import cell_rows
        cell_rows(dataclasses.replace(spec, repetitions=1), ctx, cells[0])   # warm-up (numba)
        setup = time.perf_counter() - t0
        rows[label] = []
        per_rep, parts = _timed_cells(spec, ctx, cells, rows[label])
        results[label] = (per_rep, parts)
        solve = parts["802.11 solve per cell"]
        full = (base.n_cells * (base.repetitions * per_rep + solve)) / args.workers
        print(f"\n{label} {list(policies)}: context {setup:.1f} s; "
              f"{per_rep * 1e3:.0f} ms per cell-repetition, 802.11 solve {solve * 1e3:.0f} ms "
              f"per cell; full grid estimate {full / 60:.1f} min on {args.workers} cores")
        for name, value in parts.items():
            if name not in ("802.11 solve per cell", "802.11 solve"):
                print(f"  {name}: {value * 1e3:.0f} ms per cell-repetition")
    ratio = results["default policies"][0] / results["baseline: hold alone"][0]
    print(f"\ndefault / baseline time per cell-repetition: {ratio:.2f}x "
          f"(4 policies and the arm against Hold alone)")
    check = Checks("bench_sweep")

    def hold_rows(label: str) -> str:  # the spec's hash differs (its policies): left out
        import json

        return json.dumps([{k: v for k, v in r.items() if k != "config_hash"}
                           for r in rows[label] if r.get("policy") == "hold"],
                          sort_keys=True, default=str)  # NaN == NaN as text

    alone, default = hold_rows("baseline: hold alone"), hold_rows("default policies")
    n_hold = sum(r.get("policy") == "hold" for r in rows["baseline: hold alone"])
    check(n_hold == len(cells) * args.repetitions and alone == default,
          f"the Hold rows of both runs are identical ({n_hold} rows)")
    check.exit_on_failure()


if __name__ == "__main__":
    main()
