"""MotionMatch's cost: the agent's tick on a miss (what ``foreco agent`` runs per slot) and the
batch recovery rule (what the sweep runs), with VAR(5) and Hold as baselines in the same run.

Data: the real Piper recording (``../shared/data/real/piper-leader-follower``; 55 episodes at
15 fps), trained on the first 80 % of its episodes; or ``--data synthetic``, a pick-and-place
motion repeated in 50 segments (tests/forecast/test_motion_match.py's generator).

1. The agent's tick: ``RecoveryCore.tick`` (the agent's call, one per slot) timed on each missed
   slot of bursts of ``--burst`` misses from random origins in the test episodes, the core fed
   the episode on time before; MotionMatch (the defaults, k = 16 and lead = 4; and the Piper
   benchmark's choice k = 32, recent = 8, lead = 4) and VAR(5), under the plain rule and under
   a fade whose horizon (``--horizon-s``, 7 s) is the plan's length; p50 and p99 over all missed
   ticks, and apart for a burst's first miss, where the plan is started (the compiled tick
   searches once per plan and makes 8, then 16 rows at a time; the Python stream makes 8, 16,
   then 32). MotionMatch also with ``RecoveryCore.prepare()`` after every tick, as the agent
   calls it while it waits for the next slot (the plan's search and first rows are then made
   before the miss; that cost is timed apart, off the tick).
2. Batch: ``Variant(model).simulate(q, delays, deadline, period)`` (the sweep's call) on a stream
   of ``--commands`` commands (the test episodes, repeated) with ``--miss`` of them missed in
   bursts of ``--burst``; best of ``--repeats``; command-steps/s counts every command. With the
   numba query engine that call (``engine="auto"``) runs the compiled policy kernel
   (:mod:`foreco.recovery.policy_kernel`, which plans each burst compiled); the same stream
   through the Python :class:`~foreco.recovery.stream.RecoveryStream` (``engine="python"``,
   what the scipy query engine always takes) is timed beside it.

Agreement (exit 1 on failure): the batch form's executed stream equals the step-wise reference
(each burst executes MotionMatch's plan made at its first miss) bit for bit, for every query
engine run, and the kernel's equals the stream's (executed, status and counters). Also timed:
one plan of a burst (what the agent computes at a burst's first miss).

Run: ``python benchmarks/bench_motion_match.py [--data synthetic]``.
"""

from __future__ import annotations

import argparse
import time
import importlib.util
import platform
import sys
from pathlib import Path

import numpy as np
from timing import Checks, best_of

ROOT = Path(__file__).resolve().parents[1]
PIPER = ROOT.parent / "shared" / "data" / "real" / "piper-leader-follower" / "dataset"


def load(kind: str) -> tuple[list[np.ndarray], list[np.ndarray], float]:
    if kind == "piper":
        from foreco.data import load_recording

        segments = load_recording(PIPER)
        arrays, period = [s.q for s in segments], float(segments[0].period_s)
    else:
        sys.path.insert(0, str(ROOT))
        from tests.forecast.test_motion_match import pick_and_place

        arrays, period = pick_and_place(50, seed=1), 0.02
    n = int(round(0.8 * len(arrays)))
    return arrays[:n], arrays[n:], period


def agent_ticks(model, policy, test: list, origins: list, burst: int, period: float,
                prepare: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Wall time (us) of ``RecoveryCore.tick`` on missed slots, as the agent calls it: for each
    origin a core fed the test episode on time up to it, then ``burst`` misses; with
    ``prepare``, ``core.prepare()`` after every tick, as the agent calls it while it waits.
    Returns the first miss of each burst (where a plan is made or taken), the later misses,
    and the ``prepare()`` calls that made a plan."""
    from foreco.recovery import RecoveryCore

    first, later, made = [], [], []
    for k, o in origins:
        q = test[k]
        core = RecoveryCore(model, period, period, initial=q[0], policy=policy)
        for slot in range(o + burst):
            if slot < o:
                core.on_command(slot, q[slot], slot * period + 0.5 * period)
            t0 = time.perf_counter_ns()
            core.tick(slot)
            dt = (time.perf_counter_ns() - t0) / 1e3
            if slot == o:
                first.append(dt)
            elif slot > o:
                later.append(dt)
            if prepare:
                t0 = time.perf_counter_ns()
                if core.prepare():
                    made.append((time.perf_counter_ns() - t0) / 1e3)
    return np.array(first), np.array(later), np.array(made)


def main() -> None:
    import foreco
    from foreco.experiments.variants import Variant
    from foreco.forecast import VAR, Hold, MotionMatch
    from foreco.recovery import Fade, RecoveryPolicy, simulate_detailed
    from foreco.recovery.policy_kernel import kernel_refusal

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", choices=("piper", "synthetic"), default="piper")
    parser.add_argument("--calls", type=int, default=10_000,
                        help="missed ticks timed per model and policy")
    parser.add_argument("--horizon-s", type=float, default=7.0,
                        help="fade's horizon of the timed policy (the plan's length)")
    parser.add_argument("--burst", type=int, default=25)
    parser.add_argument("--commands", type=int, default=100_000)
    parser.add_argument("--miss", type=float, default=0.10)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    train, test, period = load(args.data)
    engines = ["numba", "scipy"] if importlib.util.find_spec("numba") else ["scipy"]
    mm = MotionMatch().fit(train)
    # the configuration the Piper benchmark's validation chose (benchmarks/long_outages.py)
    led = MotionMatch(k=32, recent=8, lead=4).fit(train)
    var, hold = VAR(lags=5).fit(train), Hold().fit(train)
    print(f"foreco {foreco.__version__}, numpy {np.__version__}, Python "
          f"{platform.python_version()}; data {args.data}: {len(train)} training segments "
          f"({sum(map(len, train))} commands, {len(mm.last_)} windows indexed, key "
          f"{mm.scale_.size}-d), {len(test)} test segments; MotionMatch(lags=5, k={mm.k}, "
          f"lead={mm.lead}), VAR(lags=5); seed 0\n")
    check = Checks("bench_motion_match")
    rng = np.random.default_rng(0)
    rows = []

    # -- 1. the agent's tick: RecoveryCore, as foreco agent runs it -------------------------------
    bursts = -(-args.calls // args.burst)
    choice = rng.integers(0, len(test), size=bursts)
    origins = [(int(k), int(rng.integers(10, max(11, len(test[k]) - args.burst)))) for k in choice]
    horizon = max(args.burst + 5, int(round(args.horizon_s / period)))
    policies = {"plain rule": RecoveryPolicy(),
                f"fade, horizon {horizon} slots": RecoveryPolicy(fade=Fade(
                    after=horizon, hold_after=horizon, stop_after=horizon, factor=0.9,
                    coast=True, guard_acceleration=1e6))}
    models = {"VAR(5)": var, f"MotionMatch(k={mm.k}, lead={mm.lead})": mm,
              f"MotionMatch(k={led.k}, recent={led.recent}, lead={led.lead})": led}
    for engine in engines:
        for model in (mm, led):
            model.query_engine = engine
        for label, policy in policies.items():
            for name, model in models.items():
                if name == "VAR(5)" and engine != engines[0]:
                    continue
                for prepare in ((False,) if name == "VAR(5)" else (False, True)):
                    first, later, made = agent_ticks(model, policy, test, origins, args.burst,
                                                     period, prepare)
                    every = np.concatenate([first, later])
                    who = name if name == "VAR(5)" else f"{name} ({engine} query)"
                    how = ", plan prepared between ticks" if prepare else ""
                    rows.append((f"agent tick on a miss, {label}: {who}{how}",
                                 f"{np.median(every):.1f} us",
                                 f"{np.percentile(every, 99):.1f} us",
                                 f"{len(every)} missed ticks; max {every.max():.0f} us; first "
                                 f"miss of a burst p50 {np.median(first):.1f} / p99 "
                                 f"{np.percentile(first, 99):.1f} us"))
                    if prepare:
                        rows.append((f"  prepare() between ticks (off the tick): {who}",
                                     f"{np.median(made):.1f} us",
                                     f"{np.percentile(made, 99):.1f} us",
                                     f"{len(made)} plans prepared (one per on-time slot)"))

    # -- 2. batch form -----------------------------------------------------------------------
    q = np.vstack(test)
    q = np.vstack([q] * (-(-args.commands // len(q))))[:args.commands]
    n = len(q)
    delays = np.full(n, 0.2 * period)
    n_bursts = int(args.miss * n / args.burst)
    starts = np.sort(rng.choice(np.arange(5, n - args.burst) // (2 * args.burst),
                                size=n_bursts, replace=False)) * 2 * args.burst + 5
    for s in starts:
        delays[s:s + args.burst] = np.inf
    missed = delays > period
    print(f"batch stream: {n} commands, {missed.sum()} missed ({missed.mean():.1%}) in "
          f"{n_bursts} bursts of {args.burst}\n")
    base_rate = None
    for label, model in (("Hold", hold), ("VAR(5)", var)):
        variant = Variant(model)
        t = best_of(lambda: variant.simulate(q, delays, period, period), args.repeats)
        rows.append((f"batch simulate: {label}", f"{n / t / 1e6:.2f} M cmd/s", f"{t * 1e3:.1f} ms",
                     f"best of {args.repeats}"))
        base_rate = n / t if label == "VAR(5)" else base_rate
    for engine in engines:
        mm.query_engine = engine
        variant = Variant(mm)
        variant.simulate(q[:200], delays[:200], period, period)  # warm up
        t = best_of(lambda: variant.simulate(q, delays, period, period), args.repeats)
        path = "policy kernel" if kernel_refusal(mm, RecoveryPolicy()) is None else "stream"
        rows.append((f"batch simulate: MotionMatch ({engine} query, {path})",
                     f"{n / t / 1e6:.3f} M cmd/s", f"{t * 1e3:.1f} ms",
                     f"best of {args.repeats}; {t / missed.sum() * 1e6:.1f} us per miss; "
                     f"VAR / MotionMatch {base_rate / (n / t):.1f}x"))
        result = variant.simulate(q, delays, period, period)
        batch = result.executed
        if path != "stream":   # the same stream through the Python RecoveryStream
            def on_stream():
                return simulate_detailed(q, delays, mm, period, period_s=period, engine="python")

            t_stream = best_of(on_stream, args.repeats)
            rows.append((f"batch simulate: MotionMatch ({engine} query, stream)",
                         f"{n / t_stream / 1e6:.3f} M cmd/s", f"{t_stream * 1e3:.1f} ms",
                         f"best of {args.repeats}; kernel / stream {t_stream / t:.1f}x"))
            stream = on_stream()
            check(np.array_equal(batch, stream.executed)
                  and np.array_equal(result.status, stream.status)
                  and result.counters == stream.counters,
                  f"MotionMatch ({engine}): policy kernel == RecoveryStream bit for bit "
                  f"(executed, status, counters)")
        # the step-wise reference: each burst executes the plan made at its first miss
        one = q.copy()
        for i in np.flatnonzero(missed):
            if i < 5:
                one[i] = one[i - 1]
            elif not missed[i - 1]:
                origin, plan = i, mm.plan(one[:i], 256)
                one[i] = plan[0]
            else:
                one[i] = plan[i - origin]
        plan_times = []
        for s in starts[:200]:
            t0 = time.perf_counter_ns()
            mm._plan(q[s - 5:s], args.burst)
            plan_times.append(time.perf_counter_ns() - t0)
        rows.append((f"plan of a {args.burst}-miss burst: MotionMatch ({engine} query)",
                     f"{np.median(plan_times) / 1e3:.1f} us",
                     f"{np.percentile(plan_times, 99) / 1e3:.1f} us",
                     f"once per burst; {np.median(plan_times) / 1e3 / args.burst:.1f} us per "
                     f"missed slot"))
        check(np.array_equal(batch, one), f"MotionMatch ({engine}): batch form == plans per burst "
              f"bit for bit over {missed.sum()} misses (max |diff| {np.abs(batch - one).max():.1e})")

    print("| measure | value | p99 / time | note |")
    print("|---|---|---|---|")
    for row in rows:
        print("| " + " | ".join(row) + " |")
    check.exit_on_failure()


if __name__ == "__main__":
    main()
