"""VAR fit and one-step forecast: foreco vs statsmodels on the same data, in one run.

Baseline: ``statsmodels.tsa.api.VAR(y).fit(R)`` and ``results.forecast(history, 1)``.
Data: the first 80 % of the built-in experienced operator (about 150k x 6), R = 20.
Fits: best of ``--repeats`` on each side; one-step forecasts: median and p99 of ``--calls``
timed calls on each side, on the same windows. Prints the ratios baseline / foreco (> 1: foreco
is faster). Exits 1 when the two disagree (coefficients, intercept or forecasts).

Run: ``make bench`` (or ``python benchmarks/bench_var.py --lags 20 --repeats 5``).
"""

from __future__ import annotations

import argparse
import platform

import numpy as np
from timing import Checks, best_of, per_call_us as _time_calls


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

    fit_ours = best_of(lambda: VAR(lags=args.lags).fit(y), args.repeats)
    fit_sm = best_of(lambda: StatsmodelsVAR(y).fit(args.lags, trend="c"), args.repeats)
    ours = VAR(lags=args.lags).fit(y)
    ref = StatsmodelsVAR(y).fit(args.lags, trend="c")
    max_diff = float(np.abs(ours.coef_ - ref.coefs).max())
    check = Checks("bench_var")

    rng = np.random.default_rng(args.seed)
    starts = rng.integers(args.lags, len(y), size=args.calls)
    windows = [np.ascontiguousarray(y[s - args.lags:s]) for s in starts]
    it = iter(range(10**9))
    sm_t = _time_calls(lambda: ref.forecast(windows[next(it) % args.calls], 1), args.calls)
    it = iter(range(10**9))
    api_t = _time_calls(lambda: ours.predict(windows[next(it) % args.calls], 1), args.calls)
    it = iter(range(10**9))
    hot_t = _time_calls(lambda: ours._predict_next(windows[next(it) % args.calls]), args.calls)

    print(f"\nfit (s, best of {args.repeats} each): statsmodels {fit_sm:.3f}, "
          f"foreco {fit_ours:.3f}  -> ratio {fit_sm / fit_ours:.1f}x"
          f"   (max |coef diff| {max_diff:.1e})")
    print(f"one-step forecast (us, {args.calls} calls):")
    print(f"  {'':28s}{'median':>10s}{'p99':>10s}{'ratio med':>11s}{'ratio p99':>11s}")
    for name, t in (("statsmodels forecast()", sm_t), ("foreco predict() (API)", api_t),
                    ("foreco recovery hot path", hot_t)):
        print(f"  {name:28s}{np.median(t):10.2f}{np.percentile(t, 99):10.2f}"
              f"{np.median(sm_t) / np.median(t):10.1f}x{np.percentile(sm_t, 99) / np.percentile(t, 99):10.1f}x")
    sample = windows[:200]
    theirs = np.array([ref.forecast(w, 1)[0] for w in sample])
    api = np.array([ours.predict(w, 1)[0] for w in sample])
    hot = np.array([ours._predict_next(w) for w in sample])
    scale = float(np.abs(y).max())
    check(max_diff < 1e-8, f"coefficients equal statsmodels' (max |diff| {max_diff:.1e} < 1e-8)")
    check(np.allclose(ours.intercept_, np.asarray(ref.params)[0], rtol=0, atol=1e-8),
          "intercepts equal statsmodels'")
    check(np.allclose(api, theirs, rtol=0, atol=1e-9 * scale),
          f"predict() equals statsmodels forecast() on 200 windows (max |diff| "
          f"{np.abs(api - theirs).max():.1e})")
    check(np.allclose(hot, api, rtol=0, atol=1e-12 * scale),
          "the recovery hot path equals predict()")
    check.exit_on_failure()


if __name__ == "__main__":
    main()
