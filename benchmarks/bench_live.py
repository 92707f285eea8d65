"""Live agents under load: N controller/agent pairs at 50 Hz, and one agent at 500 Hz.

Each pair is its own process (an agent in the main thread, its controller in a second thread),
talking UDP on 127.0.0.1, with the stock Hold model (``--model-file`` for another). Each agent
ticks once per period on its drift-free schedule; the numbers are its own:

- *agent deadline misses*: ticks that ran more than one period after their slot time (the
  robot would have missed a period because of the agent, whatever the network did);
- *tick lateness* p50 / p99 / max (microseconds) pooled over every tick of every agent: how
  late after its slot time each tick started (the agent's jitter).

The counts must add up: every tick has exactly one status (on time, forecast, hold, stopped,
rejoin), and every agent must have ticked and received commands: the benchmark exits 1
otherwise. Run: ``python benchmarks/bench_live.py`` (25 pairs, 60 s each); ``--duration`` and
``--pairs`` shorten it; ``--json PATH`` writes the results with config, platform and version.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402

import numpy as np  # noqa: E402

STATUSES = ("on_time", "forecast", "hold", "stopped", "rejoin")


def worker(period_s: float, duration_s: float, model_file: str | None) -> dict:
    """One controller/agent pair in this process; returns the agent's numbers."""
    from foreco.data import synthetic_operator
    from foreco.runtime.agent import Agent
    from foreco.runtime.agent_config import AgentConfig
    from foreco.runtime.controller import Controller

    n = max(1, int(round(duration_s / period_s)))
    q = synthetic_operator("inexperienced", n_commands=n + 10, period_s=period_s, seed=1).q[:n]
    agent = Agent(AgentConfig(period_s=period_s, model_file=model_file, idle_timeout_s=0.3,
                              exit_on_idle=True))
    controller = Controller(q, agent.address, period_s=period_s)
    sender = threading.Thread(target=controller.run, kwargs={"start_delay_s": 0.5})
    sender.start()
    summary = agent.run(duration_s=duration_s + 5.0)
    sender.join()
    return {"summary": {k: summary[k] for k in ("ticks", "agent_deadline_misses", "received",
                                                "accepted", "rejected", *STATUSES)},
            "sent": controller.stats.sent,
            "lateness_ns": [int(x) for x in agent.lateness_ns]}


def run_group(pairs: int, period_s: float, duration_s: float, model_file: str | None) -> dict:
    """``pairs`` worker processes at once; pooled numbers."""
    cmd = [sys.executable, os.path.abspath(__file__), "--worker", "--period-s", str(period_s),
           "--duration", str(duration_s)] + (["--model-file", model_file] if model_file else [])
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True) for _ in range(pairs)]
    results = []
    for proc in procs:
        out, _ = proc.communicate(timeout=duration_s + 120)
        if proc.returncode:
            raise RuntimeError(f"worker failed with exit code {proc.returncode}")
        results.append(json.loads(out.strip().splitlines()[-1]))
    lateness = np.concatenate([np.asarray(r["lateness_ns"], dtype=np.float64) for r in results])
    ticks = sum(r["summary"]["ticks"] for r in results)
    accounted = sum(r["summary"][s] for r in results for s in STATUSES)
    p50, p99 = (np.percentile(lateness, [50, 99]) / 1e3) if lateness.size else (np.nan, np.nan)
    return {"pairs": pairs, "period_s": period_s, "duration_s": duration_s, "ticks": ticks,
            "accounted": accounted, "sent": sum(r["sent"] for r in results),
            "on_time": sum(r["summary"]["on_time"] for r in results),
            "agent_deadline_misses": sum(r["summary"]["agent_deadline_misses"] for r in results),
            "lateness_p50_us": float(p50), "lateness_p99_us": float(p99),
            "lateness_max_us": float(lateness.max() / 1e3) if lateness.size else None,
            "per_agent_ticks": [r["summary"]["ticks"] for r in results]}


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=25)
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--period-s", type=float, default=0.02)
    parser.add_argument("--fast-period-s", type=float, default=0.002, help="single fast agent")
    parser.add_argument("--model-file")
    parser.add_argument("--json", help="write the results here")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(args.period_s, args.duration, args.model_file)))
        return {}
    from foreco import __version__

    groups = [run_group(args.pairs, args.period_s, args.duration, args.model_file),
              run_group(1, args.fast_period_s, args.duration, args.model_file)]
    print(f"foreco {__version__}, Python {platform.python_version()}, {platform.machine()}, "
          f"{os.cpu_count()} CPUs, model {args.model_file or 'Hold'}, {args.duration:g} s per agent")
    print(f"{'pairs':>5} {'rate':>7} {'ticks':>7} {'accounted':>9} {'on time':>7} "
          f"{'agent misses':>12} {'p50 us':>8} {'p99 us':>8} {'max us':>8}")
    for g in groups:
        print(f"{g['pairs']:>5} {1 / g['period_s']:>5.0f}Hz {g['ticks']:>7} {g['accounted']:>9} "
              f"{g['on_time']:>7} {g['agent_deadline_misses']:>12} {g['lateness_p50_us']:>8.0f} "
              f"{g['lateness_p99_us']:>8.0f} {g['lateness_max_us']:>8.0f}")
    slow, fast = groups
    print(f"p99 tick lateness as a share of the period: {slow['lateness_p99_us'] / (slow['period_s'] * 1e4):.2f} % "
          f"at {1 / slow['period_s']:.0f} Hz x {slow['pairs']}, "
          f"{fast['lateness_p99_us'] / (fast['period_s'] * 1e4):.2f} % at {1 / fast['period_s']:.0f} Hz")
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # also when imported
    from timing import Checks

    check = Checks("bench_live")
    for g in groups:
        rate = f"{g['pairs']} x {1 / g['period_s']:.0f} Hz"
        check(g["ticks"] == g["accounted"] > 0,
              f"{rate}: every tick has one status ({g['accounted']} of {g['ticks']})")
        check(g["sent"] > 0 and 0 < g["on_time"] <= g["sent"] and min(g["per_agent_ticks"]) > 0,
              f"{rate}: every agent ticked and executed commands on time")
    result = {"foreco_version": __version__, "config": vars(args), "cpus": os.cpu_count(),
              "python": platform.python_version(), "groups": groups}
    if args.json:
        from foreco.fileio import atomic_write_text

        atomic_write_text(args.json, json.dumps(result, indent=2) + "\n")
    check.exit_on_failure()
    return result


if __name__ == "__main__":
    main()
