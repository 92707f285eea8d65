"""The analytical 802.11 model against the independent slot-level Monte Carlo.

``python -m foreco.channel.validation`` prints the agreement table of docs/channel_model.md;
the test suite checks a subset of the same grid against a stated tolerance.
"""

from __future__ import annotations

import argparse
from typing import Any, Iterable

import numpy as np

#: (p_if, t_if_slots) pairs: harmless, short pulses, ~0.1 ms, ~1 ms and ~10 ms windows
INTERFERENCE_CASES: tuple[tuple[float, int], ...] = (
    (0.0, 1), (0.05, 11), (0.2, 111), (0.2, 1111), (0.3, 1111), (0.5, 111), (0.5, 1111))
STATION_COUNTS: tuple[int, ...] = (5, 15, 25)


def compare_case(profile: str, n_stations: int, p_if: float, t_if_slots: int,
                 replications: int = 60, duration_s: float = 1.0, seed: int = 0) -> dict[str, Any]:
    """Model and Monte Carlo side by side for one scenario.

    The Monte Carlo runs ``replications`` independent runs of ``duration_s`` (fresh station
    phases each), and its standard errors are batch means over replications.

    Returns
    -------
    dict
        The scenario, both estimates of p_fail, the loss probability and a_j, the Monte Carlo
        standard errors and the largest absolute a_j difference.
    """
    from foreco.channel.ieee80211 import ieee80211_model
    from foreco.channel.montecarlo import simulate_dcf

    model = ieee80211_model(profile, n_stations, p_if, t_if_slots)
    seed_seq = np.random.SeedSequence([seed, n_stations, int(p_if * 1e6), t_if_slots])
    mc = simulate_dcf(profile, n_stations, p_if, t_if_slots, duration_s=duration_s,
                      rng=np.random.default_rng(seed_seq), replications=replications)
    se = mc.standard_errors("batch")
    diff = np.abs(np.asarray(model.a) - np.asarray(mc.a))
    counts = np.asarray(mc.a_counts)[:-1]
    e_model, e_mc = np.asarray(model.mean_delay_s), np.asarray(mc.mean_delay_s)
    # relative E_j error where the Monte Carlo has at least 200 frames of that class
    sampled = counts >= 200
    e_rel = np.abs(e_model[sampled] / e_mc[sampled] - 1) if sampled.any() else np.array([0.0])
    return {
        "n": n_stations, "p_if": p_if, "t_if_slots": t_if_slots,
        "t_if_ms": t_if_slots * model.profile.slot_s * 1e3,
        "p_fail_model": float(model.p_fail), "p_fail_mc": float(mc.p_fail),
        "p_fail_se": float(se["p_fail"]),
        "p_collision_model": float(model.p_collision), "p_collision_mc": float(mc.p_collision),
        "p_collision_se": float(se["p_collision"]),
        "e_model_ms": (e_model * 1e3).tolist(), "e_mc_ms": (e_mc * 1e3).tolist(),
        "e_se_ms": (np.asarray(se["mean_delay_s"]) * 1e3).tolist(),
        "e_counts": counts.tolist(), "max_rel_e_diff": float(e_rel.max()),
        "loss_model": float(model.loss_probability), "loss_mc": float(mc.loss_probability),
        "loss_se": float(se["a"][-1]),
        "a0_model": float(model.a[0]), "a0_mc": float(mc.a[0]),
        "max_abs_a_diff": float(diff.max()), "worst_j": int(diff.argmax()),
        "a_model": np.asarray(model.a).tolist(), "a_mc": np.asarray(mc.a).tolist(),
        "frames": int(mc.n_frames),
    }


def compare_grid(profile: str = "802.11g", stations: Iterable[int] = STATION_COUNTS,
                 cases: Iterable[tuple[float, int]] = INTERFERENCE_CASES, **kwargs: Any
                 ) -> list[dict[str, Any]]:
    """:func:`compare_case` over every (stations, interference case)."""
    return [compare_case(profile, n, p, t, **kwargs) for n in stations for p, t in cases]


def markdown(rows: list[dict[str, Any]]) -> str:
    """The agreement table as Markdown."""
    head = ("| n | p_if | t_if [ms] | p_fail model | p_fail MC (± se) | loss model | "
            "loss MC (± se) | max abs a_j diff (j) | E_0 model / MC [ms] | max rel E_j diff |"
            "\n|---|---|---|---|---|---|---|---|---|---|")
    lines = [head]
    for r in rows:
        lines.append(
            f"| {r['n']} | {r['p_if']:g} | {r['t_if_ms']:.3g} | {r['p_fail_model']:.4f} | "
            f"{r['p_fail_mc']:.4f} ± {r['p_fail_se']:.4f} | {r['loss_model']:.4f} | "
            f"{r['loss_mc']:.4f} ± {r['loss_se']:.4f} | {r['max_abs_a_diff']:.4f} "
            f"({'loss' if r['worst_j'] == len(r['a_model']) - 1 else r['worst_j']}) | "
            f"{r['e_model_ms'][0]:.3f} / {r['e_mc_ms'][0]:.3f} | {r['max_rel_e_diff']:.1%} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profile", default="802.11g")
    parser.add_argument("--replications", type=int, default=120)
    parser.add_argument("--duration-s", type=float, default=1.0)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    from foreco._version import __version__

    rows = compare_grid(args.profile, replications=args.replications,
                        duration_s=args.duration_s, seed=args.seed)
    print(f"foreco {__version__}, {args.profile}, Monte Carlo: {args.replications} x "
          f"{args.duration_s:g} s replications per row, seed {args.seed}\n")
    print(markdown(rows))


if __name__ == "__main__":
    main()
