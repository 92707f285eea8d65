"""Long outages on the real Piper recording: Hold, VAR and MotionMatch under their calibrated
policies, over controlled bursts of 5, 25, 50 and 100 missed commands (0.3 to 6.7 s at 15 fps).

Protocol (seed ``--seed``, default 0)
-------------------------------------
* The recording's segments (``load_recording``: 55 episodes, degrees converted to rad, the 6 arm
  joints) in their order: the first 60 % train the models, the next 20 % calibrate the
  policies (:func:`foreco.recovery.calibrate.calibrate`, ``horizon_s`` = ``--horizon-s``,
  default 7 s: after that long without a command the arm is STOPPED; the joint limits are the
  Piper's URDF widened to the validation data), the last 20 % are the test.
* Models and policies, all chosen on the validation episodes (the test is not looked at):
  VAR(5)+auto; MotionMatch+auto with **the fit's index** (k among 8, 16, 32, 64,
  :func:`~foreco.recovery.calibrate.calibrate_among`); and MotionMatch+auto with **a growing
  index**: every (k, recent, lead) of GROWING_KS x RECENTS x LEADS calibrated with
  ``grow=True`` (validation episode i planned with episodes 0 .. i - 1 added to the index), the
  lowest mean error ratio to Hold kept (every candidate's score is in the JSON). "auto (chosen)"
  is the lowest score of the three.
* Then every model is fitted again, same parameters, on train + validation, and runs the policy
  calibrated before (the operator's motion drifts over the session, so the test is matched
  against the most recent episodes). With the growing index, test episode i is forecast by that
  model extended with test episodes 0 .. i - 1 (``MotionMatch.extend``), as ``agent.grow_index``
  does session by session; the earlier test episodes are added whole (as an agent receives them
  over a clean link; a burst's few missing commands would split one into two runs).
* ``--bursts`` bursts per length at random starts inside the test episodes (wholly inside one,
  after at least 15 commands of it). Each burst is one simulation of its episode with exactly
  those slots lost (:func:`foreco.recovery.simulate_detailed`, the policy on). Reported: RMSE
  over the burst's slots and joints (rad) of the executed against the sent commands, mean over
  bursts; the ratio Hold / policy (> 1: better than Hold); and limit violations, the slots
  outside the burst's on-time commands whose executed command the policy's limits would have
  changed (``LimitClamp.allows``), which must be 0.
* Bounds (what limits any forecaster; not policies): **best past repetition**, an oracle that
  knows which window's future, of the episodes the growing index has seen, comes closest to
  this burst (aligned to the pose, as MotionMatch aligns it); **path, not timing**, an oracle that knows the burst's own path
  (every pose the operator passes, and where the burst ends) but not the timing along it: it
  moves along that path at constant speed in joint space.

Outputs (``--out``, default ``docs/figures``): ``long_outages_piper.json`` (every figure, the
configuration, seed and foreco version) and ``long_outage_piper.png`` (one 100-command outage:
the operator, Hold, VAR+auto, and MotionMatch's plan with its +-1 sd band and what its policy
executed). The markdown tables go to stdout.

Run: ``PYTHONPATH=src python benchmarks/long_outages.py`` (about 6 min on one core).
"""

from __future__ import annotations

import argparse
import copy
import json
import time
from pathlib import Path

import numpy as np

PIPER = (Path(__file__).resolve().parents[2] / "shared" / "data" / "real"
         / "piper-leader-follower" / "dataset")
LENGTHS = (5, 25, 50, 100)
KS = (8, 16, 32, 64)
#: MotionMatch's ``recent`` candidates with the growing index (None: every episode seen)
RECENTS = (None, 8, 16)
#: and its ``lead`` candidates (VAR's chain for the first misses, then the matches)
LEADS = (0, 4)
#: its k candidates with the growing index
GROWING_KS = (16, 32, 64)
GROWING = "MotionMatch+auto (growing index)"


def split(segments: list) -> tuple[list, list, list]:
    n = len(segments)
    a, b = int(round(0.6 * n)), int(round(0.8 * n))
    return segments[:a], segments[a:b], segments[b:]


def calibrated(train: list, validation: list, test: list, horizon_s: float, robot: str) -> dict:
    """The models and their calibrated policies; MotionMatch twice: with the fit's index, and
    with the index grown episode by episode (calibrated that way too, ``grow=True``). A model
    is one fitted forecaster, or a list of them, one per test episode (the growing index:
    episode i is forecast with test episodes 0 .. i - 1 added)."""
    from foreco.forecast import VAR, Hold, MotionMatch
    from foreco.recovery.calibrate import calibrate, calibrate_among

    options = dict(robot=robot, horizon_s=horizon_s)
    var_policy = calibrate(VAR(lags=5).fit(train), validation, **options)
    fixed = {f"MotionMatch(k={k}, lead=0)": MotionMatch(lags=5, k=k, lead=0).fit(train)
             for k in KS}
    fixed_name, fixed_policy = calibrate_among(fixed, validation, **options)
    growing = {f"MotionMatch(k={k}, recent={r}, lead={a})":
               MotionMatch(lags=5, k=k, recent=r, lead=a).fit(train)
               for k in GROWING_KS for r in RECENTS for a in LEADS}
    # calibrate_among's choice, each candidate's score kept for the record
    grow_policies = {name: calibrate(m, validation, grow=True, **options)
                     for name, m in growing.items()}
    candidates = {name: p.calibration.score for name, p in grow_policies.items()}
    grow_name = min(candidates, key=candidates.get)
    grow_policy = grow_policies[grow_name]
    scores = {"VAR(5)": var_policy.calibration.score, fixed_name: fixed_policy.calibration.score,
              grow_name + " growing": grow_policy.calibration.score}
    recent = train + validation
    grown = [MotionMatch(**growing[grow_name].get_params()).fit(recent)]
    for episode in test[:-1]:
        grown.append(copy.deepcopy(grown[-1]).extend(episode.q))
    out = {"Hold": (Hold().fit(recent), None),
           "VAR+auto": (VAR(lags=5).fit(recent), var_policy),
           "MotionMatch+auto (fit's index)": (
               MotionMatch(**fixed[fixed_name].get_params()).fit(recent), fixed_policy),
           "MotionMatch+auto (growing index)": (grown, grow_policy)}
    pick = min(scores, key=scores.get)
    out["auto (chosen)"] = out[{"VAR(5)": "VAR+auto", fixed_name: "MotionMatch+auto (fit's index)"}
                               .get(pick, "MotionMatch+auto (growing index)")]
    # per depth on the validation windows: what each model's own chain or plan costs (mean
    # squared joint error, rad^2), the evidence for lead (VAR first, the matches after)
    depths = (1, 3, 5, 10, 25, 50, 100)
    curves = {"Hold": var_policy.calibration.hold, "VAR(5) chain": var_policy.calibration.chain}
    for name in (grow_name, grow_name.replace("lead=4", "lead=0")):
        if name in grow_policies:
            curves[name + " plan"] = grow_policies[name].calibration.chain
    depth_table = {name: {str(k): float(c[k - 1]) for k in depths if k <= len(c)}
                   for name, c in curves.items()}
    return {"models": out, "mm_name": grow_name, "fixed_name": fixed_name, "pick": pick,
            "scores": scores, "growing_candidates": candidates, "depth_table": depth_table}


def model_for(model, episode: int):
    """The forecaster that serves test episode ``episode`` (one, or one per episode)."""
    return model[episode] if isinstance(model, list) else model


def bursts(test: list, length: int, count: int, rng: np.random.Generator) -> list:
    fits = [k for k, e in enumerate(test) if len(e) >= 15 + length]
    out = []
    for _ in range(count):
        k = fits[int(rng.integers(len(fits)))]
        out.append((k, int(rng.integers(15, len(test[k]) - length + 1))))
    return out


def run_burst(model, policy, segment, start: int, length: int) -> tuple[np.ndarray, int]:
    from foreco.recovery import simulate_detailed
    from foreco.recovery.policy import LimitClamp

    q = segment.q
    delays = np.zeros(len(q))
    delays[start:start + length] = np.inf
    result = simulate_detailed(q, delays, model, 0.0, policy=policy, period_s=segment.period_s,
                               engine="auto")
    violations = 0
    if policy is not None and policy.limits is not None:
        clamp = LimitClamp(policy.limits, segment.period_s)
        x = np.vstack([q[:1], q[:1], result.executed])
        inside = clamp.allows(x[2:], x[1:-1], x[:-2])
        injected = np.ones(len(q), dtype=bool)
        injected[:start] = False                      # the operator's own motion before it
        violations = int(np.count_nonzero(~inside & injected & (result.status != 0)))
    return result.executed[start:start + length], violations


def oracle_repetition(train_q: list, history: np.ndarray, truth: np.ndarray) -> float:
    best, length = np.inf, len(truth)
    for q in train_q:
        if len(q) <= length:
            continue
        windows = np.lib.stride_tricks.sliding_window_view(q, (length + 1, q.shape[1]))[:, 0]
        aligned = windows[:, 1:] - windows[:, :1] + history[-1]
        errors = np.sqrt(np.mean((aligned - truth) ** 2, axis=(1, 2)))
        best = min(best, float(errors.min()))
    return best


def oracle_path(history: np.ndarray, truth: np.ndarray) -> float:
    path = np.vstack([history[-1:], truth])
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    if arc[-1] <= 0:
        return float(np.sqrt(np.mean((path[1:] - truth) ** 2)))
    target = arc[-1] * np.arange(1, len(truth) + 1) / len(truth)
    moved = np.stack([np.interp(target, arc, path[:, j]) for j in range(path.shape[1])], axis=1)
    return float(np.sqrt(np.mean((moved - truth) ** 2)))


def figure(setup: dict, test: list, burst: tuple[int, int], length: int, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k, start = burst
    seg = test[k]
    q, period = seg.q, seg.period_s
    t = np.arange(len(q)) * period
    models = setup["models"]
    mm, mm_policy = models[GROWING]
    mm = model_for(mm, k)
    plan, spread = mm.plan_with_spread(q[:start], length)
    runs = {name: run_burst(model_for(models[name][0], k), models[name][1], seg, start, length)[0]
            for name in ("Hold", "VAR+auto", GROWING)}
    moving = np.argsort(np.ptp(q[start:start + length], axis=0))[::-1][:3]
    lo, hi = max(0, start - 30), min(len(q), start + length + 30)
    fig, axes = plt.subplots(len(moving), 1, figsize=(9, 7.5), sharex=True)
    burst_t = t[start:start + length]
    for ax, j in zip(axes, moving):
        ax.axvspan(burst_t[0], burst_t[-1], color="0.92", lw=0)
        ax.plot(t[lo:hi], q[lo:hi, j], color="k", lw=2, label="operator (sent)")
        ax.plot(burst_t, runs["Hold"][:, j], color="tab:red", lw=1.5, label="Hold (stock)")
        ax.plot(burst_t, runs["VAR+auto"][:, j], color="tab:orange", lw=1.5,
                label="VAR+auto (fade)")
        ax.fill_between(burst_t, plan[:, j] - spread[:, j], plan[:, j] + spread[:, j],
                        color="tab:blue", alpha=0.2, lw=0, label="MotionMatch plan +- 1 sd")
        ax.plot(burst_t, runs[GROWING][:, j], color="tab:blue", lw=3, alpha=0.6,
                label="MotionMatch+auto (executed)")
        # on top: where the executed line covers it, the plan was executed as made
        ax.plot(burst_t, plan[:, j], color="navy", lw=1, ls="--", label="MotionMatch plan")
        ax.set_ylabel(f"{seg.joint_names[j]} [rad]")
    axes[0].legend(fontsize=7, ncol=3, loc="best")
    axes[-1].set_xlabel(f"time in test episode {k} [s] (grey: {length} commands lost, "
                        f"{length * period:.1f} s)")
    fig.suptitle(f"Piper recording: one long outage ({length} commands); "
                 f"{setup['mm_name']}, horizon {mm_policy.fade.stop_after} slots")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    import foreco
    from foreco.data import load_recording

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bursts", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--horizon-s", type=float, default=7.0)
    parser.add_argument("--out", type=Path, default=Path("docs/figures"))
    args = parser.parse_args()
    started = time.time()
    from foreco.robot.robot import load_robot

    segments = load_robot("piper").map_recording(load_recording(PIPER))
    train, validation, test = split(segments)
    setup = calibrated(train, validation, test, args.horizon_s, "piper")
    models = setup["models"]
    print(f"{len(segments)} segments: {len(train)} train, {len(validation)} validation, "
          f"{len(test)} test; period {segments[0].period_s * 1e3:.1f} ms; seed {args.seed}; "
          f"foreco {foreco.__version__}")
    print(f"validation scores (mean error ratio to Hold, lower is better): {setup['scores']}; "
          f"chosen: {setup['pick']}")
    print("growing-index candidates: " + ", ".join(
        f"{n} {v:.3f}" for n, v in sorted(setup["growing_candidates"].items(), key=lambda x: x[1])))
    for name in ("VAR+auto", "MotionMatch+auto (fit's index)", GROWING):
        print(f"  {name}: {models[name][1].calibration.note}")
    table = setup["depth_table"]
    depths = list(next(iter(table.values())))
    print("\nvalidation, mean squared joint error [rad^2] after k misses (own chain or plan):\n")
    print("| model | " + " | ".join(f"k = {k}" for k in depths) + " |")
    print("|---|" + "---|" * len(depths))
    for name, row in table.items():
        print(f"| {name} | " + " | ".join(f"{row[k]:.5f}" for k in depths) + " |")
    rng = np.random.default_rng(args.seed)
    train_q = [s.q for s in train + validation]
    rows, examples = {}, {}
    for length in LENGTHS:
        chosen = bursts(test, length, args.bursts, rng)
        errors = {name: [] for name in models}
        violations = {name: 0 for name in models}
        bounds = {"best past repetition": [], "path, not timing": []}
        for k, start in chosen:
            seg = test[k]
            truth = seg.q[start:start + length]
            for name, (model, policy) in models.items():
                executed, bad = run_burst(model_for(model, k), policy, seg, start, length)
                errors[name].append(float(np.sqrt(np.mean((executed - truth) ** 2))))
                violations[name] += bad
            seen = train_q + [s.q for s in test[:k]]   # what the growing index has seen
            bounds["best past repetition"].append(oracle_repetition(seen, seg.q[:start], truth))
            bounds["path, not timing"].append(oracle_path(seg.q[:start], truth))
        examples[length] = chosen[int(np.argmax(errors["Hold"]))]
        hold = float(np.mean(errors["Hold"]))
        rows[length] = {name: {"rmse_rad": float(np.mean(e)), "hold_ratio": hold / float(np.mean(e)),
                               "limit_violations": violations[name]}
                        for name, e in errors.items()}
        rows[length].update({name: {"rmse_rad": float(np.mean(e)),
                                    "hold_ratio": hold / float(np.mean(e))}
                             for name, e in bounds.items()})
        print(f"  {length} commands: done ({time.time() - started:.0f} s)", flush=True)
    names = list(rows[LENGTHS[0]])
    print("\nRMSE over the burst [rad], mean over bursts (Hold / it in brackets; violations)\n")
    print("| burst | " + " | ".join(names) + " |")
    print("|---|" + "---|" * len(names))
    for length, row in rows.items():
        cells = []
        for name in names:
            cell = f"{row[name]['rmse_rad']:.3f} ({row[name]['hold_ratio']:.2f}x"
            if "limit_violations" in row[name] and name != "Hold":
                cell += f"; {row[name]['limit_violations']}"
            cells.append(cell + ")")
        print(f"| {length} ({length * segments[0].period_s:.1f} s) | " + " | ".join(cells) + " |")
    args.out.mkdir(parents=True, exist_ok=True)
    figure(setup, test, examples[100], 100, args.out / "long_outage_piper.png")
    from foreco.fileio import atomic_open

    record = {"foreco": foreco.__version__, "seed": args.seed, "bursts": args.bursts,
              "horizon_s": args.horizon_s, "split": [len(train), len(validation), len(test)],
              "scores": setup["scores"], "chosen": setup["pick"],
              "growing_candidates": setup["growing_candidates"],
              "depth_table": setup["depth_table"],
              "notes": {n: models[n][1].calibration.note
                        for n in ("VAR+auto", "MotionMatch+auto (fit's index)", GROWING)},
              "figure_burst": {"test_segment": examples[100][0], "start": examples[100][1]},
              "rows": {str(k): v for k, v in rows.items()}}
    with atomic_open(args.out / "long_outages_piper.json") as f:
        f.write(json.dumps(record, indent=1).encode())
    print(f"\nwrote {args.out / 'long_outages_piper.json'} and the figure "
          f"({time.time() - started:.0f} s)")


if __name__ == "__main__":
    main()
