"""VAR fit and one-step forecast: foreco vs statsmodels on the same data, in one run.

Baseline: ``statsmodels.tsa.api.VAR(y).fit(R)`` and ``results.forecast(history, 1)``.
Data: the first 80 % of the built-in experienced operator (about 150k x 6), R = 20.
Prints medians, p99 and the ratios baseline / foreco (> 1: foreco is faster).

Run: ``make bench`` (or ``python benchmarks/bench_var.py --lags 20 --repeats 5``).
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np
from timing import timed


def _time_calls(fn, n: int) -> np.ndarray:
    out = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter_ns()
        fn()
        out[i] = time.perf_counter_ns() - t0
    return out / 1e3  # microseconds


def main() -> None:
    import statsmodels
    from statsmodels.tsa.api import VAR as StatsmodelsVAR

    import foreco
    from foreco.data import synthetic_operator
    from foreco.forecast import VAR

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lags", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=5, help="fits per library")
    parser.add_argument("--calls", type=int, default=20_000, help="one-step forecasts per library")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    y = synthetic_operator("experienced", seed=args.seed).split(0.8)[0].q
    print(f"foreco {foreco.__version__}, statsmodels {statsmodels.__version__}, numpy "
          f"{np.__version__}, Python {platform.python_version()}; data {y.shape}, R={args.lags}, "
          f"seed {args.seed}")

    fit_ours = np.array([timed(lambda: VAR(lags=args.lags).fit(y)) for _ in range(args.repeats)])
    fit_sm = np.array([timed(lambda: StatsmodelsVAR(y).fit(args.lags, trend="c"))
                       for _ in range(args.repeats)])
    ours = VAR(lags=args.lags).fit(y)
    ref = StatsmodelsVAR(y).fit(args.lags, trend="c")
    max_diff = float(np.abs(ours.coef_ - ref.coefs).max())

    rng = np.random.default_rng(args.seed)
    starts = rng.integers(args.lags, len(y), size=args.calls)
    windows = [np.ascontiguousarray(y[s - args.lags:s]) for s in starts]
    it = iter(range(10**9))
    sm_t = _time_calls(lambda: ref.forecast(windows[next(it) % args.calls], 1), args.calls)
    it = iter(range(10**9))
    api_t = _time_calls(lambda: ours.predict(windows[next(it) % args.calls], 1), args.calls)
    it = iter(range(10**9))
    hot_t = _time_calls(lambda: ours._predict_next(windows[next(it) % args.calls]), args.calls)

    print(f"\nfit (s, median of {args.repeats}): statsmodels {np.median(fit_sm):.3f}, "
          f"foreco {np.median(fit_ours):.3f}  -> ratio {np.median(fit_sm) / np.median(fit_ours):.1f}x"
          f"   (max |coef diff| {max_diff:.1e})")
    print(f"one-step forecast (us, {args.calls} calls):")
    print(f"  {'':28s}{'median':>10s}{'p99':>10s}{'ratio med':>11s}{'ratio p99':>11s}")
    for name, t in (("statsmodels forecast()", sm_t), ("foreco predict() (API)", api_t),
                    ("foreco recovery hot path", hot_t)):
        print(f"  {name:28s}{np.median(t):10.2f}{np.percentile(t, 99):10.2f}"
              f"{np.median(sm_t) / np.median(t):10.1f}x{np.percentile(sm_t, 99) / np.percentile(t, 99):10.1f}x")


if __name__ == "__main__":
    main()
