"""Command line: parse -> config -> library call; no logic of its own."""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path
from typing import Sequence

from foreco.errors import ForecoError


def _demo(args: argparse.Namespace) -> int:
    from foreco.config import load_toml_config
    from foreco.experiments.demo import DemoConfig, quick_config, run_demo

    # --quick with --config: the preset first, then the file's values on top
    preset = quick_config(DemoConfig()) if args.quick else None
    if args.config:
        config = load_toml_config(DemoConfig, args.config, base=preset)
    else:
        config = preset or DemoConfig()
    if args.seed is not None:
        config = dataclasses.replace(
            config, data=dataclasses.replace(config.data, seed=args.seed),
            accuracy=dataclasses.replace(config.accuracy, seed=args.seed),
            controlled=dataclasses.replace(config.controlled, seed=args.seed))
    if args.output_dir:
        config = dataclasses.replace(config, output_dir=args.output_dir)
    if args.data:
        config = dataclasses.replace(config, recording=args.data)
    if args.robot:
        config = dataclasses.replace(config, robot=args.robot)
    if args.period_ms is not None or args.pauses is not None:
        if not args.data and config.recording is None:
            raise ValueError("'--period-ms' and '--pauses' apply to a recording: give '--data'")
        config = dataclasses.replace(
            config, recording_period_s=None if args.period_ms is None else args.period_ms / 1e3,
            recording_pauses=args.pauses or config.recording_pauses)
    run_demo(config, show_progress=not args.no_progress)
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from foreco.config import load_toml_config
    from foreco.experiments.evaluate import EvaluateConfig, quick_config, run_evaluate

    values = {"data": args.data}
    if args.period_ms is not None:
        values["period_s"] = args.period_ms / 1e3
    for name in ("pauses", "robot", "seed", "output_dir", "alpha"):
        if getattr(args, name) is not None:
            values[name] = getattr(args, name)
    if args.sweep:
        values["sweep"] = True
    # --quick with --config: the preset first, then the file's values (and the flags) on top
    if args.config:
        preset = quick_config(EvaluateConfig(data=args.data)) if args.quick else None
        config = load_toml_config(EvaluateConfig, args.config, overrides=values, base=preset)
    else:
        config = EvaluateConfig(**values)
        if args.quick:
            config = quick_config(config)
    run_evaluate(config, show_progress=not args.no_progress)
    return 0


def _load_data(source: str, period_s: float | None = None, pauses: str = "split"):
    """Every segment of a recording file or folder (a list, :func:`foreco.data.load_recording`),
    or ``synthetic:PROFILE[:N[:SEED]]``: the built-in data as one Trajectory (resampled to
    ``period_s`` when given)."""
    from foreco.data import load_recording, resample, synthetic_operator

    if source.startswith("synthetic:"):
        parts = source.split(":")[1:]
        profile = parts[0] or "experienced"
        n = int(parts[1]) if len(parts) > 1 else 187_109
        seed = int(parts[2]) if len(parts) > 2 else 0
        traj = synthetic_operator(profile=profile, n_commands=n, seed=seed)
        return traj if period_s is None else resample(traj, period_s)
    return load_recording(source, period_s=period_s, pauses=pauses)


def _data_check(args: argparse.Namespace) -> int:
    import inspect

    from foreco.data import check_quality
    from foreco.data.synthetic import NIRYO_ONE_JOINT_NAMES

    loaded = _load_data(args.file, period_s=_period_arg(args), pauses=args.pauses)
    segments = loaded if isinstance(loaded, list) else [loaded]
    robot_name = args.robot or ("niryo_one" if segments[0].joint_names == NIRYO_ONE_JOINT_NAMES
                                else None)
    limits = {}
    if robot_name is not None:
        from foreco.recovery.limits import JointLimits
        from foreco.robot import load_robot

        robot = load_robot(robot_name)
        segments = robot.map_recording(segments)
        acceleration = args.acceleration if args.acceleration is not None else \
            inspect.signature(JointLimits.from_robot).parameters["acceleration"].default
        limits = dict(lower=robot.lower, upper=robot.upper, velocity=robot.velocity_limits,
                      acceleration=acceleration)
        mapped = "mapped by its joint map, " if getattr(robot, "joint_map", None) else ""
        print(f"limits: robot {robot_name!r} ({mapped}URDF positions and velocities, "
              f"acceleration {acceleration:g} rad/s^2)")
    report = check_quality(segments, max_lags=args.max_lags, **limits)
    print(report.to_text())
    return 0


def _data_generate(args: argparse.Namespace) -> int:
    from foreco.data import save_trajectory, synthetic_operator
    from foreco.fileio import check_output_file

    check_output_file(args.output, "--output")
    traj = synthetic_operator(profile=args.profile, n_commands=args.n_commands,
                              period_s=args.period_s, seed=args.seed)
    path = save_trajectory(traj, args.output)
    print(f"wrote {len(traj)} commands ({traj.duration_s:.0f} s) to {path}")
    return 0


def _data_import_bag(args: argparse.Namespace) -> int:
    from foreco.data import describe_recording, load_rosbag, save_recording, save_trajectory

    from foreco.fileio import check_output_file

    check_output_file(args.output, "--output", inputs=(args.bag,))
    joints = [j.strip() for j in args.joints.split(",") if j.strip()] if args.joints else None
    segments = load_rosbag(args.bag, args.topic, joints, period_s=args.period_s,
                           max_gap_periods=args.max_gap_periods)
    output = Path(args.output)
    if not args.all_segments:
        path = save_recording(segments, output)
        print(f"wrote {describe_recording(segments)} (joints {','.join(segments[0].joint_names)}) "
              f"to {path}")
        return 0
    print("foreco: --all-segments is deprecated: OUT now holds every segment (a 'segment' "
          "column); writing one file per segment as before", file=sys.stderr)
    for k, traj in enumerate(segments):       # out.parquet -> out-000.parquet, out-001.parquet
        path = save_trajectory(traj, output.with_name(f"{output.stem}-{k:03d}{output.suffix}"))
        print(f"wrote {len(traj)} commands ({traj.duration_s:.2f} s at {traj.period_s:g} s, "
              f"joints {','.join(traj.joint_names)}; segment {k + 1} of {len(segments)}) to "
              f"{path}")
    return 0


def _data_import_lerobot(args: argparse.Namespace) -> int:
    from foreco.data import describe_recording, load_recording, save_recording
    from foreco.fileio import check_output_file

    check_output_file(args.output, "--output", inputs=(args.dataset,))
    columns = [c.strip() for c in args.columns.split(",") if c.strip()]
    gripper = False if args.gripper == "none" else args.gripper
    segments = load_recording(args.dataset, period_s=_period_arg(args),
                              columns=columns[0] if len(columns) == 1 else columns,
                              joints=args.joints, units=args.units, gripper=gripper)
    meta = segments[0].metadata
    print(f"read {meta['n_segments']} episode(s) of {args.dataset}: joints "
          f"{','.join(segments[0].joint_names)} in {meta['units']} ({meta['units_source']}: "
          f"{meta['units_evidence']}), converted to rad; gripper "
          f"{meta['gripper_column'] or 'none'}")
    path = save_recording(segments, args.output)
    print(f"wrote {describe_recording(segments)} to {path}")
    return 0


def _train(args: argparse.Namespace) -> int:
    from foreco.data.recording import describe_recording, load_recording, split_segments
    from foreco.experiments.accuracy import build_model
    from foreco.fileio import check_output_file

    check_output_file(args.output, "--output", inputs=(args.data,))
    if not 0.0 < args.alpha <= 1.0:
        raise ValueError(f"'--alpha' must be in (0, 1], got {args.alpha!r}")

    period_s = None if args.period_ms is None else args.period_ms / 1e3
    if args.data.startswith("synthetic:"):
        from foreco.data import resample

        data = _load_data(args.data)
        segments = data if isinstance(data, list) else [data]
        if period_s is not None:
            segments = [resample(s, period_s) for s in segments]
    else:
        segments = load_recording(args.data, period_s=period_s, pauses=args.pauses)
    _check_period(segments[0].period_s)
    if args.robot:          # the model then works in the robot's joints, as the agent does
        from foreco.robot import load_robot

        robot = load_robot(args.robot)
        segments = robot.map_recording(segments)
        if not args.accept_outside_limits:
            _check_inside_limits(segments, robot)
    print(f"data: {describe_recording(segments)}")
    if not 0.0 < args.alpha <= 1.0:
        raise ValueError(f"'--alpha' must be in (0, 1], got {args.alpha!r}")
    if args.alpha < 1.0:
        segments, test = split_segments(segments, args.alpha)
        print(f"alpha {args.alpha:g}: training on {describe_recording(segments)}; "
              f"{describe_recording(test)} held out")
    model = build_model(args.model, args.lags).fit(segments)
    if args.robot and all(math.isfinite(v) for v in (*robot.lower, *robot.upper)):
        # what the data were checked against travels with the model (not for continuous joints)
        model.limits_ = {"robot": str(args.robot), "lower": [float(v) for v in robot.lower],
                         "upper": [float(v) for v in robot.upper]}
    if not args.no_calibrate:
        _calibrate_into(model, segments, args.robot or "niryo_one")
    path = model.save(args.output)
    print(f"trained {model!r} on {model.fit_summary_.describe()} (data hash "
          f"{model.data_sha256_}) -> {path}")
    return 0


#: command periods a teleoperation stream can have (s): 0.1 ms (10 kHz) .. 10 s
PLAUSIBLE_PERIOD_S = (1e-4, 10.0)


def _check_period(period_s: float) -> None:
    """Refuse a period no teleoperation stream has, naming the unit that would make sense."""
    low, high = PLAUSIBLE_PERIOD_S
    if low <= period_s <= high:
        return
    hints = [(factor, unit) for factor, unit in ((1e-3, "milliseconds"), (1e-6, "microseconds"),
                                                 (1e-9, "nanoseconds"), (1e3, "kiloseconds"))
             if low <= period_s * factor <= high]
    hint = (f"; if the timestamps are in {hints[0][1]}, the period is "
            f"{period_s * hints[0][0]:.6g} s") if hints else ""
    raise ValueError(f"the data's period is {period_s:.6g} s, outside {low:g} .. {high:g} s: "
                     f"timestamps in the wrong unit?{hint} (--period-ms sets it)")


def _check_inside_limits(segments, robot, tolerance: float = 0.005) -> None:  # noqa: ANN001
    """Refuse training data outside the robot's joint position limits (a wrong joint map or
    unit), unless --accept-outside-limits."""
    import numpy as np

    lower, upper = np.asarray(robot.lower, float), np.asarray(robot.upper, float)
    for k, s in enumerate(segments):
        outside = (s.q < lower - tolerance) | (s.q > upper + tolerance)
        if outside.any():
            row, joint = (int(i) for i in np.argwhere(outside)[0])
            raise ValueError(
                f"segment {s.metadata.get('segment', k)} row {row}: joint "
                f"{s.joint_names[joint]!r} is {s.q[row, joint]:.6g} rad, outside the robot's "
                f"limits [{lower[joint]:.6g}, {upper[joint]:.6g}] ({int(outside.sum())} values "
                "outside in this segment); check the joint map and units, or pass "
                "--accept-outside-limits")


def _calibrate_into(model, segments, robot) -> None:  # noqa: ANN001
    """Store the calibrated ``auto`` policy in ``model`` (what ``foreco agent`` runs)."""
    from foreco.experiments.variants import calibration_split
    from foreco.recovery.calibrate import calibrate
    from foreco.recovery.policy import policy_to_mapping

    from foreco.errors import DataError

    validation = calibration_split(segments)
    try:
        policy = calibrate(model, validation, robot=robot)
    except DataError as exc:    # too little data to measure: the model is still usable
        print(f"foreco train: warning: no calibrated policy stored ({exc}); 'foreco agent' "
              "will run the plain rule with this model unless --policy says otherwise",
              file=sys.stderr)
        return
    model.recovery_policy_ = policy_to_mapping(policy)
    print(f"calibrated the 'auto' policy on the last 20 % of the training data "
          f"(data hash {policy.calibration.data_hash}): {policy.calibration.note}")


def _channel(args: argparse.Namespace) -> int:
    from foreco.experiments.channel_report import (ChannelScenario, run_channel_report,
                                                   run_trace_report)

    if args.backend not in ("model", "ns3"):
        raise ValueError(f"'--backend' must be 'model' or 'ns3', got {args.backend!r}")
    if args.backend == "model" and (args.trace_out or args.ns3_mode or args.duration_s is not None):
        raise ValueError("'--trace-out', '--ns3-mode' and '--duration-s' apply to "
                         "'--backend ns3'")
    if args.trace:
        if args.backend == "ns3":
            raise ValueError("'--trace' summarises a recorded trace: leave out '--backend ns3'")
        deadline = None if args.deadline_ms is None else args.deadline_ms / 1e3
        run_trace_report(args.trace, deadline, args.trace_unit)
        return 0
    if args.backend == "ns3":
        from foreco.experiments.channel_report import run_ns3_report

        run_ns3_report(args)
        return 0
    scenario = ChannelScenario(
        profile=args.profile, n_stations=args.stations, p_if=args.p_if,
        t_if_s=args.t_if_ms / 1e3, load=args.load, period_s=args.period_ms / 1e3,
        queue_size=args.queue_size, transport_delay_s=args.transport_ms / 1e3,
        deadline_s=None if args.deadline_ms is None else args.deadline_ms / 1e3,
        shared_queue=args.shared_queue, n_commands=args.n_commands, seed=args.seed,
        allow_overload=args.allow_overload, service=args.service)
    if args.output_dir:
        from foreco.fileio import check_output_folder

        check_output_folder(args.output_dir, "--output-dir")
    from foreco.errors import ConfigError

    try:
        run_channel_report(scenario, args.output_dir, figure=not args.no_figure)
    except ConfigError as exc:   # the model names its keyword (CapacityError); here it is a flag
        if "allow_overload=True" not in str(exc):
            raise
        raise type(exc)(str(exc).replace("pass allow_overload=True", "pass --allow-overload")
                        .replace("allow_overload=True", "--allow-overload")) from None
    return 0


def _sweep(args: argparse.Namespace) -> int:
    from foreco.config import load_toml_config
    from foreco.experiments import sweep

    if getattr(args, "sweep_command", None) == "report":
        from foreco.experiments.sweep_report import write_report

        print(f"report: {write_report(args.results_dir)}")
        return 0
    # --quick with --config: the preset first, then the file's values on top
    preset = sweep.quick_spec() if args.quick else None
    if args.config:
        spec = load_toml_config(sweep.SweepSpec, args.config, base=preset)
    else:
        spec = preset or sweep.SweepSpec()
    overrides = {"test_trajectory": args.test_data, "train_trajectory": args.train_data,
                 "period_s": None if args.period_ms is None else args.period_ms / 1e3,
                 "robot": args.robot}
    overrides = {k: v for k, v in overrides.items() if v is not None}
    if overrides:
        spec = dataclasses.replace(spec, **overrides)
    if args.scheduler and args.dask_workers:
        raise ValueError("give either --scheduler or --dask-workers, not both")
    output_dir = args.output_dir or f"results/sweep-{sweep.spec_hash(spec)}"
    for flag in ("workers", "dask_workers"):
        value = getattr(args, flag, None)
        if value is not None and value < 1:
            raise ValueError(f"'--{flag.replace('_', '-')}' must be >= 1, got {value}")
    from foreco.fileio import check_output_folder

    check_output_folder(output_dir, "--output-dir")      # before any work
    import signal

    # SIGTERM and Ctrl-C stop the sweep cleanly: the exception unwinds through the executor
    # (which cancels the pending cells and terminates its workers) and closes a Dask cluster;
    # the cells already written are kept and a rerun resumes. A second signal during that
    # cleanup is ignored. (SIGKILL cannot be caught: the workers end by themselves then.)
    stopped_by: list[str] = []

    def _stop(signum, _frame) -> None:
        stopped_by.append(signal.Signals(signum).name)
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)
        raise KeyboardInterrupt

    try:
        previous = {sig: signal.signal(sig, _stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    except ValueError:  # not the main thread: leave the signals alone
        previous = {}
    executor = None
    try:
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
    except KeyboardInterrupt:
        name = stopped_by[0] if stopped_by else "SIGINT"
        print(("" if args.no_progress else "\n")  # end the progress bar's line
              + f"foreco sweep: stopped by {name}; finished cells are kept, rerun to resume",
              file=sys.stderr, flush=True)
        return 128 + int(getattr(signal, name, signal.SIGINT))
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    print(f"sweep results: {folder}")
    return 0


def _on_signals(stop) -> None:
    """SIGINT/SIGTERM call ``stop()`` so the process can write its summary and exit 0."""
    import signal

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop())


def _transport_config(args: argparse.Namespace, base=None):
    """--transport and the --zenoh-*/--ros-* flags -> TransportConfig (over ``base``)."""
    import dataclasses

    from foreco.runtime.transport import TransportConfig

    values = {} if base is None else dataclasses.asdict(base)
    flags = {"kind": args.transport, "zenoh_mode": args.zenoh_mode,
             "zenoh_listen": tuple(args.zenoh_listen) if args.zenoh_listen else None,
             "zenoh_connect": tuple(args.zenoh_connect) if args.zenoh_connect else None,
             "ros_input_type": args.ros_input_type,
             "ros_joint_names": tuple(j.strip() for j in args.ros_joints.split(",") if j.strip())
             if args.ros_joints else None}
    values.update({k: v for k, v in flags.items() if v is not None})
    return TransportConfig(**values)


def _address(given: str | None, kind: str, role: str, udp_default: str | None) -> str:
    """The address flag, or the transport's default for ``role``."""
    from foreco.runtime.transport import default_address

    if given:
        return given
    if kind == "udp":
        if udp_default is None:
            raise ValueError(f"'--{'target' if role == 'commands' else 'robot'}' HOST:PORT is "
                             f"required with transport 'udp'")
        return udp_default
    return default_address(kind, role)


def _period_arg(args: argparse.Namespace) -> float | None:
    """--period-ms (or its alias --period-s) in seconds; None: the data's own period."""
    ms = getattr(args, "period_ms", None)
    sec = getattr(args, "period_s", None)
    if ms is not None and sec is not None and abs(ms / 1e3 - sec) > 1e-12:
        raise ValueError(f"'--period-ms' {ms:g} and '--period-s' {sec:g} disagree; give one")
    return ms / 1e3 if ms is not None else sec


def _controller(args: argparse.Namespace) -> int:
    from foreco.runtime.controller import Controller, load_replay
    from foreco.runtime.protocol import load_key

    key = load_key(args.key_file) if args.key_file else None
    robot = None
    if args.robot:
        from foreco.robot import load_robot

        robot = load_robot(args.robot)
    replay = load_replay(args.source, _period_arg(args), args.pauses, robot=robot)
    period = replay.period_s
    forecaster = None
    if args.forecast_steps and not args.model_file:
        raise ValueError("'--forecast-steps' needs '--model-file'")
    if args.model_file:  # checked against the send period even when it forecasts nothing
        from foreco.forecast import check_model_period, load_forecaster

        forecaster = load_forecaster(args.model_file)
        note = check_model_period(forecaster, period, f"model file {args.model_file!r}",
                                  against="the controller's period")
        if note:
            print(f"controller: note: {note}", flush=True)
        if not args.forecast_steps:
            print("controller: note: '--model-file' without '--forecast-steps' piggybacks no "
                  "forecasts", flush=True)
    n = None if args.duration is None else max(1, int(round(args.duration / period)))
    commands = replay.window(args.start, n)
    print(f"controller: {replay.note}; sending commands {args.start}.."
          f"{args.start + len(commands) - 1} every {period * 1e3:.4g} ms", flush=True)
    transport = _transport_config(args)
    target = _address(args.target, transport.kind, "commands", None)
    controller = Controller(commands, target, period, key=key, forecaster=forecaster,
                            forecast_steps=args.forecast_steps, transport=transport)
    import threading

    stop = threading.Event()
    _on_signals(stop.set)
    stats = controller.run(stop=stop)
    print(f"controller: sent {stats.sent} commands to {target} over {transport.kind}")
    return 0


def _link(args: argparse.Namespace) -> int:
    from foreco.runtime.link import Link, LinkConfig

    period = _period_arg(args)
    config = LinkConfig(mode=args.mode, seed=args.seed, n_commands=args.n_commands,
                        period_s=0.02 if period is None else period, burst_len=args.burst_len, n_bursts=args.n_bursts,
                        min_gap=args.min_gap, margin=args.min_gap,
                        p_good_to_bad=args.p_good_to_bad, p_bad_to_good=args.p_bad_to_good,
                        stations=args.stations, p_if=args.p_if, t_if_s=args.t_if_ms / 1e3,
                        queue_size=args.queue_size, trace_file=args.trace)
    transport = _transport_config(args)
    if transport.kind != "udp" and not (args.listen and args.target):
        raise ValueError(f"'--listen' and '--target' are both required with transport "
                         f"{transport.kind!r} (the link relays between two addresses)")
    link = Link(config, target=_address(args.target, transport.kind, "commands", None),
                listen=args.listen or "127.0.0.1:0", transport=transport)
    _on_signals(link.stop)
    print(f"link: {args.mode} at {config.period_s * 1e3:.4g} ms per command, {link.endpoint} -> "
          f"{link.target}", flush=True)
    counts = link.run()
    print(f"link: {counts}")
    return 0


def _policy_arg(text: str | None, model_file: str | None) -> dict | None:
    """``--policy``: ``auto`` (the model file's calibrated policy, which must be there),
    ``plain`` (the paper's rule), or switches as JSON; None: the config's, else the model's."""
    import json

    if not text:
        return None
    if text == "plain":
        return {}
    if text == "auto":
        from foreco.forecast.base import load_forecaster

        if not model_file or load_forecaster(model_file).recovery_policy_ is None:
            raise ValueError(f"'--policy auto' runs the calibrated policy stored in the model "
                             f"file, but {model_file!r} has none (foreco train stores one)"
                             if model_file else "'--policy auto' needs --model-file")
        return None
    try:
        policy = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"'--policy' must be auto, plain or a JSON table, got {text!r}: "
                         f"{exc}") from None
    return policy


def _agent(args: argparse.Namespace) -> int:
    import json

    from foreco.runtime.agent import Agent
    from foreco.runtime.agent_config import load_agent_config

    from foreco.fileio import check_output_file

    if args.duration is not None and not args.duration > 0:
        raise ValueError(f"'--duration' must be > 0 seconds, got {args.duration!r}")
    for flag, path in (("--log-file", args.log_file), ("--summary-file", args.summary_file)):
        if path:
            check_output_file(path, flag)
    policy = _policy_arg(args.policy, args.model_file)
    base = load_agent_config(args.config)
    transport = _transport_config(args, base.transport)
    config = load_agent_config(
        args.config, transport=transport if transport != base.transport else None,
        listen=args.listen, robot=args.robot, status=args.status, telemetry=args.telemetry,
        period_s=args.period_s,
        deadline_s=args.deadline_s, model_file=args.model_file, key_file=args.key_file,
        robot_key_file=args.robot_key_file, policy=policy, log_file=args.log_file,
        summary_file=args.summary_file, idle_timeout_s=args.idle_timeout,
        exit_on_idle=True if args.exit_on_idle else None, freeze_gc=True,
        grow_index=True if args.grow_index else None)
    agent = Agent(config)
    _on_signals(agent.stop)
    if not agent.wait_ready(args.ready_timeout):  # pub/sub: the robot's subscriber
        print(f"agent: no subscriber on {config.robot!r} after {args.ready_timeout:g} s; "
              f"going on", flush=True)
    print(f"agent: {config.transport.kind}, robot {config.robot or '-'}, listening on "
          f"{agent.endpoint}", flush=True)
    summary = agent.run(duration_s=args.duration)
    print(f"agent: {summary['ticks']} ticks, {summary['on_time']} on time, "
          f"{summary['forecast']} forecast, {summary['hold']} hold, {summary['stopped']} stopped; "
          f"{summary['rejected']} datagrams rejected")
    return 0


def _robot(args: argparse.Namespace) -> int:
    from foreco.runtime.protocol import load_key
    from foreco.runtime.robot import RobotEmulator

    from foreco.fileio import check_output_file

    if args.output:     # before the run: a recording must not be lost at its end
        check_output_file(args.output, "--output")
    key = load_key(args.key_file) if args.key_file else None
    transport = _transport_config(args)
    listen = _address(args.listen, transport.kind, "executed", "127.0.0.1:0")
    # the joint states are written as they are recorded (at most the last second lost to a
    # crash or SIGKILL) and completed atomically however the run ends
    robot = RobotEmulator(listen, key=key, idle_timeout_s=args.idle_timeout, transport=transport,
                          output=args.output or None)
    _on_signals(robot.stop)
    print(f"robot: {transport.kind}, listening on {robot.endpoint}", flush=True)
    record = robot.run(duration_s=args.duration)
    print(f"robot: {len(record['t_s'])} periods recorded, {record['received']} commands")
    return 0


def _live(args: argparse.Namespace) -> int:
    import json

    from foreco.fileio import check_output_folder
    from foreco.runtime.live import LiveConfig, run_live

    check_output_folder(args.output_dir, "--output-dir")

    config = LiveConfig(duration_s=args.duration, seed=args.seed,
                        scenarios=tuple(s for s in args.scenarios.split(",") if s),
                        source=args.source, start=args.start, model_file=args.model_file,
                        policy=(None if args.policy == "auto" else
                                _policy_arg(args.policy, args.model_file)),
                        output_dir=args.output_dir, figure=not args.no_figure,
                        transport=args.transport, period_s=_period_arg(args),
                        pauses=args.pauses, robot=args.robot)
    data = run_live(config)  # checks everything, then writes into a new live-* folder
    print(f"live: results in {data['run_dir']}")
    return 0


def _add_transport_args(parser: argparse.ArgumentParser, default: str | None = "udp") -> None:
    group = parser.add_argument_group("transport")
    group.add_argument("--transport", default=default, choices=("udp", "zenoh", "ros1"),
                       help="udp (default), zenoh (the zenoh extra) or ros1 (rospy)")
    group.add_argument("--zenoh-listen", action="append", metavar="ENDPOINT",
                       help="zenoh: accept peers here, e.g. tcp/127.0.0.1:7447 (repeatable)")
    group.add_argument("--zenoh-connect", action="append", metavar="ENDPOINT",
                       help="zenoh: dial this peer or router (repeatable)")
    group.add_argument("--zenoh-mode", choices=("peer", "client"),
                       help="zenoh: peer (default, no router) or client (via --zenoh-connect)")
    group.add_argument("--ros-joints", help="ros1: joint names, comma separated (default "
                                            "joint_1..joint_6, the Niryo One's)")
    group.add_argument("--ros-input-type", choices=("JointState", "JointTrajectory"),
                       help="ros1: message type of the operator's commands (JointState)")


class _DefaultsFormatter(argparse.HelpFormatter):
    """``--help`` shows each option's default, unless it is unset or the help already says it."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if (default is None or default is False or default is argparse.SUPPRESS
                or "default" in text or "%(default)" in text or not action.option_strings):
            return text
        return f"{text} (default: %(default)s)"


class _Parser(argparse.ArgumentParser):
    """An argument parser (and, through add_subparsers, every sub-parser) whose help shows
    the defaults."""

    def __init__(self, *args, **kwargs) -> None:  # noqa: ANN002, ANN003
        kwargs.setdefault("formatter_class", _DefaultsFormatter)
        super().__init__(*args, **kwargs)


def build_parser() -> argparse.ArgumentParser:
    """The ``foreco`` argument parser."""
    from foreco import __version__

    parser = _Parser(prog="foreco", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"foreco {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    demo = sub.add_parser("demo", help="run the main job on the built-in data and write a report")
    demo.add_argument("--config", type=Path, help="TOML file overriding DemoConfig fields")
    demo.add_argument("--quick", action="store_true", help="small preset (seconds, for smoke tests)")
    demo.add_argument("--seed", type=int, help="seed for data, origins and runs")
    demo.add_argument("--data", help="run the paper's experiment on this recording (file or "
                                     "LeRobot folder) instead of the synthetic operators")
    demo.add_argument("--robot", help="niryo_one | piper | PATH.urdf (with --data)")
    demo.add_argument("--period-ms", type=float, help="with --data: resample the recording to "
                                                      "this period (default: its own)")
    demo.add_argument("--pauses", choices=("split", "hold"),
                      help="with --data: pauses split the recording (default) or are held")
    demo.add_argument("--output-dir", help="where results/<timestamp>/ goes (default: results)")
    demo.add_argument("--no-progress", action="store_true", help="hide progress bars")
    demo.set_defaults(func=_demo)

    ev = sub.add_parser("evaluate", help="your own recording: split by segment, train every "
                                         "forecaster, controlled bursts and 802.11 levels, "
                                         "report, recommended model file")
    ev.add_argument("data", help="recording: a file (.csv, Niryo log, .npz, .parquet) or a "
                                 "LeRobot v3.0 dataset folder")
    ev.add_argument("--period-ms", type=float, help="resample every segment to this period "
                                                    "(default: the data's own; a .npy, which "
                                                    "has none, is read at it)")
    ev.add_argument("--pauses", choices=("split", "hold"),
                    help="pauses split the recording (split, default) or are filled with "
                         "the held pose (hold)")
    ev.add_argument("--robot", help="niryo_one | piper | PATH.urdf (default niryo_one)")
    ev.add_argument("--alpha", type=float, help="share of commands (whole segments) that "
                                                "trains (0.8)")
    ev.add_argument("--config", type=Path, help="TOML file setting EvaluateConfig fields")
    ev.add_argument("--quick", action="store_true",
                    help="small preset (seconds; a first look, not a deployment decision)")
    ev.add_argument("--sweep", action="store_true", help="also run the interference sweep "
                                                         "on the test segments")
    ev.add_argument("--seed", type=int, help="seed of the runs, origins and delay draws (0)")
    ev.add_argument("--output-dir", help="where evaluate-<timestamp>/ goes (default: results)")
    ev.add_argument("--no-progress", action="store_true", help="hide progress bars")
    ev.set_defaults(func=_evaluate)

    data = sub.add_parser("data", help="inspect or generate trajectories").add_subparsers(
        dest="data_command", required=True)
    check = data.add_parser("check", help="print the quality report of a recording: "
                                          "segments, time, envelope, limits, VAR lag order")
    check.add_argument("file", help="recording: a file (.csv, .npz, .npy, .parquet, Niryo log), "
                                    "a LeRobot v3.0 dataset folder, or "
                                    "synthetic:PROFILE[:N[:SEED]]")
    check.add_argument("--max-lags", type=int, default=20, help="largest R for AIC/BIC (20)")
    check.add_argument("--period-ms", type=float, help="resample every segment to this period "
                                                       "first (default: the data's own; a .npy, "
                                                       "which has none, is read at it)")
    check.add_argument("--pauses", default="split", choices=("split", "hold"),
                       help="pauses split the recording into segments (default) or are "
                            "filled with the held pose")
    check.add_argument("--robot", help="niryo_one | piper | PATH.urdf: compare the recording "
                                       "(through the robot's joint map) with its limits "
                                       "(default: niryo_one for joints joint_1..joint_6, "
                                       "else none)")
    check.add_argument("--acceleration", type=float,
                       help="acceleration limit to compare with, rad/s^2 (default: the limits "
                            "policy's, JointLimits.from_robot)")
    check.set_defaults(func=_data_check)
    gen = data.add_parser("generate", help="write a synthetic operator to a file")
    gen.add_argument("--profile", default="experienced", help="experienced | inexperienced")
    gen.add_argument("--n-commands", type=int, default=187_109, help="commands to generate")
    gen.add_argument("--period-s", type=float, default=0.02, help="Omega [s]")
    gen.add_argument("--seed", type=int, default=0, help="generator seed")
    gen.add_argument("-o", "--output", required=True, help=".npz, .csv or .parquet")
    gen.set_defaults(func=_data_generate)
    bag = data.add_parser("import-bag", help="convert a JointState/JointTrajectory topic of a "
                                             "ROS 1 or ROS 2 bag to a trajectory file")
    bag.add_argument("bag", help="ROS 1 .bag, ROS 2 bag folder, or .db3/.mcap file")
    bag.add_argument("--topic", required=True, help="topic to read, e.g. /joint_states")
    bag.add_argument("--joints", help="comma list of joints to keep, in order (default: all, "
                                      "in the first message's order)")
    bag.add_argument("--period-s", type=float, help="resample to this period (default: the "
                                                    "bag's median interval)")
    bag.add_argument("--max-gap-periods", type=float, default=5.0,
                     help="split where samples are more than this many bag periods "
                          "apart (5)")
    bag.add_argument("--all-segments", action="store_true",
                     help="deprecated: write each segment to its own OUT-000.EXT, OUT-001.EXT, "
                          "... (default: every segment into OUT, with a 'segment' column)")
    bag.add_argument("-o", "--output", required=True, help=".parquet, .npz or .csv")
    bag.set_defaults(func=_data_import_bag)
    lerobot = data.add_parser("import-lerobot", help="convert every episode of a LeRobot v3.0 "
                                                     "dataset folder into one recording file")
    lerobot.add_argument("dataset", help="dataset folder (meta/info.json, data/chunk-*/...)")
    lerobot.add_argument("--columns", default="observation.state",
                         help="feature(s) holding the joints, comma list (default "
                              "observation.state)")
    lerobot.add_argument("--joints", help="comma list of joint columns, in order (default: every "
                                          "name of the feature without 'gripper')")
    lerobot.add_argument("--units", choices=("deg", "rad"),
                         help="unit of the joint values (default: info.json, else from the "
                              "range: any |value| > 2 pi is degrees)")
    lerobot.add_argument("--gripper", help="gripper column, or 'none' (default: the name with "
                                           "'gripper')")
    lerobot.add_argument("--period-ms", type=float, help="resample every episode to this period "
                                                         "(default: 1000 / fps)")
    lerobot.add_argument("-o", "--output", required=True, help=".parquet, .npz or .csv")
    lerobot.set_defaults(func=_data_import_lerobot)

    train = sub.add_parser("train", help="fit a forecaster and save it to .npz")
    train.add_argument("data", help="trajectory file, LeRobot dataset folder or "
                                    "synthetic:PROFILE[:N[:SEED]]; every segment is used")
    train.add_argument("--model", default="var", help="registered forecaster name (var)")
    train.add_argument("--lags", type=int, default=20, help="history length R (20)")
    train.add_argument("--robot", help="map the recording onto this robot's joints first "
                                         "(niryo_one | piper | PATH.urdf; default: as recorded)")
    train.add_argument("--alpha", type=float, default=1.0,
                       help="train on the first segments holding this fraction of the "
                            "commands (split by segment; one segment: inside it; 1.0 = all)")
    train.add_argument("--period-ms", type=float,
                       help="resample every segment to this period first (default: the data's "
                            "own; a .npy, which has none, is read at it; the model file "
                            "records the period it was trained at)")
    train.add_argument("--pauses", default="split", choices=("split", "hold"),
                       help="pauses split the recording into segments (default) or are "
                            "filled with the held pose")
    train.add_argument("--accept-outside-limits", action="store_true",
                       help="with --robot: train on data outside the robot's joint limits "
                            "(refused by default: usually a wrong joint map or unit)")
    train.add_argument("--no-calibrate", action="store_true",
                       help="do not store a calibrated 'auto' recovery policy in the model file "
                            "(by default one is calibrated on the last 20 %% of the training "
                            "data and 'foreco agent' runs it)")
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
    channel.add_argument("--service", choices=("exact", "hexp"), default="exact",
                         help="AP service law: exact (backoff counters drawn) or hexp (the paper's)")
    channel.add_argument("--allow-overload", action="store_true",
                         help="offered load above capacity: the saturated solution instead of "
                              "an error")
    channel.add_argument("--n-commands", type=int, default=50_000, help="commands to sample")
    channel.add_argument("--seed", type=int, default=0, help="seed of the delay draw")
    channel.add_argument("-o", "--output-dir", help="folder for channel.json / channel.png")
    channel.add_argument("--no-figure", action="store_true")
    channel.add_argument("--trace", help="summarise a recorded send/receive CSV trace instead")
    channel.add_argument("--trace-unit", default="s", help="time unit of the trace: s|ms|us|ns")
    channel.add_argument("--backend", default="model",
                         help="model (default: the analytical model + AP queue) | ns3 (simulate "
                              "the scenario in ns-3: pip install 'foreco[ns3]')")
    channel.add_argument("--ns3-mode", help="ns3 backend: forced (always back off, as the model; "
                                            "default) | stock (ns-3's own DCF)")
    channel.add_argument("--duration-s", type=float,
                         help="ns3 backend: simulated seconds (default 10, warm-up 0.5 s)")
    channel.add_argument("--trace-out", help="ns3 backend: write station 0's send/receive CSV "
                                             "trace here (+ FILE.json with the scenario)")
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
    sweep.add_argument("--test-data", help="test recording (file or LeRobot folder; every "
                                           "segment, at its period): sweep.test_trajectory")
    sweep.add_argument("--train-data", help="training recording (its first alpha share): "
                                            "sweep.train_trajectory")
    sweep.add_argument("--period-ms", type=float, help="resample the recordings to this "
                                                       "period (default: the data's own)")
    sweep.add_argument("--robot", help="niryo_one (default) | piper | PATH.urdf: the arm the "
                                       "recordings drive (joint map, kinematics, limits)")
    sweep.set_defaults(func=_sweep)
    sweep_sub = sweep.add_subparsers(dest="sweep_command")
    sweep_report = sweep_sub.add_parser("report", help="redraw figure and report.md from the "
                                                       "Parquet of a results folder")
    sweep_report.add_argument("results_dir", type=Path)
    sweep_report.set_defaults(func=_sweep)

    ctl = sub.add_parser("controller", help="replay a trajectory as joint commands (UDP, Zenoh "
                                            "or ROS 1 JointState)")
    ctl.add_argument("--target", help="the link's or agent's HOST:PORT (udp), key expression "
                                      "(zenoh) or topic (ros1)")
    ctl.add_argument("--source", default="inexperienced",
                     help="inexperienced | experienced | synthetic:PROFILE:N:SEED | a recording "
                          "(file or LeRobot folder; every segment, in order, 1 s held at joins)")
    ctl.add_argument("--start", type=int, default=0, help="first command to replay")
    ctl.add_argument("--duration", type=float, help="seconds to send (default: all)")
    ctl.add_argument("--period-ms", type=float, help="resample the source to this period "
                                                     "(default: the source's own; 20 ms built-in)")
    ctl.add_argument("--period-s", type=float, help="the same in seconds (alias)")
    ctl.add_argument("--pauses", default="split", choices=("split", "hold"),
                     help="a recording's pauses: split into segments (default) or filled with "
                          "the held pose")
    ctl.add_argument("--robot", help="niryo_one | piper | PATH.urdf: map the recording into this "
                                     "arm's joints (its joint map) before sending (default: "
                                     "send the recording's columns as they are)")
    ctl.add_argument("--key-file", help="HMAC key file (authenticate every command)")
    ctl.add_argument("--model-file", help="forecaster for piggybacked forecasts (refused if "
                                          "trained at another period than the one sent)")
    ctl.add_argument("--forecast-steps", type=int, default=0, help="piggybacked steps k")
    _add_transport_args(ctl)
    ctl.set_defaults(func=_controller)

    lnk = sub.add_parser("link", help="proxy impairing commands with a seeded channel")
    lnk.add_argument("--listen", help="where the controller sends (default 127.0.0.1:0 on udp)")
    lnk.add_argument("--target", help="the agent's address")
    lnk.add_argument("--mode", default="perfect", help="perfect | bursts | gilbert | wifi | trace")
    lnk.add_argument("--seed", type=int, default=0, help="seed of the loss process")
    lnk.add_argument("--n-commands", type=int, default=1500, help="commands the model covers")
    lnk.add_argument("--period-ms", type=float, help="the commands' period, which the channel "
                                                     "model runs at (20; match the controller's)")
    lnk.add_argument("--period-s", type=float, help="the same in seconds (alias)")
    lnk.add_argument("--burst-len", type=int, default=10, help="bursts: K consecutive losses")
    lnk.add_argument("--n-bursts", type=int, default=5, help="bursts of the bursts mode")
    lnk.add_argument("--min-gap", type=int, default=25, help="bursts: delivered commands between")
    lnk.add_argument("--p-good-to-bad", type=float, default=0.01,
                     help="Gilbert-Elliott: probability of entering the bad state")
    lnk.add_argument("--p-bad-to-good", type=float, default=0.1,
                     help="Gilbert-Elliott: probability of leaving the bad state")
    lnk.add_argument("--stations", type=int, default=25, help="wifi: robots on the channel")
    lnk.add_argument("--p-if", type=float, default=0.3, help="wifi: interferer activity")
    lnk.add_argument("--t-if-ms", type=float, default=10.0, help="wifi: interferer window [ms]")
    lnk.add_argument("--queue-size", type=int, default=10, help="wifi: AP queue Q")
    lnk.add_argument("--trace", help="trace: recorded delay trace CSV")
    _add_transport_args(lnk)
    lnk.set_defaults(func=_link)

    agt = sub.add_parser("agent", help="the FoReCo agent between the network and the robot")
    agt.add_argument("--config", type=Path, help="TOML file with an [agent] table")
    agt.add_argument("--listen", help="commands in: HOST:PORT to bind (udp, default "
                                      "127.0.0.1:0), key expression (zenoh, default "
                                      "foreco/robot0/cmd) or topic (ros1, default /foreco/cmd)")
    agt.add_argument("--robot", help="executed commands out: HOST:PORT, key expression or topic "
                                     "(e.g. /niryo_one_follow_joint_trajectory_controller/command)")
    agt.add_argument("--status", help="publish each tick's status here")
    agt.add_argument("--telemetry", help="publish a JSON telemetry line here every second")
    agt.add_argument("--period-s", type=float,
                     help="Omega [s] (default: the period the model file was trained at, else "
                          "0.02); a model trained at another period is refused")
    agt.add_argument("--deadline-s", type=float, help="default: one period")
    agt.add_argument("--model-file", help="forecaster saved by 'foreco train' (default: Hold, "
                                          "the stock robot)")
    agt.add_argument("--key-file", help="HMAC key file: authentication required")
    agt.add_argument("--robot-key-file", help="key tagging the datagrams to the robot")
    agt.add_argument("--policy", help="auto (default when the model file stores a calibrated "
                                      "policy), plain (the paper's rule), or switches as JSON, "
                                      "e.g. '{\"fade\": {\"after\": 10}}'")
    agt.add_argument("--log-file", help="tick log (CSV)")
    agt.add_argument("--summary-file", help="telemetry summary (JSON, written at exit)")
    agt.add_argument("--idle-timeout", type=float, help="end the session after this silence [s]")
    agt.add_argument("--exit-on-idle", action="store_true", help="exit when the session ends")
    agt.add_argument("--grow-index", action="store_true",
                     help="MotionMatch model: add each session's on-time commands to its index "
                          "for the next session (docs/runtime.md)")
    agt.add_argument("--duration", type=float, help="exit after this many seconds")
    agt.add_argument("--ready-timeout", type=float, default=2.0,
                     help="zenoh/ros1: wait this long for the robot's subscriber at start (2)")
    _add_transport_args(agt, default=None)
    agt.set_defaults(func=_agent)

    rbt = sub.add_parser("robot", help="emulated Niryo One: servo model, joint states recorded")
    rbt.add_argument("--listen", help="executed commands in (default: 127.0.0.1:0 on udp, "
                                      "foreco/robot0/exec on zenoh, the Niryo One's trajectory "
                                      "command topic on ros1)")
    rbt.add_argument("--key-file", help="key the agent tags its datagrams with")
    rbt.add_argument("--idle-timeout", type=float, default=2.0)
    rbt.add_argument("--duration", type=float)
    rbt.add_argument("-o", "--output", help="joint states file (.npz or .csv), written as they "
                                            "are recorded (a crash loses at most the last "
                                            "second) and completed atomically at the end")
    _add_transport_args(rbt)
    rbt.set_defaults(func=_robot)

    live = sub.add_parser("live", help="controller, link, agent and robot on 127.0.0.1, "
                                       "without and with FoReCo; report + figure")
    live.add_argument("--duration", type=float, default=30.0, help="seconds per run (30)")
    live.add_argument("--scenarios", default="bursts5,bursts10,bursts25,jammer",
                      help="comma list of burstsK, jammer, gilbert, perfect")
    live.add_argument("--seed", type=int, default=0)
    live.add_argument("--source", default="inexperienced",
                      help="operator to replay: inexperienced | synthetic:PROFILE:N:SEED | a "
                           "recording (file or LeRobot folder), at its own period")
    live.add_argument("--start", type=int, default=0)
    live.add_argument("--period-ms", type=float, help="resample the source to this period "
                                                      "(default: the source's own)")
    live.add_argument("--pauses", default="split", choices=("split", "hold"),
                      help="a recording's pauses: split into segments replayed in order with "
                           "1 s held at each join (default), or filled with the held pose")
    live.add_argument("--model-file", help="FoReCo model (default: VAR(5) on the experienced operator)")
    live.add_argument("--robot", default="niryo_one",
                      help="the arm: niryo_one (default) | piper | PATH.urdf; its joint map maps "
                           "the recording, its kinematics score the runs, its URDF limits "
                           "widened to the recording bound the agent")
    live.add_argument("--policy", help="FoReCo's policy: auto (default: calibrated with its VAR), "
                                       "plain, or switches as JSON")
    live.add_argument("--output-dir", default="results",
                      help="parent folder: each run writes into a new "
                           "OUTPUT_DIR/live-YYYYmmdd-HHMMSS[-N]")
    live.add_argument("--no-figure", action="store_true")
    live.add_argument("--transport", default="udp", choices=("udp", "zenoh", "ros1"),
                      help="what the four components talk over (ros1: needs ROS_MASTER_URI)")
    live.set_defaults(func=_live)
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
    except (IsADirectoryError, NotADirectoryError, PermissionError) as exc:
        # a path the checks before the work did not cover: one line, naming the file
        print(f"foreco: error: {exc.strerror or exc}: {exc.filename!r}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
