"""MotionMatch vs Hold vs VAR(5) over controlled bursts of misses on the real Piper recording.

Train on the first 80 % of the 55 episodes (in order), test on the rest. For each burst length
(25, 50, 100 misses), ``--bursts`` bursts placed at random starts inside the test episodes
(seed 0; a burst lies wholly inside one episode, after at least 5 commands of it): each model
forecasts the whole burst chained (``predict(history, length)``, forecasts fed back), and the
RMSE over the burst's commands and joints is reported in radians (load_recording converts the
recorded degrees; the 6 arm joints, gripper left out), mean
over bursts. Every MotionMatch setting run is printed (k = 16 is the default; the others are
shown, not picked).

Run: ``python benchmarks/motion_match_piper.py``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

PIPER = (Path(__file__).resolve().parents[2] / "shared" / "data" / "real"
         / "piper-leader-follower" / "dataset")


def main() -> None:
    import argparse

    from foreco.data import load_recording
    from foreco.forecast import VAR, Hold, MotionMatch

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bursts", type=int, default=200)
    args = parser.parse_args()
    episodes = load_recording(PIPER)
    n = int(round(0.8 * len(episodes)))
    train, test = episodes[:n], [e.q for e in episodes[n:]]
    models = {"Hold": Hold().fit(train), "VAR(5)": VAR(lags=5).fit(train)}
    for k in (1, 8, 32):
        models[f"MotionMatch(k={k}, lead=0)"] = MotionMatch(lags=5, k=k, lead=0).fit(train)
    print(f"{len(train)} training episodes ({sum(len(e.q) for e in train)} commands), "
          f"{len(test)} test episodes ({sum(map(len, test))} commands), {episodes[0].period_s * 1e3:.1f} "
          f"ms period, joints {list(episodes[0].joint_names)}; {args.bursts} bursts per length, "
          "seed 0\n")
    rng = np.random.default_rng(0)
    print("RMSE over the burst [rad], mean over bursts\n")
    print("| burst | " + " | ".join(models) + " |")
    print("|---|" + "---|" * len(models))
    for length in (25, 50, 100):
        fits = [k for k, e in enumerate(test) if len(e) >= 5 + length]
        errors = {name: [] for name in models}
        for _ in range(args.bursts):
            k = fits[int(rng.integers(len(fits)))]
            start = int(rng.integers(5, len(test[k]) - length + 1))
            truth = test[k][start:start + length]
            for name, model in models.items():
                forecast = model.predict(test[k][:start], length)
                errors[name].append(np.sqrt(np.mean((forecast - truth) ** 2)))
        print(f"| {length} ({len(fits)} episodes long enough) | "
              + " | ".join(f"{np.mean(e):.2f}" for e in errors.values()) + " |")


if __name__ == "__main__":
    main()
