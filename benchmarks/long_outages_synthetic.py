"""Long outages on the built-in synthetic operators: how far MotionMatch, VAR and Hold get over
bursts of 5, 25, 100 and 491 missed commands (the last: the median longest run of the default
sweep's harshest 25-robot cells on revision 1 of the 802.11 model), forecasts only (no policy).

Protocol (seed ``--seed``, default 0): the sweep's data, the experienced operator
(``synthetic_operator("experienced", seed=0)``, its first ``--train`` commands) trains
MotionMatch (defaults: k = 16, lead = 4; and lead = 0) and VAR(5); ``--bursts`` bursts per
length at random starts of the inexperienced operator (``seed=1``, 20,000 commands) are
forecast from the 50 real commands before them: MotionMatch's plan, VAR's chain, Hold's last
command. Reported: RMSE over the burst (rad, 6 joints), mean over bursts, and Hold / it; and
the bound **best past repetition** (the training window whose future, aligned to the pose,
comes closest: which repetition to follow, known in hindsight) over the first
``--oracle-train`` training commands.

Output: ``long_outages_synthetic.json`` in ``--out`` (default docs/figures) with the
configuration, seed and foreco version; the table to stdout.

Run: ``PYTHONPATH=src python benchmarks/long_outages_synthetic.py`` (about 2 min).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

LENGTHS = (5, 25, 100, 491)


def oracle(train: np.ndarray, history: np.ndarray, truth: np.ndarray) -> float:
    length = len(truth)
    windows = np.lib.stride_tricks.sliding_window_view(train, (length + 1, train.shape[1]))[:, 0]
    best = np.inf
    for block in range(0, len(windows), 4096):       # bounded memory
        part = windows[block:block + 4096]
        aligned = part[:, 1:] - part[:, :1] + history[-1]
        best = min(best, float(np.sqrt(np.mean((aligned - truth) ** 2, axis=(1, 2))).min()))
    return best


def main() -> None:
    import foreco
    from foreco.data import synthetic_operator
    from foreco.fileio import atomic_open
    from foreco.forecast import VAR, MotionMatch

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--train", type=int, default=149_687, help="training commands (the "
                        "sweep's: alpha 0.8 of 187,109)")
    parser.add_argument("--oracle-train", type=int, default=40_000)
    parser.add_argument("--bursts", type=int, default=150)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("docs/figures"))
    args = parser.parse_args()
    started = time.time()
    train = synthetic_operator("experienced", seed=0).q[:args.train]
    test = synthetic_operator("inexperienced", n_commands=20_000, seed=1).q
    models = {"MotionMatch (lead 4, the default)": MotionMatch(k=16).fit(train),
              "MotionMatch (lead 0)": MotionMatch(k=16, lead=0).fit(train),
              "VAR(5) chain": VAR(lags=5).fit(train)}
    rng = np.random.default_rng(args.seed)
    rows = {}
    for length in LENGTHS:
        errors = {"Hold": [], **{name: [] for name in models}, "best past repetition": []}
        for _ in range(args.bursts):
            s = int(rng.integers(50, len(test) - length))
            history, truth = test[s - 50:s], test[s:s + length]
            errors["Hold"].append(np.sqrt(np.mean((history[-1] - truth) ** 2)))
            for name, model in models.items():
                x = model.plan(history, length)
                errors[name].append(np.sqrt(np.mean((x - truth) ** 2)))
            errors["best past repetition"].append(oracle(train[:args.oracle_train], history,
                                                         truth))
        hold = float(np.mean(errors["Hold"]))
        rows[length] = {name: {"rmse_rad": float(np.mean(e)), "hold_ratio": hold / float(np.mean(e))}
                        for name, e in errors.items()}
        print(f"  {length} commands: done ({time.time() - started:.0f} s)", flush=True)
    names = list(rows[LENGTHS[0]])
    print(f"\nforeco {foreco.__version__}, seed {args.seed}, {args.bursts} bursts per length, "
          f"train {args.train} commands ({len(models['MotionMatch (lead 0)'].last_)} windows)\n")
    print("| burst | " + " | ".join(names) + " |")
    print("|---|" + "---|" * len(names))
    for length, row in rows.items():
        print(f"| {length} ({length * 0.02:.1f} s) | " + " | ".join(
            f"{row[n]['rmse_rad']:.4f} ({row[n]['hold_ratio']:.2f}x)" for n in names) + " |")
    args.out.mkdir(parents=True, exist_ok=True)
    record = {"foreco": foreco.__version__, "seed": args.seed, "bursts": args.bursts,
              "train_commands": args.train, "oracle_train_commands": args.oracle_train,
              "rows": {str(k): v for k, v in rows.items()}}
    with atomic_open(args.out / "long_outages_synthetic.json") as f:
        f.write(json.dumps(record, indent=1).encode())
    print(f"\nwrote {args.out / 'long_outages_synthetic.json'} ({time.time() - started:.0f} s)")


if __name__ == "__main__":
    main()
