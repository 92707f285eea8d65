"""Recovery core: compiled batch path vs numpy batch path vs step-wise RecoveryCore, in one run.

One run of the interference sweep's recovery stage: the inexperienced synthetic operator
(``--n`` commands, default the full 187,109) through a loss channel with ~25 % misses, for the
sweep's two policies, Hold and VAR(``--lags``) trained on the experienced operator. Two
channels: independent losses and Gilbert-Elliott bursts with the same loss rate. Reported as
command-steps (slots) per second, single-threaded (BLAS/OpenMP pinned to one thread), so per
core:

- compiled batch: ``simulate_detailed(engine="numba")`` (best of ``--repeats``);
- numpy batch: ``simulate_detailed(engine="python")``, the no-numba path (best of
  ``--python-repeats``);
- previous loop: the batch path before the compiled kernel, one ``_predict_next`` call per miss
  (VAR only; Hold was and is a vectorised forward fill), best of ``--stepwise-repeats``, for
  reference;
- step-wise: a :class:`RecoveryCore` fed ``on_command``/``tick`` in time order as
  ``tests/recovery/test_core.py::run_stepwise`` does; the event list is built and sorted before
  the clock starts, so only the core's calls are timed (best of ``--stepwise-repeats`` over
  ``--stepwise-n`` commands, the first of the trajectory; the rate is per command-step, so it
  scales linearly).

A policy case follows: ``var+fade+limits+stabilise`` (fade with ``coast`` and ``guard_window``,
limits from the data as the sweep builds them, :meth:`JointLimits.for_data`) over the same stream
and channels, the compiled policy kernel (``simulate_detailed(engine="numba")``, best of
``--repeats``) against the Python :class:`RecoveryStream` path (``engine="python"``, best of
``--policy-python-repeats``), with the ratio; the two are checked to agree bit for bit
(commands, status, counters).

Batch timings include the input validation of ``simulate_detailed``, as a sweep would call it.
The numba compilation (or the load of its on-disk cache) is done by a warm-up call before any
timing and is excluded. The paths are checked to execute the same trajectory (bit for bit;
the previous loop to rounding); the benchmark exits 1 when a check fails.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy: one thread, so rates are per core

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
from timing import Checks, best_of  # noqa: E402


def previous_loop(q: np.ndarray, delays: np.ndarray, forecaster: Any,
                  deadline: float) -> np.ndarray:
    """The batch path as it was: a Python loop over the misses, one ``_predict_next`` each."""
    executed = q.copy()
    lags = forecaster.history_length
    for i in np.flatnonzero(delays > deadline):
        if i < lags:
            executed[i] = executed[i - 1] if i else q[0]
        else:
            executed[i] = forecaster._predict_next(executed[i - lags:i])
    return executed


def stepwise(q: np.ndarray, delays: np.ndarray, forecaster: Any, period: float,
             deadline: float) -> tuple[float, np.ndarray, np.ndarray]:
    """Time a RecoveryCore over the stream; returns (seconds, executed, status)."""
    from foreco.recovery import RecoveryCore

    events = []  # (time, kind, seq): kind 0 = arrival before kind 1 = tick at equal times
    for i, delay in enumerate(delays.tolist()):
        if delay != float("inf"):
            events.append((i * period + delay, 0, i))
        events.append((i * period + deadline, 1, i))
    events.sort()
    rows = list(q)
    core = RecoveryCore(forecaster, period, deadline, initial=q[0])
    on_command, tick = core.on_command, core.tick
    out: list[Any] = []
    append = out.append
    t0 = time.perf_counter()
    for t, kind, seq in events:
        if kind == 0:
            on_command(seq, rows[seq], t)
        else:
            append(tick(seq, t))
    elapsed = time.perf_counter() - t0
    return elapsed, np.array([o[0] for o in out]), np.array([int(o[1]) for o in out], np.int8)


def main() -> None:
    import numba
    import scipy

    import foreco
    from foreco.channel.losses import gilbert_elliott, independent_losses
    from foreco.data import synthetic_operator
    from foreco.forecast import VAR, Hold
    from foreco.recovery import simulate_detailed

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=187_109, help="commands in the test trajectory")
    parser.add_argument("--train-n", type=int, default=187_109, help="commands to train VAR on")
    parser.add_argument("--lags", type=int, default=5, help="VAR history length R")
    parser.add_argument("--p-loss", type=float, default=0.25, help="loss probability")
    parser.add_argument("--burst", type=float, default=5.0, help="Gilbert-Elliott mean burst")
    parser.add_argument("--delay", type=float, default=0.005, help="delay of delivered commands")
    parser.add_argument("--period", type=float, default=0.02, help="Omega in seconds")
    parser.add_argument("--repeats", type=int, default=7, help="repeats of the compiled timing")
    parser.add_argument("--python-repeats", type=int, default=3)
    parser.add_argument("--stepwise-n", type=int, default=187_109,
                        help="commands timed through the step-wise core (first of the stream)")
    parser.add_argument("--stepwise-repeats", type=int, default=2,
                        help="repeats of the step-wise core and the previous loop (best of)")
    parser.add_argument("--policy-python-repeats", type=int, default=1,
                        help="repeats of the Python stream in the policy case")
    parser.add_argument("--sweep-steps", type=float, default=4.5e9)
    parser.add_argument("--cores", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    print(f"python {platform.python_version()}, numpy {np.__version__}, scipy "
          f"{scipy.__version__}, numba {numba.__version__}, foreco {foreco.__version__}; "
          f"seed {args.seed}; {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} logical CPUs; BLAS/OpenMP threads pinned to 1")
    seeds = np.random.SeedSequence(args.seed).spawn(4)
    period, deadline = args.period, args.period  # the paper's tau = 0
    test = synthetic_operator("inexperienced", n_commands=args.n, period_s=period, seed=seeds[0])
    train = synthetic_operator("experienced", n_commands=args.train_n, period_s=period,
                               seed=seeds[1])
    q = np.ascontiguousarray(test.q)
    n = len(q)
    var = VAR(lags=args.lags).fit(train)
    policies = {"Hold": Hold().fit(train), f"VAR({args.lags})": var}
    p_bg = 1.0 / args.burst
    p_gb = p_bg * args.p_loss / (1.0 - args.p_loss)  # stationary bad fraction = p_loss
    channels = {
        f"independent losses p={args.p_loss:g}":
            independent_losses(n, args.p_loss, np.random.default_rng(seeds[2]), args.delay),
        f"Gilbert-Elliott, mean burst {args.burst:g}, loss {args.p_loss:g}":
            gilbert_elliott(n, p_gb, p_bg, np.random.default_rng(seeds[3]), delay_s=args.delay),
    }
    m = min(args.stepwise_n, n)
    print(f"test: inexperienced operator, {n:,} commands x {q.shape[1]} joints; VAR({args.lags}) "
          f"trained on {len(train.q):,} experienced-operator commands (spectral radius "
          f"{var.spectral_radius_:.4f}); deadline {deadline * 1e3:g} ms; step-wise timed on the "
          f"first {m:,} commands{' (scaled per command-step)' if m < n else ''}")
    # warm-up, excluded from every timing: numba compiles (or loads its cache) here
    for model in policies.values():
        simulate_detailed(q[:100], np.zeros(100), model, deadline, engine="numba")

    def rate(t: float, steps: int = n) -> float:
        return steps / t

    summary: dict[str, dict[str, float]] = {}
    check = Checks("bench_recovery")
    for channel, delays in channels.items():
        missed = delays > deadline
        print(f"\n== {channel}: {missed.mean():.2%} missed, longest run "
              f"{_longest_run(missed)} ==")
        print(f"{'policy':<8} {'path':<44} {'command-steps/s':>16} {'time':>11}")
        for name, model in policies.items():
            def run(engine: str, model: Any = model, delays: np.ndarray = delays) -> Any:
                return simulate_detailed(q, delays, model, deadline, engine=engine)

            compiled_result, numpy_result = run("numba"), run("python")
            t_nb = best_of(lambda: run("numba"), args.repeats)
            t_py = best_of(lambda: run("python"), args.python_repeats)
            sw_runs = [stepwise(q[:m], delays[:m], model, period, deadline)
                       for _ in range(max(1, args.stepwise_repeats))]
            t_sw = min(r[0] for r in sw_runs)
            _, sw_exec, sw_status = sw_runs[0]
            s = args.stepwise_repeats
            rows = [("compiled batch (numba, best of %d)" % args.repeats, t_nb, n),
                    ("numpy batch (no numba, best of %d)" % args.python_repeats, t_py, n)]
            if not isinstance(model, Hold):
                old = previous_loop(q, delays, model, deadline)
                t_old = best_of(lambda: previous_loop(q, delays, model, deadline), s)
                rows.append((f"previous loop, _predict_next per miss (best of {s})", t_old, n))
            rows.append((f"step-wise RecoveryCore (best of {s}, {m:,} commands)", t_sw, m))
            for label, t, steps in rows:
                print(f"{name:<8} {label:<44} {rate(t, steps):>16,.0f} {t * 1e3:>8.1f} ms")
            r_sw = rate(t_sw, m)
            print(f"{name:<8} ratio compiled / step-wise {rate(t_nb) / r_sw:,.0f}x, numpy / "
                  f"step-wise {rate(t_py) / r_sw:,.0f}x, compiled / numpy "
                  f"{t_py / t_nb:.1f}x")
            same = (np.array_equal(compiled_result.executed, numpy_result.executed)
                    and np.array_equal(compiled_result.status, numpy_result.status)
                    and np.array_equal(compiled_result.executed[:m], sw_exec)
                    and np.array_equal(compiled_result.status[:m], sw_status))
            note = f"compiled == numpy == step-wise (bit for bit): {same}"
            if not isinstance(model, Hold):
                diff = np.max(np.abs(old - compiled_result.executed))
                note += f"; max |compiled - previous loop| {diff:.1e} rad (summation order)"
            print(f"{'':<8} {note}")
            check(same, f"{name}, {channel}: compiled == numpy == step-wise, bit for bit")
            if not isinstance(model, Hold):
                check(diff < 1e-6, f"{name}, {channel}: compiled == previous loop to rounding "
                      f"(chained forecasts amplify it; max |diff| {diff:.1e} < 1e-6 rad)")
            summary.setdefault(channel, {})
            summary[channel].update({f"{name} compiled": rate(t_nb),
                                     f"{name} numpy": rate(t_py), f"{name} step-wise": r_sw})

    policy_case(q, channels, var, [train, test], args, deadline, period, check)

    steps, cores = args.sweep_steps, args.cores
    print(f"\n== recovery cost of the full sweep: {steps:.2g} command-steps, half Hold, half VAR, "
          f"on {cores} cores (independent runs, linear scaling assumed) ==")
    for channel, rates in summary.items():
        parts = []
        for path in ("compiled", "numpy", "step-wise"):
            core_s = sum(steps / 2 / r for k, r in rates.items() if k.endswith(" " + path))
            parts.append(f"{path} {core_s / cores / 60:,.1f} min")
        print(f"{channel}: " + ", ".join(parts))
    print("numba warm-up (compilation or cache load) excluded from all timings")
    check.exit_on_failure()


def policy_case(q: np.ndarray, channels: dict[str, np.ndarray], var: Any, recordings: list,
                args: argparse.Namespace, deadline: float, period: float,
                check: Checks) -> None:
    """``var+fade+limits+stabilise``: the compiled policy kernel against the Python stream."""
    from foreco.recovery import JointLimits, parse_variant, simulate_detailed

    label = "var+fade+limits+stabilise"
    limits = JointLimits.for_data("niryo_one", recordings)
    _, policy = parse_variant(label, options={"fade": {"coast": True, "guard_window": True}},
                              limits=limits)
    n = len(q)
    # warm-up, excluded: the policy kernel compiles (or loads its cache) here
    simulate_detailed(q[:100], np.zeros(100), var, deadline, engine="numba", policy=policy,
                      period_s=period)
    print(f"\n== policy {label} (fade coast + guard_window, limits for the data), VAR"
          f"({args.lags}), {n:,} commands ==")
    print(f"{'channel':<44} {'path':<34} {'command-steps/s':>16} {'time':>11}")
    for channel, delays in channels.items():
        def run(engine: str, delays: np.ndarray = delays) -> Any:
            return simulate_detailed(q, delays, var, deadline, engine=engine, policy=policy,
                                     period_s=period)

        compiled_result, stream_result = run("numba"), run("python")
        t_nb = best_of(lambda: run("numba"), args.repeats)
        t_py = best_of(lambda: run("python"), args.policy_python_repeats)
        for path, t in ((f"compiled policy kernel (best of {args.repeats})", t_nb),
                        (f"Python RecoveryStream (best of {args.policy_python_repeats})", t_py)):
            print(f"{channel[:44]:<44} {path:<34} {n / t:>16,.0f} {t * 1e3:>8.1f} ms")
        c = compiled_result.counters
        same = (np.array_equal(compiled_result.executed, stream_result.executed)
                and np.array_equal(compiled_result.status, stream_result.status)
                and c == stream_result.counters)
        print(f"{'':<44} ratio compiled / Python stream {t_py / t_nb:,.0f}x; compiled == stream "
              f"(commands, status, counters, bit for bit): {same}")
        check(same, f"policy, {channel}: compiled kernel == Python stream, bit for bit")
        print(f"{'':<44} counters: forecast {c.forecast:,}, hold {c.hold:,}, stopped "
              f"{c.stopped:,}, limited {c.limited:,}, beyond_limits {c.beyond_limits:,}, guarded "
              f"{c.guarded:,}, longest burst {c.longest_burst}")


def _longest_run(mask: np.ndarray) -> int:
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return int((stops - starts).max(initial=0))


if __name__ == "__main__":
    main()
