"""The paper's timing table on this machine: training time and inference time per command of
every forecaster, with Hold, foreco's VAR and statsmodels' VAR as baselines in the same run.

Data: the first 80 % of the built-in experienced operator (about 150k x 6 commands), each model
at the R the demo's accuracy experiment picks (VAR 5, Kalman 10, ES 10, Seq2Seq 5). Inference is
one ``_predict_next`` call on a window (the recovery core's hot path), median and p99 over
``--calls`` calls; the ratio column is statsmodels VAR's median over the model's (> 1: faster
than the statsmodels baseline). Seq2Seq (torch, the ``lstm`` extra) trains for ``--epochs``
epochs on ``--max-windows`` windows with the fused tanh LSTM and the paper's ReLU LSTM; its
training time is per run of those epochs, stated in the row. OnlineVAR also reports the cost of
one recursive-least-squares update (``observe``).

Run: ``python benchmarks/bench_forecasters.py`` (``make bench`` runs it).
"""

from __future__ import annotations

import argparse
import importlib.util
import platform
import time

import numpy as np
from timing import timed


def _per_call_us(fn, n: int) -> np.ndarray:
    out = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter_ns()
        fn()
        out[i] = time.perf_counter_ns() - t0
    return out / 1e3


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

    fit_s = timed(lambda: StatsmodelsVAR(y).fit(5))
    sm = StatsmodelsVAR(y).fit(5)
    sm_us = _per_call_us(lambda: sm.forecast(y[origins[0] - 5:origins[0]], 1), args.calls)
    baseline = float(np.median(sm_us))
    rows = [("statsmodels VAR (R=5)", fit_s, baseline, float(np.percentile(sm_us, 99)), "")]
    known = registered_forecasters()
    for name, params in _models(args):
        if name not in known:
            continue
        model = make_forecaster(name, **params)
        fit_s = timed(lambda: model.fit(y))
        lags = model.history_length
        windows = [np.ascontiguousarray(y[o - lags:o]) for o in origins]
        it = iter(windows * 2)
        us = _per_call_us(lambda: model._predict_next(next(it)), args.calls)
        note = ""
        if name == "seq2seq":
            note = f"{params['activation']}, {params['epochs']} epochs on {params['max_windows']} windows"
        if getattr(model, "online", False):
            pairs = iter([(w, y[o]) for w, o in zip(windows, origins)])
            up = _per_call_us(lambda: model.observe(*next(pairs)), min(args.calls, 2000))
            note = f"observe (RLS update) median {np.median(up):.1f} us"
        label = f"{type(model).__name__} (R={lags})"
        rows.append((label, fit_s, float(np.median(us)), float(np.percentile(us, 99)), note))

    print("| model | training [s] | inference median [us] | p99 [us] | "
          "statsmodels VAR / model | note |")
    print("|---|---|---|---|---|---|")
    for label, fit_s, med, p99, note in rows:
        print(f"| {label} | {fit_s:.3f} | {med:.1f} | {p99:.1f} | {baseline / med:.2f}x | {note} |")


if __name__ == "__main__":
    main()
