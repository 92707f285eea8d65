"""``foreco channel``: one 802.11 scenario, its retransmission law, delays and a figure
(the paper's "impact of wireless interference, retransmissions and factory devices")."""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from foreco.errors import ConfigError
from foreco.fileio import atomic_write_text


@dataclass(frozen=True)
class ChannelScenario:
    """One channel scenario: the 802.11 model, the AP queue and the robot's deadline."""

    profile: str = "802.11g"
    n_stations: int = 25
    p_if: float = 0.3
    t_if_s: float = 0.010
    load: float = 1.0
    period_s: float = 0.02
    queue_size: int = 10
    transport_delay_s: float = 0.0
    deadline_s: float | None = None  # None: one period (tau = 0)
    shared_queue: bool = False
    n_commands: int = 50_000
    seed: int = 0
    #: offered load above capacity: the saturated solution instead of a CapacityError
    allow_overload: bool = False
    #: the AP's service-time law: "exact" (backoff counters drawn) or "hexp" (the paper's)
    service: str = "exact"

    def __post_init__(self) -> None:
        for name in ("t_if_s", "period_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (math.isfinite(float(value)) and value > 0):
                raise ConfigError(f"'{name}' must be a finite number > 0, got {value!r}")
        if self.deadline_s is not None and (
                isinstance(self.deadline_s, bool)
                or not (math.isfinite(float(self.deadline_s)) and self.deadline_s >= 0)):
            raise ConfigError(f"'deadline_s' must be a finite number >= 0 or unset, got "
                              f"{self.deadline_s!r}")
        if self.service not in ("exact", "hexp"):
            raise ConfigError(f"'service' must be 'exact' or 'hexp', got {self.service!r}")
        if not isinstance(self.n_commands, int) or self.n_commands < 1:
            raise ConfigError(f"'n_commands' must be an int >= 1, got {self.n_commands!r}")

    @property
    def deadline(self) -> float:
        """The deadline in seconds (one period when not given)."""
        return self.period_s if self.deadline_s is None else float(self.deadline_s)


def t_if_slots(scenario: ChannelScenario) -> int:
    """The interferer's window in backoff slots of the scenario's profile (at least 1)."""
    from foreco.channel.profiles import get_profile

    return max(1, int(round(scenario.t_if_s / get_profile(scenario.profile).slot_s)))


def analyse_channel(scenario: ChannelScenario) -> dict[str, Any]:
    """Solve the model, sample the delays of ``n_commands`` commands, summarise them."""
    from foreco.channel import command_delays, ieee80211_model

    model = ieee80211_model(scenario.profile, scenario.n_stations, scenario.p_if,
                            t_if_slots(scenario), scenario.load, scenario.period_s,
                            allow_overload=scenario.allow_overload)
    rng = np.random.default_rng(scenario.seed)
    delays = command_delays(model, scenario.n_commands, scenario.period_s, scenario.queue_size,
                            scenario.transport_delay_s, rng, shared_queue=scenario.shared_queue,
                            n_stations=scenario.n_stations, service=scenario.service)
    return {"model": model, **delay_statistics(delays, scenario.deadline)}


def delay_statistics(delays: np.ndarray, deadline_s: float) -> dict[str, Any]:
    """Loss, on-time fraction and percentiles of delivered delays (any delay source)."""
    delivered = delays[np.isfinite(delays)]
    percentiles = {f"p{str(p).replace('.', '_')}_ms":
                   float(np.percentile(delivered, p) * 1e3) if delivered.size else None
                   for p in (50, 90, 99, 99.9)}
    return {
        "delays_s": delays,
        "lost_fraction": float(np.mean(np.isinf(delays))),
        "on_time_fraction": float(np.mean(delays <= deadline_s)),
        "mean_delivered_ms": float(delivered.mean() * 1e3) if delivered.size else None,
        **percentiles,
    }


def summary_text(scenario: ChannelScenario, result: dict[str, Any]) -> str:
    """The printed report: the model's table, then the delays of the queue."""
    queue = "shared by all robots" if scenario.shared_queue else "one robot"
    heading = (f"AP queue (Q = {scenario.queue_size}, {queue}, service {scenario.service}), "
               f"{scenario.n_commands} commands "
               f"every {scenario.period_s * 1e3:g} ms, seed {scenario.seed}:")
    return "\n".join([result["model"].to_text(), "", heading,
                      delay_text(result, scenario.deadline)])


def delay_text(result: dict[str, Any], deadline_s: float) -> str:
    """Loss, on-time fraction and delivered-delay percentiles as text."""
    lines = [f"  lost                               {result['lost_fraction']:.4%}",
             f"  on time (delay <= {deadline_s * 1e3:g} ms)      {result['on_time_fraction']:.4%}"]
    if result["mean_delivered_ms"] is not None:
        lines.append("  delivered delay  mean {mean_delivered_ms:.3f} ms, p50 {p50_ms:.3f}, "
                     "p90 {p90_ms:.3f}, p99 {p99_ms:.3f}, p99.9 {p99_9_ms:.3f} ms".format(**result))
    return "\n".join(lines)


def run_trace_report(path: str | Path, deadline_s: float | None = None, time_unit: str = "s",
                     out=None) -> dict[str, Any]:
    """``foreco channel --trace FILE``: the same delay summary for a recorded trace."""
    from foreco.channel.trace import load_delay_trace

    out = sys.stdout if out is None else out
    trace = load_delay_trace(path, time_unit=time_unit)
    deadline = trace.period_s if deadline_s is None else deadline_s
    result = delay_statistics(trace.delays_s, deadline)
    print(f"trace {trace.source}: {trace.delays_s.size} packets every "
          f"{trace.period_s * 1e3:g} ms (median)", file=out)
    print(delay_text(result, deadline), file=out)
    return result


def run_channel_report(scenario: ChannelScenario, output_dir: str | Path | None = None,
                       figure: bool = True, out=None) -> Path:
    """Analyse ``scenario``, print the summary, write ``channel.json`` (and ``channel.png``)."""
    import importlib.util

    from foreco.config import config_to_dict
    from foreco.experiments.demo import provenance

    from foreco.channel.ieee80211 import MODEL_REVISION

    out = sys.stdout if out is None else out
    result = analyse_channel(scenario)
    text = summary_text(scenario, result)
    folder = Path(output_dir) if output_dir else Path("results") / (
        "channel-" + datetime.now().strftime("%Y%m%d-%H%M%S"))
    model = result["model"]
    payload = {**provenance(scenario), "scenario": config_to_dict(scenario),
               "a": model.a.tolist(), "mean_delay_s": model.mean_delay_s.tolist(),
               "loss_probability": float(model.loss_probability),
               "model_revision": MODEL_REVISION, "crossing": model.crossing,
               "burst_ramp": model.burst_ramp,
               **{k: v for k, v in result.items() if k not in ("model", "delays_s")}}
    atomic_write_text(folder / "channel.json", json.dumps(payload, indent=1))
    print(text, file=out)
    if figure and importlib.util.find_spec("matplotlib") is not None:
        from foreco.experiments.plots import plot_channel

        caption = f"foreco {payload['foreco_version']}, seed {scenario.seed}, config {payload['config_hash']}"
        path = plot_channel(model, result["delays_s"], scenario.deadline, folder / "channel.png",
                            caption, service=scenario.service)
        print(f"figure: {path}", file=out)
    elif figure:
        print("note: matplotlib is not installed, no figure (pip install 'foreco[plot]')", file=out)
    print(f"results: {folder / 'channel.json'}", file=out)
    return folder


def run_ns3_report(args: Any, out=None) -> Any:
    """``foreco channel --backend ns3``: the scenario simulated in ns-3 (every flag checked
    before ns-3 is imported), the delay summary of all stations' frames, ns-3's per-attempt
    failure and a_j, and station 0's trace with ``--trace-out``."""
    from foreco.channel.ns3_backend import check_ns3_args, ns3_available, run_ns3, write_trace
    from foreco.fileio import check_output_file

    out = sys.stdout if out is None else out
    mode = args.ns3_mode or "forced"
    if mode not in ("forced", "stock"):
        raise ConfigError(f"'--ns3-mode' must be 'forced' or 'stock', got {mode!r}")
    for flag, value, default in (("--load", args.load, 1.0),
                                 ("--shared-queue", args.shared_queue, False),
                                 ("--allow-overload", args.allow_overload, False)):
        if value != default:
            raise ConfigError(f"'{flag}' is not simulated by '--backend ns3'")
    duration = 10.0 if args.duration_s is None else args.duration_s
    flags = {"profile": "--profile", "n_stations": "--stations", "p_if": "--p-if",
             "t_if_s": "--t-if-ms", "duration_s": "--duration-s", "period_s": "--period-ms",
             "queue_size": "--queue-size", "transport_delay_s": "--transport-ms",
             "seed": "--seed", "deadline_s": "--deadline-ms"}
    kwargs = dict(profile=args.profile, n_stations=args.stations, p_if=args.p_if,
                  t_if_s=args.t_if_ms / 1e3, duration_s=duration, period_s=args.period_ms / 1e3,
                  queue_size=args.queue_size, transport_delay_s=args.transport_ms / 1e3,
                  mode=mode, seed=args.seed,
                  deadline_s=None if args.deadline_ms is None else args.deadline_ms / 1e3)
    try:
        check_ns3_args(**kwargs)
    except ConfigError as exc:   # name the flag, not the keyword
        text = str(exc)
        for name, flag in flags.items():
            text = text.replace(f"'{name}'", f"'{flag}'")
        raise ConfigError(text) from None
    if args.trace_out:
        check_output_file(args.trace_out, "--trace-out")
    ok, why = ns3_available()
    if not ok:
        raise ConfigError(f"'--backend ns3': {why}")
    result = run_ns3(**kwargs)
    stats = delay_statistics(result.delay_s, result.deadline_s)
    print(result.to_text(), file=out)
    print(f"\ndelays of all {result.n_stations} stations' frames ({result.n_frames} frames, "
          f"Q = {result.queue_size}, D = {result.transport_delay_s * 1e3:g} ms), "
          f"{result.wall_s:.1f} s of ns-3:", file=out)
    print(delay_text(stats, result.deadline_s), file=out)
    if args.trace_out:
        path = write_trace(result, args.trace_out, station=0)
        print(f"trace (station 0): {path} (+ {path}.json)", file=out)
    return result
