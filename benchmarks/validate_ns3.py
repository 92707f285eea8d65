"""Analytical model vs our Monte Carlo vs ns-3 (forced backoff; stock DCF with --stock).

Run with the interpreter that has ns-3 (the 'ns3' extra), e.g.
``PYTHONPATH=src /tmp/ns3venv/bin/python benchmarks/validate_ns3.py --output results/ns3.md``.
Per case: the model (``ieee80211_model(..., allow_overload=True)``, delays from
``command_delays(model, ..., service="exact")``), the Monte Carlo as
``foreco.channel.validation.compare_case`` runs it, and ns-3 (``replications`` x
``duration_s``, standard errors by batch means over replications). p_if = 0: no interferer.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

from foreco.channel.ieee80211 import MAX_UTILISATION as MAX_UTIL

STATIONS = (5, 15, 25)
CASES = ((0.0, 0.001), (0.1, 0.001), (0.3, 0.001), (0.3, 0.010), (0.9, 0.001))


def model_row(n: int, p_if: float, t_if_s: float, n_commands: int, seed: int) -> dict:
    from foreco.channel import command_delays, ieee80211_model
    from foreco.channel.ieee80211 import MAX_UTILISATION

    model = ieee80211_model("802.11g", n, p_if, t_if_s=t_if_s, allow_overload=True)
    d = command_delays(model, n_commands, 0.02, 10, 0.0, np.random.default_rng(seed),
                       service="exact")
    ok = d[np.isfinite(d)]
    util = float(getattr(model, "utilisation", math.nan))
    return {"p_fail": float(model.p_fail), "a0": float(model.a[0]),
            "loss": float(np.mean(np.isinf(d))), "mac_loss": float(model.loss_probability),
            "mean": float(ok.mean()), "p99": float(np.percentile(ok, 99)),
            "late": float(np.mean(d > 0.02)), "util": util,
            "refused": bool(util > MAX_UTILISATION)}


def mc_row(n: int, p_if: float, t_if_s: float, replications: int, seed: int) -> dict:
    from foreco.channel.montecarlo import simulate_dcf

    slots = max(1, int(round(t_if_s / 9e-6)))
    seq = np.random.SeedSequence([seed, n, int(p_if * 1e6), slots])
    mc = simulate_dcf("802.11g", n, p_if, slots, duration_s=1.0,
                      rng=np.random.default_rng(seq), replications=replications)
    return {"p_fail": float(mc.p_fail), "a0": float(mc.a[0]),
            "loss": float(mc.loss_probability)}


def ratio(a: float, b: float) -> str:
    return "-" if not (b > 0 and math.isfinite(a)) else f"{a / b:.2f}"


def table(rows: list[dict], label: str) -> str:
    head = (f"| n | p_if | t_if [ms] | p_fail model / MC / {label} | a_0 model / MC / {label} | "
            f"loss model / MC / {label} | mean delay [ms] model / {label} | "
            f"p99 [ms] model / {label} | P(>20 ms) model / {label} | model/ns-3: loss, "
            "P(>20ms), p99 |\n|---|---|---|---|---|---|---|---|---|---|")
    out = [head]
    for r in rows:
        m, c, s = r["model"], r["mc"], r["ns3"]
        se = s.se
        refused = " (model refuses: utilisation {:.2f} > {:g})".format(m["util"], MAX_UTIL) \
            if m["refused"] else ""
        out.append(
            f"| {r['n']} | {r['p_if']:g} | {'-' if r['p_if'] == 0 else f'{r[chr(116)] * 1e3:g}'} | "
            f"{m['p_fail']:.4f} / {c['p_fail']:.4f} / {s.p_fail:.4f} ± {se['p_fail']:.4f} | "
            f"{m['a0']:.4f} / {c['a0']:.4f} / {s.a[0]:.4f} ± {se['a'][0]:.4f} | "
            f"{m['loss']:.4f} / {c['loss']:.4f} / {s.loss:.4f} ± {se['loss']:.4f} | "
            f"{m['mean'] * 1e3:.3f} / {s.mean_delay_s * 1e3:.3f} ± "
            f"{se['mean_delay_s'] * 1e3:.3f} | {m['p99'] * 1e3:.2f} / "
            f"{s.p99_delay_s * 1e3:.2f} ± {se['p99_delay_s'] * 1e3:.2f} | "
            f"{m['late']:.4f} / {s.p_late:.4f} ± {se['p_late']:.4f} | "
            f"{ratio(m['loss'], s.loss)}, {ratio(m['late'], s.p_late)}, "
            f"{ratio(m['p99'], s.p99_delay_s)}{refused} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration-s", type=float, default=4.0,
                        help="simulated seconds per ns-3 replication (warm-up 0.5 s)")
    parser.add_argument("--replications", type=int, default=3, help="ns-3 runs per case")
    parser.add_argument("--mc-replications", type=int, default=60)
    parser.add_argument("--n-commands", type=int, default=200_000, help="model delay draw")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--stock", action="store_true", help="also ns-3's stock DCF")
    parser.add_argument("--stations", default="5,15,25")
    parser.add_argument("--output", help="write the tables here (atomically)")
    args = parser.parse_args(argv)
    from foreco._version import __version__
    from foreco.channel.ns3_backend import ns3_available, ns3_version, run_ns3
    from foreco.fileio import atomic_write_text, check_output_file

    if args.output:
        check_output_file(args.output, "--output")
    ok, why = ns3_available()
    if not ok:
        print(f"validate_ns3: {why}", file=sys.stderr)
        return 2
    stations = [int(x) for x in args.stations.split(",")]
    modes = ["forced", "stock"] if args.stock else ["forced"]
    rows: dict[str, list[dict]] = {m: [] for m in modes}
    timing = []
    for n in stations:
        for p_if, t_if in CASES:
            m = model_row(n, p_if, t_if, args.n_commands, args.seed)
            c = mc_row(n, p_if, t_if, args.mc_replications, args.seed)
            for mode in modes:
                t0 = time.perf_counter()
                s = run_ns3(n_stations=n, p_if=p_if, t_if_s=t_if, duration_s=args.duration_s,
                            mode=mode, seed=args.seed, replications=args.replications)
                wall = time.perf_counter() - t0
                sim = args.duration_s * args.replications
                timing.append((n, p_if, t_if, mode, wall, wall / sim))
                print(f"n={n} p_if={p_if:g} t_if={t_if * 1e3:g} ms {mode}: {wall:.1f} s "
                      f"({wall / sim:.2f} s per simulated s)", file=sys.stderr, flush=True)
                rows[mode].append({"n": n, "p_if": p_if, "t": t_if, "model": m, "mc": c,
                                   "ns3": s})
    head = (f"foreco {__version__}, ns-3 {ns3_version()}, 802.11g, Q = 10, D = 0, period 20 ms; "
            f"ns-3: {args.replications} x {args.duration_s:g} s per case (warm-up 0.5 s each, "
            f"se by batch means over replications), seed {args.seed}; Monte Carlo: "
            f"{args.mc_replications} x 1 s; model delays: {args.n_commands} commands, exact "
            f"service, seed {args.seed}")
    parts = [head, ""]
    for mode in modes:
        parts += [f"### ns-3 {mode}", "", table(rows[mode], "ns-3"), ""]
    parts.append("ns-3 wall time per case: " + "; ".join(
        f"n={n} p_if={p:g} t_if={t * 1e3:g}ms {mo}: {w:.1f} s ({r:.2f} s/sim s)"
        for n, p, t, mo, w, r in timing))
    text = "\n".join(parts) + "\n"
    print(text)
    if args.output:
        atomic_write_text(args.output, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
