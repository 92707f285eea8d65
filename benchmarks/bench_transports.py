"""Latency the agent adds, per transport: UDP (the baseline), Zenoh and ROS 1, in one run.

Each transport runs the same live pipeline (controller -> link -> agent -> robot emulator,
threads of this process, :func:`foreco.runtime.live.run_pipeline`) on the same commands and the
same seeded bursts of losses, with the FoReCo agent (VAR(5) trained on the experienced
operator). Per run:

- *added latency*: from each tick's due time (slot send time + deadline, the instant the
  deadline rule decides) to the robot emulator's receipt of the executed command: the tick's
  scheduling lateness, the recovery core, encoding and the agent -> robot hop
  (:func:`foreco.runtime.live_report.added_latency_ns`); p50 / p99 / max;
- *arrival delay*: controller send stamp -> agent receipt, through the link (two hops);
- the slots whose status or executed command differ from the first UDP run's: zero unless a
  command crossed the deadline because of the machine's timing (late counts are printed; the
  tests assert equal streams with a deadline that leaves room for this machine's stalls).

Ratios are transport / UDP (> 1: slower than UDP). Transports are run in turns (udp, zenoh,
ros1, udp, ...) for ``--repeats`` rounds so that a slow phase of the machine hits all of them.
Before the runs, a 5 s probe measures how late a 1 ms sleep wakes in an idle process: the
host's own noise (a quiet run of this machine: p99 1.2 ms, max 2.8 ms; a noisy one: p99 5.7 ms,
max 102 ms), printed and saved with the results. ROS 1 needs ``roscore``: the benchmark starts its own on a free port of 127.0.0.1 (skipped with
a message when ROS is not installed). Run: ``python benchmarks/bench_transports.py``
(30 s per run); ``--json PATH`` writes the results with config, seed, platform and version.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import signal
import subprocess
import sys
import time

import numpy as np


def start_roscore():
    """``(process, None)`` with this process pointed at a fresh master, or ``(None, reason)``."""
    if shutil.which("roscore") is None:
        return None, "roscore not found (apt-get install ros-core python3-rospy ...)"
    try:
        from foreco.runtime.ros1 import import_rospy

        import_rospy()
        import rosgraph
    except Exception as exc:  # ConfigError or ImportError: report and go on without ROS
        return None, f"rospy not importable: {exc}"
    from foreco.runtime.net import free_tcp_port

    port = free_tcp_port()
    os.environ.update(ROS_MASTER_URI=f"http://127.0.0.1:{port}", ROS_HOSTNAME="127.0.0.1",
                      ROS_HOME=os.environ.get("ROS_HOME", "/tmp/foreco-bench-ros"))
    proc = subprocess.Popen(["roscore", "-p", str(port)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    end = time.monotonic() + 30
    while not rosgraph.is_master_online(os.environ["ROS_MASTER_URI"]):
        if proc.poll() is not None or time.monotonic() > end:
            return None, "roscore did not start"
        time.sleep(0.05)
    return proc, None


def stop_roscore(proc) -> None:
    if proc is None:
        return
    from foreco.runtime.ros1 import import_rospy

    rospy = import_rospy()
    if rospy.core.is_initialized():
        rospy.signal_shutdown("benchmark done")
    os.killpg(proc.pid, signal.SIGINT)
    try:
        proc.wait(15)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)


_PROBE = """
import time
gaps, last = [], time.monotonic()
end = last + {seconds}
while last < end:
    time.sleep(0.001)
    now = time.monotonic()
    gaps.append(now - last)
    last = now
gaps.sort()
print(gaps[int(len(gaps) * 0.99)] * 1e3, gaps[-1] * 1e3)
"""


def machine_noise(seconds: float = 5.0) -> dict:
    """How late a 1 ms sleep wakes in an idle single-threaded process (p99, max in ms): the
    machine's own scheduling noise, which no transport can beat; printed with the results so
    runs on a quiet and on a noisy host can be told apart."""
    out = subprocess.run([sys.executable, "-c", _PROBE.format(seconds=seconds)],
                         capture_output=True, text=True, check=True).stdout.split()
    return {"seconds": seconds, "sleep_1ms_p99_ms": float(out[0]),
            "sleep_1ms_max_ms": float(out[1])}


def _stats_us(values_ns) -> dict:
    values = np.asarray(values_ns, dtype=np.float64)
    p50, p99 = np.percentile(values, [50, 99]) / 1e3
    return {"n": int(values.size), "p50_us": float(p50), "p99_us": float(p99),
            "max_us": float(values.max() / 1e3)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=30.0, help="seconds per run (30)")
    parser.add_argument("--repeats", type=int, default=1, help="rounds over the transports")
    parser.add_argument("--transports", default="udp,zenoh,ros1")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--deadline-s", type=float, default=0.02,
                        help="agent deadline (0.02: one period, the paper's tau = 0)")
    parser.add_argument("--json", help="write the results here")
    args = parser.parse_args(argv)
    sys.setswitchinterval(1e-4)  # four loops share one interpreter, as in 'foreco live'

    from foreco import __version__
    from foreco.data import synthetic_operator
    from foreco.forecast.var import VAR
    from foreco.runtime.agent_config import AgentConfig, prepare_agent
    from foreco.runtime.link import LinkConfig, burst_count_for
    from foreco.runtime.live import run_pipeline
    from foreco.runtime.live_report import added_latency_ns

    period = 0.02
    n = int(round(args.duration / period))
    q = np.ascontiguousarray(synthetic_operator("inexperienced", n_commands=n + 600,
                                                seed=args.seed + 1).q[600:])
    link = LinkConfig(mode="bursts", seed=args.seed, n_commands=n, burst_len=10,
                      n_bursts=burst_count_for(n, 10, 5, 25, 25), min_gap=25, margin=25)
    setup = prepare_agent(AgentConfig(deadline_s=args.deadline_s))
    setup.forecaster = VAR(lags=5).fit(synthetic_operator("experienced", n_commands=20_000,
                                                          seed=args.seed))
    noise = machine_noise()
    print(f"machine noise: a 1 ms sleep in an idle process wakes up to "
          f"{noise['sleep_1ms_p99_ms']:.1f} ms (p99), {noise['sleep_1ms_max_ms']:.1f} ms (max) "
          f"after it was due", flush=True)
    kinds = [k for k in args.transports.split(",") if k]
    roscore, skipped = (None, None)
    if "ros1" in kinds:
        roscore, skipped = start_roscore()
        if skipped:
            print(f"ros1 skipped: {skipped}")
            kinds.remove("ros1")
    runs: dict[str, list] = {k: [] for k in kinds}
    try:
        for round_ in range(args.repeats):
            for kind in kinds:
                setup.decoder.guard.reset()
                setup.decoder.reset_counters()
                result = run_pipeline(q, link, setup, transport=kind)
                added = added_latency_ns(result["agent"], result["robot"]["arrivals"], period)
                runs[kind].append({"added_ns": added, "executed": result["executed"][:n],
                                   "status": result["status"][:n],
                                   "arrival": result["agent"]["arrival_delay"],
                                   "late": result["agent"]["late"],
                                   "drops": result["agent"]["transport_drops"],
                                   "misses": result["agent"]["agent_deadline_misses"]})
                s = _stats_us(added)
                print(f"round {round_ + 1} {kind:>5}: added p50 {s['p50_us']:.0f} us, p99 "
                      f"{s['p99_us']:.0f} us, max {s['max_us']:.0f} us ({s['n']} ticks)",
                      flush=True)
    finally:
        stop_roscore(roscore)
    report = {"foreco_version": __version__, "python": platform.python_version(),
              "machine": platform.machine(), "cpus": os.cpu_count(), "seed": args.seed,
              "config": {**vars(args), "period_s": period, "link": link.to_dict(),
                         "model": "VAR(5), experienced operator, 20000 commands"},
              "baseline": "udp", "skipped": skipped, "machine_noise": noise, "transports": {}}
    reference = runs.get("udp", [None])[0]
    for kind, items in runs.items():
        stats = _stats_us(np.concatenate([r["added_ns"] for r in items]))
        differ = None if reference is None else [int(sum(
            (a != b) or not np.array_equal(x, y) for a, b, x, y in
            zip(r["status"], reference["status"], r["executed"], reference["executed"])))
            for r in items]
        report["transports"][kind] = {"added_latency": stats, "slots_differing_from_udp": differ,
                                      "late_commands": [r["late"] for r in items],
                                      "transport_drops": [r["drops"] for r in items],
                                      "arrival_delay_per_run": [r["arrival"] for r in items],
                                      "agent_deadline_misses": [r["misses"] for r in items]}
    base = report["transports"].get("udp")
    print("\n| transport | added p50 (us) | added p99 (us) | max (us) | p50 / udp | p99 / udp "
          "| arrival p50 / p99 (us) | late commands | slots differing from udp |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for kind, item in report["transports"].items():
        s, arrival = item["added_latency"], item["arrival_delay_per_run"][0]
        ratio50 = s["p50_us"] / base["added_latency"]["p50_us"] if base else float("nan")
        ratio99 = s["p99_us"] / base["added_latency"]["p99_us"] if base else float("nan")
        item["ratio_p50_to_udp"], item["ratio_p99_to_udp"] = ratio50, ratio99
        print(f"| {kind} | {s['p50_us']:.0f} | {s['p99_us']:.0f} | {s['max_us']:.0f} | "
              f"{ratio50:.2f} | {ratio99:.2f} | {arrival['p50_us']:.0f} / "
              f"{arrival['p99_us']:.0f} | {item['late_commands']} | "
              f"{item['slots_differing_from_udp']} |")
    for kind, item in report["transports"].items():
        if any(item["transport_drops"]):
            print(f"{kind}: transport drops per run {item['transport_drops']}")
    if args.json:
        from foreco.runtime.telemetry import write_json_atomic

        write_json_atomic(args.json, report)
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from timing import Checks

    check = Checks("bench_transports")
    udp_late = [] if reference is None else runs["udp"][0]["late"]
    if reference is not None:  # the reference itself against the simulator on the link's losses
        from foreco.recovery import simulate
        from foreco.runtime.link import link_delays

        if udp_late == 0:
            expected = simulate(q, link_delays(link), setup.forecaster, args.deadline_s)
            check(np.array_equal(reference["executed"], expected),
                  "udp run 1: executes simulate() on the link's losses, bit for bit")
        else:
            print(f"udp run 1: {udp_late} late commands; not compared with simulate()")
    for kind, item in report["transports"].items():
        for i, differ in enumerate(item["slots_differing_from_udp"] or []):
            late = item["late_commands"][i]
            if late == 0 and udp_late == 0:  # no timing excuse: the streams must be equal
                check(differ == 0, f"{kind} run {i + 1}: the same stream as udp ({differ} slots "
                      f"differ, no late command on either)")
            else:
                print(f"{kind} run {i + 1}: {differ} slots differ from udp, explained by late "
                      f"commands ({late} here, {udp_late} on udp); not checked")
    check.exit_on_failure()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
