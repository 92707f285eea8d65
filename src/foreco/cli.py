"""Command line: parse -> config -> library call; no logic of its own."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Sequence

from foreco.errors import ForecoError


def _demo(args: argparse.Namespace) -> int:
    from foreco.config import load_toml_config
    from foreco.experiments.demo import DemoConfig, quick_config, run_demo

    config = load_toml_config(DemoConfig, args.config) if args.config else DemoConfig()
    if args.quick:
        config = quick_config(config)
    if args.seed is not None:
        config = dataclasses.replace(
            config, data=dataclasses.replace(config.data, seed=args.seed),
            accuracy=dataclasses.replace(config.accuracy, seed=args.seed),
            controlled=dataclasses.replace(config.controlled, seed=args.seed))
    if args.output_dir:
        config = dataclasses.replace(config, output_dir=args.output_dir)
    run_demo(config, show_progress=not args.no_progress)
    return 0


def _load_data(source: str):
    """A trajectory from a file, or ``synthetic:PROFILE[:N[:SEED]]`` for the built-in data."""
    from foreco.data import load_trajectory, synthetic_operator

    if source.startswith("synthetic:"):
        parts = source.split(":")[1:]
        profile = parts[0] or "experienced"
        n = int(parts[1]) if len(parts) > 1 else 187_109
        seed = int(parts[2]) if len(parts) > 2 else 0
        return synthetic_operator(profile=profile, n_commands=n, seed=seed)
    loaded = load_trajectory(source)
    return loaded


def _data_check(args: argparse.Namespace) -> int:
    from foreco.data import check_quality

    report = check_quality(_load_data(args.file), max_lags=args.max_lags)
    print(report.to_text())
    return 0


def _data_generate(args: argparse.Namespace) -> int:
    from foreco.data import save_trajectory, synthetic_operator

    traj = synthetic_operator(profile=args.profile, n_commands=args.n_commands,
                              period_s=args.period_s, seed=args.seed)
    path = save_trajectory(traj, args.output)
    print(f"wrote {len(traj)} commands ({traj.duration_s:.0f} s) to {path}")
    return 0


def _train(args: argparse.Namespace) -> int:
    from foreco.experiments.accuracy import build_model

    data = _load_data(args.data)
    segments = data if isinstance(data, list) else [data]
    # multi-segment logs: train on the longest segment (the others have gaps between them)
    traj = max(segments, key=len)
    if args.alpha < 1.0:
        traj = traj.split(args.alpha)[0]
    model = build_model(args.model, args.lags).fit(traj)
    path = model.save(args.output)
    print(f"trained {model!r} on {len(traj)} commands -> {path}")
    return 0


def _channel(args: argparse.Namespace) -> int:
    from foreco.experiments.channel_report import (ChannelScenario, run_channel_report,
                                                   run_trace_report)

    if args.trace:
        deadline = None if args.deadline_ms is None else args.deadline_ms / 1e3
        run_trace_report(args.trace, deadline, args.trace_unit)
        return 0
    scenario = ChannelScenario(
        profile=args.profile, n_stations=args.stations, p_if=args.p_if,
        t_if_s=args.t_if_ms / 1e3, load=args.load, period_s=args.period_ms / 1e3,
        queue_size=args.queue_size, transport_delay_s=args.transport_ms / 1e3,
        deadline_s=None if args.deadline_ms is None else args.deadline_ms / 1e3,
        shared_queue=args.shared_queue, n_commands=args.n_commands, seed=args.seed)
    run_channel_report(scenario, args.output_dir, figure=not args.no_figure)
    return 0


def _sweep(args: argparse.Namespace) -> int:
    from foreco.config import load_toml_config
    from foreco.experiments import sweep

    if getattr(args, "sweep_command", None) == "report":
        from foreco.experiments.sweep_report import write_report

        print(f"report: {write_report(args.results_dir)}")
        return 0
    spec = load_toml_config(sweep.SweepSpec, args.config) if args.config else sweep.SweepSpec()
    if args.quick:
        spec = sweep.quick_spec(spec)
    if args.scheduler and args.dask_workers:
        raise ValueError("give either --scheduler or --dask-workers, not both")
    output_dir = args.output_dir or f"results/sweep-{sweep.spec_hash(spec)}"
    if args.scheduler or args.dask_workers:
        from foreco.experiments.dask_executor import DaskExecutor

        executor = DaskExecutor(address=args.scheduler, n_workers=args.dask_workers)
    else:
        executor = sweep.LocalExecutor(n_workers=args.workers)
    try:
        folder = sweep.run_sweep(spec, output_dir, executor=executor,
                                 show_progress=not args.no_progress)
    finally:
        close = getattr(executor, "close", None)
        if close is not None:
            close()
    print(f"sweep results: {folder}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The ``foreco`` argument parser."""
    from foreco import __version__

    parser = argparse.ArgumentParser(prog="foreco", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"foreco {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    demo = sub.add_parser("demo", help="run the main job on the built-in data and write a report")
    demo.add_argument("--config", type=Path, help="TOML file overriding DemoConfig fields")
    demo.add_argument("--quick", action="store_true", help="small preset (seconds, for smoke tests)")
    demo.add_argument("--seed", type=int, help="seed for data, origins and runs")
    demo.add_argument("--output-dir", help="where results/<timestamp>/ goes (default: results)")
    demo.add_argument("--no-progress", action="store_true", help="hide progress bars")
    demo.set_defaults(func=_demo)

    data = sub.add_parser("data", help="inspect or generate trajectories").add_subparsers(
        dest="data_command", required=True)
    check = data.add_parser("check", help="print the quality report of a trajectory file")
    check.add_argument("file", help="trajectory file (.csv, .npz, .npy, .parquet, Niryo log) "
                                    "or synthetic:PROFILE[:N[:SEED]]")
    check.add_argument("--max-lags", type=int, default=20, help="largest R for AIC/BIC (20)")
    check.set_defaults(func=_data_check)
    gen = data.add_parser("generate", help="write a synthetic operator to a file")
    gen.add_argument("--profile", default="experienced", help="experienced | inexperienced")
    gen.add_argument("--n-commands", type=int, default=187_109)
    gen.add_argument("--period-s", type=float, default=0.02)
    gen.add_argument("--seed", type=int, default=0)
    gen.add_argument("-o", "--output", required=True, help=".npz, .csv or .parquet")
    gen.set_defaults(func=_data_generate)

    train = sub.add_parser("train", help="fit a forecaster and save it to .npz")
    train.add_argument("data", help="trajectory file or synthetic:PROFILE[:N[:SEED]]")
    train.add_argument("--model", default="var", help="registered forecaster name (var)")
    train.add_argument("--lags", type=int, default=20, help="history length R (20)")
    train.add_argument("--alpha", type=float, default=1.0,
                       help="train on this leading fraction of the data (1.0 = all)")
    train.add_argument("-o", "--output", required=True, help="model file (.npz)")
    train.set_defaults(func=_train)

    channel = sub.add_parser("channel", help="802.11 delays under interference: a_j, E_j, "
                                             "loss, delay percentiles, on-time fraction, figure")
    channel.add_argument("--profile", default="802.11g", help="802.11g | 802.11n")
    channel.add_argument("--stations", type=int, default=25, help="robots sharing the channel")
    channel.add_argument("--p-if", type=float, default=0.3, help="fraction of time the interferer is active")
    channel.add_argument("--t-if-ms", type=float, default=10.0, help="interferer activity window [ms]")
    channel.add_argument("--load", type=float, default=1.0, help="frames per period per station")
    channel.add_argument("--period-ms", type=float, default=20.0, help="Omega [ms]")
    channel.add_argument("--queue-size", type=int, default=10, help="AP buffer Q, in service included")
    channel.add_argument("--transport-ms", type=float, default=0.0, help="transport delay D [ms]")
    channel.add_argument("--deadline-ms", type=float, help="deadline (default: one period)")
    channel.add_argument("--shared-queue", action="store_true", help="all robots share the AP queue")
    channel.add_argument("--n-commands", type=int, default=50_000, help="commands to sample")
    channel.add_argument("--seed", type=int, default=0)
    channel.add_argument("-o", "--output-dir", help="folder for channel.json / channel.png")
    channel.add_argument("--no-figure", action="store_true")
    channel.add_argument("--trace", help="summarise a recorded send/receive CSV trace instead")
    channel.add_argument("--trace-unit", default="s", help="time unit of the trace: s|ms|us|ns")
    channel.set_defaults(func=_channel)

    sweep = sub.add_parser("sweep", help="interference sweep: RMSE heatmaps over interference "
                                         "duration x probability (Parquet + report)")
    sweep.add_argument("--quick", action="store_true", help="small preset (well under a minute)")
    sweep.add_argument("--config", type=Path, help="TOML file overriding SweepSpec fields")
    sweep.add_argument("--output-dir", help="results folder (default results/sweep-<hash>); "
                                            "rerunning the same spec resumes it")
    sweep.add_argument("--workers", type=int, help="local processes (default: all cores)")
    sweep.add_argument("--scheduler", help="run on an existing Dask cluster at tcp://HOST:PORT")
    sweep.add_argument("--dask-workers", type=int, help="start a local Dask cluster of N workers")
    sweep.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    sweep.set_defaults(func=_sweep)
    sweep_sub = sweep.add_subparsers(dest="sweep_command")
    sweep_report = sweep_sub.add_parser("report", help="redraw figure and report.md from the "
                                                       "Parquet of a results folder")
    sweep_report.add_argument("results_dir", type=Path)
    sweep_report.set_defaults(func=_sweep)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``foreco`` command; readable errors, exit code 2 on bad input."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:  # output piped into `head` and closed early
        return 0
    except (ForecoError, ValueError, FileNotFoundError) as exc:
        print(f"foreco: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
