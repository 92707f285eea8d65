"""Agents under load, one per process: 25 controller/agent pairs at 50 Hz, one pair at 500 Hz.

The real deployment runs one FoReCo agent per robot, in its own process. Here each agent is a
:class:`foreco.runtime.agent.Agent` in its own OS process (UDP on 127.0.0.1, VAR(5) with the
calibrated ``auto`` policy, its executed commands sent to a UDP "robot" socket), fed by a
controller process that sends every pair's commands with the real encoder and UDP outbox of
:class:`foreco.runtime.controller.Controller`, on each pair's drift-free schedule (pairs spread
over the period), and drops a seeded pattern of bursts (1 to 8 commands, about 10 % of them, none
in the first 25) so that the agents forecast. Two scenarios, one after the other:

- A: ``--pairs`` (25) pairs at 50 Hz;
- B: one pair at 500 Hz (its model trained and calibrated at 500 Hz).

During each scenario a *noise probe* process runs a plain sleep-until-deadline loop at the same
rate (:func:`foreco.runtime.clock.sleep_until_ns`, as the agents' schedules) and measures its own
lateness: the host's scheduling noise under this load (``benchmarks/bench_transports.py`` probes
the idle host the same way).

Per scenario: ticks; *misses* (ticks that started more than one period after their slot time,
``agent_deadline_misses``), split into *agent-caused* (the agent's own processing made the
difference: lateness minus the agent's CPU time since it last woke is within one period;
``processing_misses``) and *host-caused* (the rest: the wait woke late, or the process was
runnable but not scheduled); tick lateness p50 / p99 / max pooled over every tick of every agent;
the agent's own processing per tick (p99 / max); the probe's lateness p50 / p99 / max and its
own misses. The targets: no agent-caused miss at 50 Hz, at most 1 in 10,000 ticks at 500 Hz.

Correctness, checked in every agent process after its run: the executed commands and statuses of
the session equal, bit for bit, the batch form (:func:`foreco.recovery.simulate_detailed`) over
the same commands with the slots that missed (status other than ON_TIME) as losses; and the
losses include every dropped command. The exit status is 1 if a check fails (not for missing the
targets, which are reported). Run: ``python benchmarks/bench_load.py`` (20 s per scenario);
``--duration``, ``--pairs``; ``--json PATH`` writes the results.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import pickle  # noqa: E402
import platform  # noqa: E402
import socket  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

MARGIN = 25  # first commands never dropped (the session opens, the history fills)


def loss_pattern(n: int, rng: np.random.Generator) -> np.ndarray:
    """Dropped commands: bursts of 1 to 8, 20 to 60 commands apart, none in the first MARGIN."""
    lost = np.zeros(n, dtype=bool)
    i = MARGIN + int(rng.integers(0, 20))
    while i < n:
        length = int(rng.integers(1, 9))
        lost[i:i + length] = True
        i += length + int(rng.integers(20, 61))
    return lost


def prepare(folder: str, pairs: int, period_s: float, duration_s: float, seed: int,
            train_n: int = 20_000) -> tuple[str, str]:
    """Fit VAR(5) and calibrate the auto policy at ``period_s``; write the model, the streams
    and the loss patterns; returns (model path, streams path)."""
    from foreco.data import synthetic_operator
    from foreco.forecast import VAR
    from foreco.recovery.calibrate import calibrate
    from foreco.recovery.fast_tick import warm_up

    train = synthetic_operator("experienced", n_commands=train_n, period_s=period_s, seed=seed)
    validation = synthetic_operator("experienced", n_commands=max(3000, train_n // 3),
                                    period_s=period_s, seed=seed + 1)
    forecaster = VAR(lags=5).fit(train)
    policy = calibrate(forecaster, validation, period_s)
    warm_up(forecaster, policy, period_s)  # numba's cache, before the agents load it
    n = int(round(duration_s / period_s))
    stream = np.ascontiguousarray(synthetic_operator(
        "inexperienced", n_commands=n * pairs + 1000, period_s=period_s, seed=seed + 2).q)
    rng = np.random.default_rng(seed)
    q = np.stack([stream[k * n // 2:k * n // 2 + n] for k in range(pairs)])  # overlapping cuts
    lost = np.stack([loss_pattern(n, rng) for _ in range(pairs)])
    model_path = os.path.join(folder, f"model-{period_s:g}.pkl")
    with open(model_path, "wb") as fh:
        pickle.dump((forecaster, policy), fh)
    streams_path = os.path.join(folder, f"streams-{period_s:g}.npz")
    np.savez(streams_path, q=q, lost=lost)
    return model_path, streams_path


# ---------------------------------------------------------------------------------------------
# the processes
# ---------------------------------------------------------------------------------------------
def agent_process(period_s: float, model_path: str, streams_path: str, index: int) -> dict:
    """One agent: print its port, serve until idle, check what it executed."""
    from foreco.recovery import Status, simulate_detailed
    from foreco.runtime.agent import Agent
    from foreco.runtime.agent_config import AgentConfig, prepare_agent

    with open(model_path, "rb") as fh:
        forecaster, policy = pickle.load(fh)
    data = np.load(streams_path)
    q, lost = data["q"][index], data["lost"][index]
    robot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the robot: never read
    robot.bind(("127.0.0.1", 0))
    host, port = robot.getsockname()
    setup = prepare_agent(AgentConfig(period_s=period_s, robot=f"{host}:{port}",
                                      idle_timeout_s=max(0.3, 25 * period_s), exit_on_idle=True,
                                      freeze_gc=True))  # as `foreco agent` runs
    setup.forecaster, setup.policy = forecaster, policy
    executed, status = [], []

    def sink(slot, q_exec, st):  # noqa: ANN001
        executed.append(q_exec)
        status.append(int(st))

    agent = Agent(setup, sink=sink)
    print(json.dumps({"port": agent.address[1]}), flush=True)
    summary = agent.run(duration_s=len(q) * period_s + 60.0)
    robot.close()
    sessions = [e for e in summary["events"] if e["event"] == "session"]
    check = {"sessions": len(sessions), "ok": False}
    if len(sessions) == 1 and executed:
        seq0, ticks = sessions[0]["seq"], len(executed)
        commands = np.vstack([q, np.repeat(q[-1:], max(0, seq0 + ticks - len(q)), axis=0)])
        commands = commands[seq0:seq0 + ticks]
        status_a = np.array(status, dtype=np.int8)
        missed = status_a != Status.ON_TIME
        batch = simulate_detailed(commands, np.where(missed, np.inf, 0.0), forecaster,
                                  setup.config.period_s, initial=commands[0], policy=policy,
                                  period_s=period_s)
        exec_a = np.array(executed)
        in_stream = min(ticks, len(q) - seq0)
        dropped_on_time = int(np.count_nonzero(lost[seq0:seq0 + in_stream]
                                               & ~missed[:in_stream]))
        check.update(ticks=ticks, seq0=int(seq0),
                     slots_differing=int(np.count_nonzero(
                         np.any(exec_a != batch.executed, axis=1) | (status_a != batch.status))),
                     dropped_but_on_time=dropped_on_time,
                     forecasts=int(np.count_nonzero(status_a == Status.FORECAST)))
        check["ok"] = check["slots_differing"] == 0 and dropped_on_time == 0
    keys = ("ticks", "agent_deadline_misses", "processing_misses", "received", "accepted",
            "rejected", "late", "on_time", "forecast", "hold", "stopped", "robot_sent",
            "fast_tick")
    return {"summary": {k: summary[k] for k in keys}, "check": check,
            "lateness_ns": agent.lateness_ns.values().tolist(),
            "processing_ns": agent.processing_ns.values().tolist()}


def controller_process(period_s: float, streams_path: str, ports: list[int],
                       start_delay_s: float) -> dict:
    """Every pair's commands, on its schedule (pairs spread over the period), losses dropped."""
    import heapq

    from foreco.runtime.clock import monotonic_ns, sleep_until_ns, wall_minus_monotonic_ns
    from foreco.runtime.controller import Controller

    data = np.load(streams_path)
    q, lost = data["q"], data["lost"]
    controllers = [Controller(q[k], ("127.0.0.1", port), period_s=period_s)
                   for k, port in enumerate(ports)]
    period_ns = int(round(period_s * 1e9))
    t0 = monotonic_ns() + int(start_delay_s * 1e9)
    offset = wall_minus_monotonic_ns()
    starts = [t0 + k * period_ns // len(ports) for k in range(len(ports))]
    events = [(starts[k], k, 0) for k in range(len(ports))]
    heapq.heapify(events)
    sent = dropped = 0
    lateness = []
    while events:
        due, k, seq = heapq.heappop(events)
        lateness.append(sleep_until_ns(due) - due)
        if lost[k][seq]:
            dropped += 1
        else:
            c = controllers[k]
            c.outbox.send(c.datagram(seq, starts[k] + offset + seq * period_ns))
            sent += 1
        if seq + 1 < q.shape[1]:
            heapq.heappush(events, (starts[k] + (seq + 1) * period_ns, k, seq + 1))
    for c in controllers:
        c.close()
    values = np.asarray(lateness, dtype=np.float64) / 1e3
    return {"sent": sent, "dropped": dropped,
            "send_lateness_p99_us": float(np.percentile(values, 99)),
            "send_lateness_max_us": float(values.max())}


def probe_process(period_s: float, duration_s: float, start_delay_s: float) -> dict:
    """A plain sleep-until-deadline loop at ``period_s``: its own lateness (the host's noise)."""
    from foreco.runtime.clock import monotonic_ns, sleep_until_ns

    period_ns = int(round(period_s * 1e9))
    t0 = monotonic_ns() + int(start_delay_s * 1e9)
    lateness = []
    for i in range(int(round(duration_s / period_s))):
        due = t0 + i * period_ns
        lateness.append(sleep_until_ns(due) - due)
    return {"lateness_ns": lateness}


def _spawn(role: str, *args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, os.path.abspath(__file__), "--role", role, *args],
                            stdout=subprocess.PIPE, text=True)


def _result(proc: subprocess.Popen, timeout: float) -> dict:
    out, _ = proc.communicate(timeout=timeout)
    if proc.returncode:
        raise RuntimeError(f"a {proc.args[3]} process failed with exit code {proc.returncode}")
    return json.loads(out.strip().splitlines()[-1])


def _stats_us(values_ns) -> dict:
    values = np.asarray(values_ns, dtype=np.float64)
    if values.size == 0:
        return {"p50_us": None, "p99_us": None, "max_us": None}
    p50, p99 = np.percentile(values, [50, 99]) / 1e3
    return {"p50_us": float(p50), "p99_us": float(p99), "max_us": float(values.max() / 1e3)}


def run_scenario(name: str, pairs: int, period_s: float, duration_s: float, seed: int,
                 folder: str, train_n: int = 20_000) -> dict:
    """One scenario: ``pairs`` agent processes, their controller process and a noise probe."""
    model_path, streams_path = prepare(folder, pairs, period_s, duration_s, seed, train_n)
    agents = [_spawn("agent", "--period-s", repr(period_s), "--model", model_path,
                     "--streams", streams_path, "--index", str(k)) for k in range(pairs)]
    ports = [json.loads(proc.stdout.readline())["port"] for proc in agents]
    start_delay = 0.5
    probe = _spawn("probe", "--period-s", repr(period_s), "--duration", repr(duration_s),
                   "--start-delay", repr(start_delay))
    controller = _spawn("controller", "--period-s", repr(period_s), "--streams", streams_path,
                        "--ports", ",".join(map(str, ports)), "--start-delay", repr(start_delay))
    limit = duration_s + 120.0
    sender = _result(controller, limit)
    noise = _result(probe, limit)
    results = [_result(proc, limit) for proc in agents]
    ticks = sum(r["summary"]["ticks"] for r in results)
    misses = sum(r["summary"]["agent_deadline_misses"] for r in results)
    caused = sum(r["summary"]["processing_misses"] for r in results)
    probe_ns = np.asarray(noise["lateness_ns"], dtype=np.float64)
    period_ns = period_s * 1e9
    # the agent-caused misses, tick by tick, and the ticks whose processing alone took longer
    # than a period (they would miss on an idle host too)
    caused_ticks, alone = [], 0
    for k, r in enumerate(results):
        lat = np.asarray(r["lateness_ns"], dtype=np.float64)
        pro = np.asarray(r["processing_ns"], dtype=np.float64)
        alone += int(np.count_nonzero(pro > period_ns))
        for t in np.flatnonzero((lat > period_ns) & (lat - pro <= period_ns)):
            caused_ticks.append({"agent": k, "tick": int(t), "lateness_us": lat[t] / 1e3,
                                 "processing_us": pro[t] / 1e3})
    checks = [r["check"] for r in results]
    return {
        "scenario": name, "pairs": pairs, "period_s": period_s, "rate_hz": 1 / period_s,
        "duration_s": duration_s, "ticks": ticks, "misses": misses,
        "agent_caused_misses": caused, "host_caused_misses": misses - caused,
        "agent_caused_per_10k": caused / ticks * 1e4 if ticks else None,
        "processing_over_a_period": alone, "agent_caused_ticks": caused_ticks,
        "lateness": _stats_us(np.concatenate([r["lateness_ns"] for r in results])),
        "processing": _stats_us(np.concatenate([r["processing_ns"] for r in results])),
        "probe": {"ticks": int(probe_ns.size),
                  "misses": int(np.count_nonzero(probe_ns > period_ns)), **_stats_us(probe_ns)},
        "controller": sender,
        "statuses": {s: sum(r["summary"][s] for r in results)
                     for s in ("on_time", "forecast", "hold", "stopped")},
        "late_commands": sum(r["summary"]["late"] for r in results),
        "fast_tick": all(r["summary"]["fast_tick"] for r in results),
        "checks": checks, "ok": all(c["ok"] for c in checks),
    }


def print_table(rows: list[dict]) -> None:
    print("| scenario | ticks | misses | agent-caused | host-caused | lateness p50 / p99 / max "
          "(us) | processing p99 / max (us) | probe p50 / p99 / max (us) | probe misses | "
          "correct |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---|")
    for r in rows:
        lat, pro, probe = r["lateness"], r["processing"], r["probe"]
        print(f"| {r['scenario']}: {r['pairs']} x {r['rate_hz']:.0f} Hz | {r['ticks']} | "
              f"{r['misses']} | {r['agent_caused_misses']} | {r['host_caused_misses']} | "
              f"{lat['p50_us']:.0f} / {lat['p99_us']:.0f} / {lat['max_us']:.0f} | "
              f"{pro['p99_us']:.0f} / {pro['max_us']:.0f} | {probe['p50_us']:.0f} / "
              f"{probe['p99_us']:.0f} / {probe['max_us']:.0f} | {probe['misses']} of "
              f"{probe['ticks']} | {r['ok']} |")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0, help="seconds per scenario (20)")
    parser.add_argument("--pairs", type=int, default=25, help="pairs at 50 Hz (25)")
    parser.add_argument("--fast-period-s", type=float, default=0.002, help="scenario B (500 Hz)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", help="write the results here")
    # the child processes
    parser.add_argument("--role", choices=("agent", "controller", "probe"), help=argparse.SUPPRESS)
    parser.add_argument("--period-s", type=float, help=argparse.SUPPRESS)
    parser.add_argument("--model", help=argparse.SUPPRESS)
    parser.add_argument("--streams", help=argparse.SUPPRESS)
    parser.add_argument("--index", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--ports", help=argparse.SUPPRESS)
    parser.add_argument("--start-delay", type=float, default=0.5, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.role == "agent":
        print(json.dumps(agent_process(args.period_s, args.model, args.streams, args.index)))
        return 0
    if args.role == "controller":
        print(json.dumps(controller_process(args.period_s, args.streams,
                                            [int(p) for p in args.ports.split(",")],
                                            args.start_delay)))
        return 0
    if args.role == "probe":
        print(json.dumps(probe_process(args.period_s, args.duration, args.start_delay)))
        return 0

    import foreco

    started = time.time()
    with tempfile.TemporaryDirectory(prefix="foreco-bench-load-") as folder:
        rows = [run_scenario("A", args.pairs, 0.02, args.duration, args.seed, folder),
                run_scenario("B", 1, args.fast_period_s, args.duration, args.seed + 100, folder)]
    print(f"foreco {foreco.__version__}, Python {platform.python_version()}, "
          f"{platform.machine()}, {os.cpu_count()} CPUs, load average before/after "
          f"{os.getloadavg()[2]:.1f} (15 min); VAR(5) + calibrated auto policy, one agent per "
          f"process, UDP 127.0.0.1; {args.duration:g} s per scenario "
          f"({time.time() - started:.0f} s in all)")
    print_table(rows)
    for r in rows:
        target = 0 if r["rate_hz"] < 100 else 1e-4 * r["ticks"]
        verdict = "met" if r["agent_caused_misses"] <= target else "MISSED"
        print(f"{r['scenario']}: agent-caused misses {r['agent_caused_misses']} of {r['ticks']} "
              f"ticks (target <= {target:g}: {verdict}); statuses {r['statuses']}, late "
              f"commands {r['late_commands']}, controller send p99 "
              f"{r['controller']['send_lateness_p99_us']:.0f} us; fast tick: {r['fast_tick']}")
    ok = all(r["ok"] for r in rows)
    if not ok:
        print("FAILED: an agent executed something other than the batch form, or a dropped "
              "command was executed as on time:", [r["checks"] for r in rows])
    if args.json:
        from foreco.fileio import atomic_write_text

        report = {"foreco_version": foreco.__version__, "python": platform.python_version(),
                  "machine": platform.machine(), "cpus": os.cpu_count(),
                  "config": {k: v for k, v in vars(args).items() if k in
                             ("duration", "pairs", "fast_period_s", "seed")},
                  "scenarios": rows}
        atomic_write_text(args.json, json.dumps(report, indent=2) + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
