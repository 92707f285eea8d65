"""Cost of a missed tick: RecoveryCore.tick (fast tick and stream path) vs the compiled kernel.

One run, VAR(``--lags``) on 6 joints trained on the experienced synthetic operator, two policies:
the paper's plain rule and the calibrated ``auto`` policy (fade with coast and the window guard,
limits, stabilise; :func:`foreco.recovery.calibrate`). The inexperienced operator's stream
(``--n`` commands) runs through a loss pattern of short bursts (1 to 8 misses, 3 to 12 on-time
commands apart, seeded), so most misses forecast.

- *tick, fast*: ``RecoveryCore.tick`` of a missed slot with the default engine (the compiled step
  of :mod:`foreco.recovery.fast_tick`), timed call by call (``perf_counter_ns`` around each
  missed tick, on-time slots untimed, the garbage collector off as in ``timeit``), mean per
  missed tick, best of ``--repeats`` runs;
- *tick, stream*: the same with ``engine="stream"`` (the :class:`RecoveryStream` path, the one
  before the fast tick), best of ``--stream-repeats``;
- *kernel*: the compiled batch kernel over the same stream and pattern
  (:func:`~foreco.recovery.policy_kernel.policy_recovery`, engine ``"numba"``: the whole stream
  in one call), its time divided by the missed slots (per forecast), best of ``--repeats``.

The ratio is tick (fast) / kernel per missed slot. *step alone* calls the compiled step of a missed
slot directly, without the core around it: the floor of any tick made from Python (numba's call
overhead), which a plain VAR's kernel forecast (a fraction of a microsecond) sits far below.
The three paths are checked to execute the same commands, statuses and counters bit for bit
(exit status 1 if not). numba's compilation or cache load is done before any timing.
Run: ``python benchmarks/bench_tick.py``; ``--json PATH``
writes the results.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy: one thread

import argparse  # noqa: E402
import gc  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from timing import best_of  # noqa: E402


def burst_pattern(n: int, rng: np.random.Generator) -> np.ndarray:
    """Missed slots: bursts of 1 to 8, 3 to 12 on-time slots apart, none in the first 10."""
    missed = np.zeros(n, dtype=bool)
    i = 10
    while i < n:
        length = int(rng.integers(1, 9))
        missed[i:i + length] = True
        i += length + int(rng.integers(3, 13))
    return missed


def run_core(q, missed, forecaster, policy, period, engine):
    """One pass of a RecoveryCore; returns (mean us per missed tick, executed, status, counters)."""
    from foreco.recovery import RecoveryCore

    core = RecoveryCore(forecaster, period, initial=q[0], policy=policy, engine=engine)
    rows, flags = list(q), missed.tolist()
    on_command, tick, clock = core.on_command, core.tick, time.perf_counter_ns
    out = []
    total = count = 0
    gc.collect()
    gc.disable()  # as timeit does: a collection is not the tick's cost (the agent freezes gc)
    for i, miss in enumerate(flags):
        if miss:
            t0 = clock()
            result = tick(i)
            total += clock() - t0
            count += 1
        else:
            on_command(i, rows[i], i * period + 0.001)
            result = tick(i)
        out.append(result)
    gc.enable()
    executed = np.array([r[0] for r in out])
    status = np.array([int(r[1]) for r in out], dtype=np.int8)
    return total / count / 1e3, executed, status, core.counters, core.engine, core


def step_alone_us(core, repeats: int) -> float:
    """The compiled step of a missed slot called directly (no RecoveryCore around it): the
    floor of a tick from Python, mostly numba's call overhead; best of ``repeats``."""
    import timeit

    kernel = core._fast
    step, f, s, dummy = kernel.step, kernel.f, kernel.s, kernel.dummy
    number = 20_000
    return min(timeit.repeat(lambda: step(f, s, dummy, False), number=number,
                             repeat=repeats)) / number * 1e6


def main(argv=None) -> int:
    import foreco
    from foreco.data import synthetic_operator
    from foreco.forecast import VAR
    from foreco.recovery import RecoveryPolicy
    from foreco.recovery.calibrate import calibrate
    from foreco.recovery.policy_kernel import policy_recovery

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=20_000, help="commands in the stream")
    parser.add_argument("--lags", type=int, default=5)
    parser.add_argument("--period", type=float, default=0.02)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--stream-repeats", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", help="write the results here")
    args = parser.parse_args(argv)
    period = args.period
    train = synthetic_operator("experienced", n_commands=20_000, period_s=period, seed=args.seed)
    validation = synthetic_operator("experienced", n_commands=6000, period_s=period,
                                    seed=args.seed + 5)
    q = np.ascontiguousarray(synthetic_operator("inexperienced", n_commands=args.n,
                                                period_s=period, seed=args.seed + 1).q)
    var = VAR(lags=args.lags).fit(train)
    policies = {"plain": RecoveryPolicy(), "auto": calibrate(var, validation, period)}
    missed = burst_pattern(len(q), np.random.default_rng(args.seed))
    print(f"foreco {foreco.__version__}, Python {platform.python_version()}, numpy "
          f"{np.__version__}, {platform.machine()}, {os.cpu_count()} CPUs; VAR({args.lags}) x "
          f"{q.shape[1]} joints, {len(q):,} slots, {int(missed.sum()):,} missed (bursts of 1 "
          f"to 8); load average {os.getloadavg()[0]:.1f}")
    ok, results = True, {}
    print(f"{'policy':<7} {'tick fast (us)':>14} {'tick stream (us)':>16} {'kernel/miss (us)':>16} "
          f"{'fast/kernel':>11} {'stream/fast':>11} {'step alone (us)':>15}  bit-identical")
    for name, policy in policies.items():
        run_core(q[:300], missed[:300], var, policy, period, "auto")  # warm-up: numba
        policy_recovery(q[:300], missed[:300], q[0], var, policy, period, "numba")
        fast = [run_core(q, missed, var, policy, period, "auto") for _ in range(args.repeats)]
        stream = [run_core(q, missed, var, policy, period, "stream")
                  for _ in range(args.stream_repeats)]
        kernel = policy_recovery(q, missed, q[0], var, policy, period, "numba")
        t_kernel = best_of(lambda p=policy: policy_recovery(q, missed, q[0], var, p, period,
                                                            "numba"), args.repeats)
        t_fast, t_stream = min(r[0] for r in fast), min(r[0] for r in stream)
        per_miss = t_kernel / int(missed.sum()) * 1e6
        t_step = step_alone_us(fast[0][5], args.repeats) if fast[0][4] == "numba" else None
        same = all(np.array_equal(r[1], stream[0][1]) and np.array_equal(r[2], stream[0][2])
                   and r[3] == stream[0][3] for r in fast) and \
            np.array_equal(kernel[0], stream[0][1]) and np.array_equal(kernel[1], stream[0][2])
        ok &= same
        results[name] = {"policy": policy.label(), "engine": fast[0][4],
                         "tick_fast_us": t_fast, "tick_stream_us": t_stream,
                         "kernel_per_missed_slot_us": per_miss, "step_alone_us": t_step,
                         "ratio_fast_to_kernel": t_fast / per_miss,
                         "ratio_stream_to_fast": t_stream / t_fast, "bit_identical": same,
                         "tick_fast_runs_us": [r[0] for r in fast],
                         "tick_stream_runs_us": [r[0] for r in stream]}
        print(f"{name:<7} {t_fast:>14.2f} {t_stream:>16.2f} {per_miss:>16.3f} "
              f"{t_fast / per_miss:>10.1f}x {t_stream / t_fast:>10.0f}x "
              f"{(t_step if t_step is not None else float('nan')):>15.2f}  {same}")
    if args.json:
        from foreco.fileio import atomic_write_text

        report = {"foreco_version": foreco.__version__, "python": platform.python_version(),
                  "cpus": os.cpu_count(), "machine": platform.machine(),
                  "config": vars(args), "missed": int(missed.sum()), "results": results}
        atomic_write_text(args.json, json.dumps(report, indent=2) + "\n")
    if not ok:
        print("FAILED: the paths differ")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
