"""The paper's timing table on this machine: training time and inference time per command of
every forecaster, with Hold, foreco's VAR and statsmodels' VAR as baselines in the same run.

Data: the first 80 % of the built-in experienced operator (about 150k x 6 commands), each model
at the R the demo's accuracy experiment picks (VAR 5, Kalman 10, ES 10, Seq2Seq 5). Inference is
one ``_predict_next`` call on a window (the recovery core's hot path), median and p99 over
``--calls`` calls, and one public ``predict(window)`` call, median over the same windows; the
ratio columns are statsmodels VAR's median over the model's, for the hot path and for
``predict()`` (> 1: faster than the statsmodels baseline, which is timed the same way on the
same windows). Training is best of ``--fit-repeats`` for every model and the baseline
(Seq2Seq: one run, said in its row). The benchmark exits 1 when a model's hot path disagrees
with its ``predict()``, or foreco's VAR(5) with statsmodels'. Seq2Seq (torch, the ``lstm``
extra) trains for ``--epochs`` epochs on ``--max-windows`` windows with the fused tanh LSTM and the
paper's ReLU LSTM. OnlineVAR also reports the cost of one recursive-least-squares update
(``observe``).

Run: ``python benchmarks/bench_forecasters.py`` (``make bench`` runs it).
"""

from __future__ import annotations

import argparse
import importlib.util
import platform

import numpy as np
from timing import Checks, best_of, per_call_us as _per_call_us


def _models(args: argparse.Namespace) -> list[tuple[str, dict]]:
    models = [("hold", {}), ("ma", {"lags": 2}), ("var", {"lags": 5}), ("cv", {}),
              ("kalman", {"lags": 10}), ("es", {"lags": 10}), ("online_var", {"lags": 5})]
    if importlib.util.find_spec("torch") is not None and not args.no_torch:
        common = {"lags": 5, "epochs": args.epochs, "max_windows": args.max_windows,
                  "show_progress": False}
        models += [("seq2seq", {**common, "activation": "tanh"}),
                   ("seq2seq", {**common, "activation": "relu"})]
    return models


def main() -> None:
    import statsmodels
    from statsmodels.tsa.api import VAR as StatsmodelsVAR

    import foreco
    from foreco.experiments.datasets import DatasetConfig, operator_datasets
    from foreco.forecast import make_forecaster, registered_forecasters

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=5000, help="inference calls per model")
    parser.add_argument("--fit-repeats", type=int, default=3, help="fits per model (best of)")
    parser.add_argument("--epochs", type=int, default=2, help="Seq2Seq training epochs")
    parser.add_argument("--max-windows", type=int, default=50_000,
                        help="Seq2Seq training windows")
    parser.add_argument("--no-torch", action="store_true", help="skip Seq2Seq")
    args = parser.parse_args()

    experienced, _ = operator_datasets(DatasetConfig(), show_progress=False)
    y = experienced.split(0.8)[0].q
    rng = np.random.default_rng(0)
    origins = rng.integers(25, len(y) - 1, size=args.calls)
    print(f"foreco {foreco.__version__}, statsmodels {statsmodels.__version__}, numpy "
          f"{np.__version__}, Python {platform.python_version()}; training data {y.shape}, "
          f"{args.calls} inference calls per model, seed 0\n")
    check = Checks("bench_forecasters")

    def windows_for(lags: int) -> list[np.ndarray]:
        return [np.ascontiguousarray(y[o - lags:o]) for o in origins]

    fit_s = best_of(lambda: StatsmodelsVAR(y).fit(5), args.fit_repeats)
    sm = StatsmodelsVAR(y).fit(5)
    sm_windows = windows_for(5)
    it = iter(sm_windows)
    sm_us = _per_call_us(lambda: sm.forecast(next(it), 1), args.calls)
    baseline = float(np.median(sm_us))
    rows = [("statsmodels VAR (R=5)", fit_s, baseline, float(np.percentile(sm_us, 99)),
             baseline, f"forecast(), fit best of {args.fit_repeats}")]
    known = registered_forecasters()
    scale = float(np.abs(y).max())
    for name, params in _models(args):
        if name not in known:
            continue
        repeats = 1 if name == "seq2seq" else args.fit_repeats
        fit_s = best_of(lambda: make_forecaster(name, **params).fit(y), repeats)
        model = make_forecaster(name, **params).fit(y)
        lags = model.history_length
        windows = windows_for(lags)
        label = f"{type(model).__name__} (R={lags})"
        sample = windows[:200]
        # before any observe(): the hot path and the public API on the same fitted state
        hot = np.array([model._predict_next(w) for w in sample])
        api = np.array([model.predict(w)[0] for w in sample])
        check(np.allclose(hot, api, rtol=0, atol=1e-9 * scale),
              f"{label}: hot path == predict() on 200 windows (max |diff| "
              f"{np.abs(hot - api).max():.1e})")
        if name == "var":
            theirs = np.array([sm.forecast(w, 1)[0] for w in sample])
            check(np.allclose(api, theirs, rtol=0, atol=1e-9 * scale),
                  f"{label}: predict() == statsmodels VAR forecast() (max |diff| "
                  f"{np.abs(api - theirs).max():.1e})")
        it = iter(windows)
        us = _per_call_us(lambda: model._predict_next(next(it)), args.calls)
        it = iter(windows)
        api_us = _per_call_us(lambda: model.predict(next(it)), args.calls)
        note = f"fit best of {repeats}"
        if name == "seq2seq":
            note = (f"{params['activation']}, {params['epochs']} epochs on "
                    f"{params['max_windows']} windows, fit 1 run")
        if getattr(model, "online", False):
            pairs = iter([(w, y[o]) for w, o in zip(windows, origins)])
            up = _per_call_us(lambda: model.observe(*next(pairs)), min(args.calls, 2000))
            note += f"; observe (RLS update) median {np.median(up):.1f} us"
        rows.append((label, fit_s, float(np.median(us)), float(np.percentile(us, 99)),
                     float(np.median(api_us)), note))

    print("| model | training [s] | hot path median [us] | p99 [us] | "
          "statsmodels VAR / hot path | predict() median [us] | statsmodels VAR / predict() "
          "| note |")
    print("|---|---|---|---|---|---|---|---|")
    for label, fit_s, med, p99, api_med, note in rows:
        print(f"| {label} | {fit_s:.3f} | {med:.1f} | {p99:.1f} | {baseline / med:.2f}x | "
              f"{api_med:.1f} | {baseline / api_med:.2f}x | {note} |")
    check.exit_on_failure()


if __name__ == "__main__":
    main()
