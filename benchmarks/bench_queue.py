"""AP queue: foreco's fast path (numba Lindley recursion + vectorised sampling) vs Ciw, in one run.

Same commands on both sides: ``--n`` commands of one robot every ``--period`` s through a
queue of ``--queue-size`` (Q counts the command in service). Reported as commands per second:

- fast, sampling + recursion: ``command_delays`` (best of ``--repeats``);
- fast, recursion alone: ``queue_delays`` on the pre-drawn service times (best of repeats);
- the pure-Python fallback of the same recursion (best of ``--baseline-repeats``);
- Ciw with its own ``HyperExponential`` service (``ciw_command_delays``, best of
  ``--baseline-repeats``);
- Ciw replaying the fast path's service times (``ciw_queue_delays``, best of
  ``--baseline-repeats``), checked equal: exits 1 when the drop decisions, the sojourn times or
  the two engines disagree.

The numba compilation (or the load of its on-disk cache) is done by a warm-up call before any
timing and is excluded. Target: fast (with sampling) / Ciw >= 300x.
"""

from __future__ import annotations

import argparse
import platform
from typing import Any

import numpy as np
from timing import Checks, best_of


def builtin_mixture(p_fail: float = 0.3) -> Any:
    """802.11g numbers through the channel-model formula (used when no 802.11 model exists).

    E_j = T_s + j T_c + sigma sum_{k<=j} (W_k - 1) / 2 with T_s = T_c from the profile,
    sigma = 1.5 slots (other stations freeze the counter now and then), a_j geometric in the
    per-attempt failure probability; the loss branch spends all retry_limit attempts.
    """
    from foreco.channel import get_profile
    from foreco.channel.queue import ServiceMixture

    p = get_profile("802.11g")
    t_data = p.preamble_s + (p.mac_header_bytes + p.payload_bytes) * 8 / p.data_rate_bps
    t_ack = p.ack_preamble_s + p.ack_bytes * 8 / p.basic_rate_bps
    ts = p.difs_s + t_data + p.sifs_s + t_ack
    m = p.retry_limit
    w = np.minimum(2 ** np.arange(m) * (p.cw_min + 1), p.cw_max + 1)
    backoff = 1.5 * p.slot_s * np.cumsum((w - 1) / 2)
    a = np.append(p_fail ** np.arange(m) * (1 - p_fail), p_fail ** m)
    return ServiceMixture(a, ts + np.arange(m) * ts + backoff, m * ts + backoff[-1])


def model_or_builtin() -> tuple[Any, str]:
    try:
        from foreco.channel import get_profile, ieee80211_model  # type: ignore[attr-defined]

        model = ieee80211_model(get_profile("802.11g"), n_stations=25, p_if=0.3,
                                t_if_slots=1111, load=1.0)
        return model, "ieee80211_model(802.11g, n=25, p_if=0.3, T_if=10 ms)"
    except Exception as exc:  # noqa: BLE001 - the model is optional here; say why it was skipped
        return builtin_mixture(), f"built-in 802.11g mixture (p_fail=0.3; no model: {exc!r})"


def main() -> None:
    import ciw
    import numba

    import foreco
    from foreco.channel.queue import (
        ServiceMixture,
        ciw_command_delays,
        ciw_queue_delays,
        command_delays,
        queue_delays,
        sample_service,
    )

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=50_000, help="commands")
    parser.add_argument("--period", type=float, default=0.02, help="Omega in seconds")
    parser.add_argument("--queue-size", type=int, default=10, help="Q, in service included")
    parser.add_argument("--transport", type=float, default=0.001, help="D in seconds")
    parser.add_argument("--repeats", type=int, default=20, help="repeats of the fast timings")
    parser.add_argument("--baseline-repeats", type=int, default=2,
                        help="repeats of the Python fallback and Ciw timings (best of)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    print(f"python {platform.python_version()}, numpy {np.__version__}, numba "
          f"{numba.__version__}, ciw {ciw.__version__}, foreco {foreco.__version__}; "
          f"seed {args.seed}; {platform.processor() or platform.machine()}")
    model, source = model_or_builtin()
    mix = ServiceMixture.from_model(model)
    rho = mix.mean_service_s / args.period
    print(f"service: {source}; E[S] = {mix.mean_service_s * 1e3:.3f} ms, "
          f"a_loss = {mix.loss_probability:.2e}, load {rho:.3f}")
    n, q = args.n, args.queue_size
    print(f"{n} commands every {args.period * 1e3:g} ms, Q = {q}, D = {args.transport * 1e3:g} ms")

    seeds = np.random.SeedSequence(args.seed).spawn(3)
    arrivals = np.arange(n) * args.period
    service, _ = sample_service(mix, n, np.random.default_rng(seeds[0]))
    # warm-up, excluded from every timing: numba compiles (or loads its cache) here
    command_delays(mix, 100, args.period, q, args.transport, np.random.default_rng(0))
    queue_delays(arrivals[:100], service[:100], q)

    t_fast = best_of(lambda: command_delays(mix, n, args.period, q, args.transport,
                                            np.random.default_rng(seeds[1])), args.repeats)
    t_rec = best_of(lambda: queue_delays(arrivals, service, q), args.repeats)
    b = args.baseline_repeats
    fallback = queue_delays(arrivals, service, q, engine="python")
    t_py = best_of(lambda: queue_delays(arrivals, service, q, engine="python"), b)
    t_ciw = best_of(lambda: ciw_command_delays(mix, n, args.period, q, args.transport,
                                               np.random.default_rng(seeds[2])), b)
    ref_sojourn, ref_admitted = ciw_queue_delays(arrivals, service, q)
    t_ciw_given = best_of(lambda: ciw_queue_delays(arrivals, service, q), b)

    sojourn, admitted = queue_delays(arrivals, service, q)
    same_drops = bool(np.array_equal(admitted, ref_admitted))
    max_dw = float(np.max(np.abs(sojourn[admitted] - ref_sojourn[admitted]), initial=0.0))
    same_engines = bool(np.array_equal(sojourn, fallback[0]))

    def rate(t: float) -> str:
        return f"{n / t:>14,.0f} commands/s ({t * 1e3:9.2f} ms)"

    print(f"fast, sampling + recursion (numba, best of {args.repeats}): {rate(t_fast)}")
    print(f"fast, recursion alone      (numba, best of {args.repeats}): {rate(t_rec)}")
    print(f"fast, recursion alone      (pure-Python fallback, best of {b}): {rate(t_py)}")
    print(f"Ciw, own HyperExponential service           (best of {b}): {rate(t_ciw)}")
    print(f"Ciw, replaying the same service times       (best of {b}): {rate(t_ciw_given)}")
    print(f"ratio fast (sampling + recursion) / Ciw (HyperExponential): {t_ciw / t_fast:,.0f}x"
          f"  [target >= 300x]")
    print(f"ratio fast recursion / Ciw (same service times):            "
          f"{t_ciw_given / t_rec:,.0f}x")
    print(f"same service times: drop decisions identical: {same_drops}; max |sojourn diff| "
          f"{max_dw:.1e} s; numba == Python fallback: {same_engines}; "
          f"dropped {1 - admitted.mean():.4f}")
    print("numba warm-up (compilation or cache load) excluded from all timings")
    check = Checks("bench_queue")
    check(same_drops, "Ciw and the fast recursion drop the same commands (same service times)")
    check(max_dw < 1e-9, f"Ciw's sojourn times equal the fast recursion's (max |diff| "
          f"{max_dw:.1e} s < 1e-9)")
    check(same_engines, "numba recursion == pure-Python fallback, bit for bit")
    check.exit_on_failure()


if __name__ == "__main__":
    main()
