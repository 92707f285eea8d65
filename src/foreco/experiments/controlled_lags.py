"""The controlled-bursts experiment for every history length R: is the default (``var+auto``)
better than Hold whatever R a user picks?

``python -m foreco.experiments.controlled_lags [--data synthetic|PATH] [--robot NAME]
[--lags 1-20] [-o OUT.json]`` fits VAR(R) for each R on the training data, calibrates
``var+auto`` on the last 20 % of it (:func:`foreco.experiments.variants.calibration_split`),
and runs the controlled experiment twice: bursts spaced as in the demo (``min_gap`` 50
commands) and bursts allowed to land close together (``min_gap`` 1, 10 bursts per 30 s run).
It writes one JSON record per (R, spacing, K, policy), with the mean command and arm RMSE and
the limit violations, and the provenance (config, seed, version), atomically, after each R.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any, Sequence

from foreco.experiments.controlled import ControlledConfig, run_controlled, summarise_controlled

SPACINGS = {"spaced": {"min_gap": 50}, "close": {"min_gap": 1, "bursts_per_run": 10,
                                                 "runs": 20}}


def lag_data(data: str, robot: Any, sizes: tuple[int, int] = (40_000, 60_000)
             ) -> tuple[list, list, str]:
    """Training and test segments (the robot's joints) and a description; ``sizes``: the
    synthetic operators' training and test commands."""
    from foreco.data.recording import describe_recording, load_recording, split_segments
    from foreco.data.synthetic import synthetic_operator

    if data == "synthetic":
        train = synthetic_operator("experienced", sizes[0], seed=1)
        test = synthetic_operator("inexperienced", sizes[1], seed=2)
        return [train], [test], (f"synthetic operators: experienced {sizes[0]:,} commands "
                                 f"(seed 1) train, inexperienced {sizes[1]:,} (seed 2) test, "
                                 "20 ms")
    segments = robot.map_recording(load_recording(data))
    train, test = split_segments(segments, 0.8)
    return train, test, f"{data}: train {describe_recording(train)}; test {describe_recording(test)}"


def run_lag_table(data: str = "synthetic", robot_name: str = "niryo_one",
                  lags: Sequence[int] = tuple(range(1, 21)), out: Path | None = None,
                  seed: int = 0, sizes: tuple[int, int] = (40_000, 60_000),
                  runs: int | None = None, workers: int = 1) -> list[dict[str, Any]]:
    """Every (R, spacing, K, policy) of the experiment (module docstring); ``workers``: the
    processes each controlled experiment spreads its runs over (the numbers do not depend on
    it). A run of burst length K draws from its own seed (``SeedSequence(seed, spawn_key=(K,
    run))``, :func:`foreco.experiments.controlled.run_seed`), so it is the same run in both
    spacings' plans only where the spacing's fields do not change the draw."""
    from foreco._version import __version__
    from foreco.fileio import atomic_write_text
    from foreco.forecast import VAR, Hold
    from foreco.recovery.policy import JointLimits
    from foreco.experiments.variants import build_variants, calibration_split
    from foreco.robot import load_robot

    robot = load_robot(robot_name)
    train, test, text = lag_data(data, robot, sizes)
    limits = JointLimits.for_data(robot, [*train, *test]) if data != "synthetic" else None
    options = None if limits is None else {"limits": limits.to_mapping()}
    records: list[dict[str, Any]] = []
    meta = {"data": text, "robot": robot_name, "seed": seed, "foreco_version": __version__,
            "spacings": SPACINGS, "lags": list(lags)}
    for r in lags:
        started = time.perf_counter()
        variants = build_variants(("hold", "var", "var+auto"),
                                  lambda name: (VAR(lags=r) if name == "var" else Hold()).fit(train),
                                  robot, options, validation=calibration_split(train))
        for spacing, fields in SPACINGS.items():
            config = dataclasses.replace(ControlledConfig(seed=seed), **fields)
            if runs is not None:
                config = dataclasses.replace(config, runs=runs)
            result = run_controlled(test, variants, robot, config, show_progress=False,
                                    limits=limits or variants["var+auto"].policy.limits,
                                    workers=workers)
            for row in summarise_controlled(result.rows):
                records.append({"lags": r, "spacing": spacing, **row})
        print(f"R = {r}: {time.perf_counter() - started:.1f} s", file=sys.stderr, flush=True)
        if out is not None:
            atomic_write_text(out, json.dumps({"meta": meta, "rows": records}, indent=1))
    return records


def lag_markdown(records: list[dict[str, Any]], column: str = "rmse_mm_mean") -> str:
    """One table per spacing: R x K, Hold / VAR / auto and the auto/Hold ratio."""
    lines = []
    for spacing in dict.fromkeys(r["spacing"] for r in records):
        ks = sorted({r["burst_len"] for r in records if r["spacing"] == spacing})
        lines += [f"**{spacing}** ({column})", "",
                  "| R | " + " | ".join(f"K={k} hold / var / auto (auto/hold)" for k in ks) + " |",
                  "|---|" + "---|" * len(ks)]
        for lag in sorted({r["lags"] for r in records}):
            cells = []
            for k in ks:
                got = {r["policy"]: r for r in records if r["spacing"] == spacing
                       and r["lags"] == lag and r["burst_len"] == k}
                h, v, a = (got[p][column] for p in ("hold", "var", "var+auto"))
                cells.append(f"{h:.2f} / {v:.2f} / {a:.2f} ({a / h:.2f})")
            lines.append(f"| {lag} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", default="synthetic")
    parser.add_argument("--robot", default="niryo_one")
    parser.add_argument("--lags", default="1-20", help="R values: 1-20 or 1,5,10")
    parser.add_argument("-o", "--output", type=Path)
    parser.add_argument("--workers", type=int, default=1,
                        help="processes per controlled experiment (same numbers)")
    args = parser.parse_args(argv)
    if "-" in args.lags:
        lo, hi = (int(x) for x in args.lags.split("-"))
        lags = list(range(lo, hi + 1))
    else:
        lags = [int(x) for x in args.lags.split(",")]
    records = run_lag_table(args.data, args.robot, lags, args.output, workers=args.workers)
    print(lag_markdown(records))
    print(lag_markdown(records, "arm_rmse_mm_mean"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
