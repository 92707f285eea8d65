"""Figures of the experiments (matplotlib, imported lazily, Agg backend, PNG out)."""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import Any, Callable

import numpy as np

from foreco.data.trajectory import Trajectory
from foreco.experiments.accuracy import AccuracyResult
from foreco.experiments.controlled import ControlledRun
from foreco.experiments.report import atomic_write_bytes
from foreco.experiments.variants import Variant, as_variant
from foreco.forecast.base import Forecaster

# Fixed colours of the names every figure shares, then a qualitative palette (tab10 less the
# fixed hues, Dark2, the light tab20 shades) for every other name; a figure never repeats one.
_COLOURS = {"ideal": "black", "hold": "tab:red", "var": "tab:blue", "ma": "tab:orange",
            "var+auto": "black"}
_PALETTE = ("#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#1b9e77",
            "#7570b3", "#e6ab02", "#a6761d", "#66a61e", "#e7298a", "#08306b",
            "#67000d", "#00441b", "#98df8a", "#c5b0d5", "#ff9896", "#aec7e8", "#ffbb78",
            "#c49c94", "#f7b6d2", "#dbdb8d", "#9edae5")
# one line style per forecaster family (the model before the first '+')
_LINESTYLES = {"ideal": "-", "hold": "--", "var": "-", "ma": ":", "cv": "-.",
               "kalman": (0, (5, 1, 1, 1)), "es": (0, (3, 1, 1, 1, 1, 1)),
               "online_var": (0, (1, 1)), "seq2seq": (0, (6, 2)), "foreco": "-"}
_SPARE_STYLES = ((0, (4, 2, 1, 2, 1, 2)), (0, (8, 2, 2, 2)), (0, (2, 2)), (0, (10, 3)))


def _family(name: str) -> str:
    """The forecaster family of a policy name: the model before the first '+'."""
    return name.split("+", 1)[0].strip()


def _linestyle(name: str) -> Any:
    """A line style per forecaster family (``var``, ``var+fade`` ... share one)."""
    import zlib

    family = _family(name)
    if family in _LINESTYLES:
        return _LINESTYLES[family]
    return _SPARE_STYLES[zlib.crc32(family.encode()) % len(_SPARE_STYLES)]


def _colours(names: list[str]) -> dict[str, Any]:
    """A colour per name, none shared within ``names`` (one figure): the fixed colours of
    :data:`_COLOURS` (when no earlier name took that colour), then :data:`_PALETTE`, then
    evenly spaced hues."""
    import colorsys

    from matplotlib.colors import to_hex

    names = list(dict.fromkeys(names))
    out: dict[str, Any] = {}
    used: set[str] = set()
    for name in names:
        fixed = _COLOURS.get(name)
        if fixed is not None and to_hex(fixed) not in used:
            out[name] = fixed
            used.add(to_hex(fixed))
    fixed = {to_hex(v) for v in _COLOURS.values()}
    free = iter([c for c in _PALETTE if to_hex(c) not in fixed]
                + [to_hex(colorsys.hsv_to_rgb((0.07 + k * 0.618034) % 1.0, 0.75,
                                              0.5 + 0.35 * (k % 2))) for k in range(10_000)])
    for name in names:
        if name not in out:
            colour = next(c for c in free if to_hex(c) not in used)
            out[name] = colour
            used.add(to_hex(colour))
    return out


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path) -> Path:
    import io

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=130, bbox_inches="tight")
    atomic_write_bytes(path, buffer.getvalue())
    _pyplot().close(fig)
    return path


def _legend_right(fig: Any, handles: list, labels: list, fontsize: float = 7) -> Any:
    """One legend for the whole figure, right of every panel (outside the data)."""
    fig.tight_layout()
    return fig.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.0, 0.88),
                      fontsize=fontsize, frameon=False, handlelength=3.2)


def plot_accuracy(result: AccuracyResult, path: Path, caption: str = "",
                  period_s: float = 0.02) -> Path:
    """RMSE (mm and rad) against the forecasting window, each model at its best R."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    models = list(result.config.models)
    colours = _colours(models)
    for ax, unit, label in ((axes[0], "mm", "end-effector RMSE [mm]"),
                            (axes[1], "rad", "joint RMSE [rad]")):
        for model in result.config.models:
            curve = result.best_curve(model, unit)
            ax.plot(np.arange(1, curve.size + 1), curve, marker="o", ms=3, lw=1.3,
                    color=colours[model], ls=_linestyle(model),
                    label=f"{model} (R={result.best_lags[model]})")
        ax.set_xlabel(f"forecasting window [commands of {period_s * 1e3:.4g} ms]")
        ax.set_ylabel(label)
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
    fig.suptitle("Forecast accuracy for different forecasting windows" + (f"\n{caption}" if caption else ""),
                 fontsize=9)
    _legend_right(fig, *axes[0].get_legend_handles_labels(), fontsize=8)
    return _save(fig, path)


def plot_controlled(summary: list[dict[str, Any]], path: Path, caption: str = "",
                    run_label: str = "per 30 s run") -> Path:
    """Mean end-effector RMSE per burst length and policy (bars, log scale, p95 whiskers),
    each bar's mean written vertically above its whisker; the legend right of the axes."""
    plt = _pyplot()
    bursts = sorted({r["burst_len"] for r in summary})
    policies = list(dict.fromkeys(r["policy"] for r in summary))
    colours = _colours(policies)
    width = 0.84 / max(len(policies), 1)
    fig, ax = plt.subplots(figsize=(max(8.5, 1.0 + 0.28 * len(policies) * len(bursts)), 4.2))
    label_size = 7 if len(policies) <= 6 else 6 if len(policies) <= 10 else 5.5
    tops = []
    for j, policy in enumerate(policies):
        rows = [next((r for r in summary if r["burst_len"] == k and r["policy"] == policy), None)
                for k in bursts]
        means = np.array([np.nan if r is None else r["rmse_mm_mean"] for r in rows], float)
        p95 = np.array([np.nan if r is None else r["rmse_mm_p95"] for r in rows], float)
        x = np.arange(len(bursts)) + (j - (len(policies) - 1) / 2) * width
        ax.bar(x, means, width * 0.92, color=colours[policy], label=policy,
               edgecolor="white", linewidth=0.3)
        ax.errorbar(x, means, yerr=[np.zeros_like(means), np.maximum(p95 - means, 0)],
                    fmt="none", ecolor="dimgrey", elinewidth=0.8, capsize=min(3, 30 * width))
        for xi, m, top in zip(x, means, np.fmax(p95, means)):
            if np.isfinite(m):                        # vertical, above the whisker: no overlap
                ax.annotate(f"{m:.3g}", (xi, top), xytext=(0, 2), textcoords="offset points",
                            ha="center", va="bottom", rotation=90, fontsize=label_size)
                tops.append(top)
    ax.set_xticks(np.arange(len(bursts)), [f"{k} consecutive losses" for k in bursts])
    ax.set_xlim(-0.5, len(bursts) - 0.5)
    ax.set_yscale("log")
    if tops:                                          # room for the labels above the whiskers
        low, _ = ax.get_ylim()
        ax.set_ylim(low, max(tops) * 3.5)
    ax.set_ylabel(f"end-effector RMSE {run_label} [mm]")
    ax.grid(True, axis="y", which="major", alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)
    ax.set_title("Controlled losses: mean RMSE (whisker: p95; label: mean, mm)"
                 + (f"\n{caption}" if caption else ""), fontsize=9)
    return _save(fig, path)


def _lost_spans(lost: np.ndarray) -> list[tuple[int, int]]:
    padded = np.concatenate([[0], lost.astype(np.int8), [0]])
    edges = np.flatnonzero(np.diff(padded))
    return list(zip(edges[::2], edges[1::2]))


def plot_burst_trajectory(test: Trajectory, plan: ControlledRun,
                          policies: dict[str, Forecaster | Variant],
                          forward_kinematics: Callable[[np.ndarray], np.ndarray], path: Path,
                          context_s: float = 1.0, caption: str = "") -> Path:
    """End-effector x, y, z around the burst of ``plan`` where Hold deviates most."""
    plt = _pyplot()
    n = plan.delays_s.size
    ideal_q = test.q[plan.start:plan.start + n]
    ideal = forward_kinematics(ideal_q) * 1e3
    paths = {name: forward_kinematics(as_variant(item).simulate(
        ideal_q, plan.delays_s, test.period_s, test.period_s).executed) * 1e3
        for name, item in policies.items()}
    lost = np.isinf(plan.delays_s)
    reference = paths.get("hold", next(iter(paths.values())))
    worst = int(np.argmax(np.linalg.norm(reference - ideal, axis=1) * lost))
    start = worst
    while start > 0 and lost[start - 1]:
        start -= 1
    end = start
    while end < n and lost[end]:
        end += 1
    pad = int(round(context_s / test.period_s))
    lo, hi = max(0, start - pad), min(n, end + 2 * pad)
    t = (np.arange(lo, hi) + plan.start) * test.period_s
    fig, axes = plt.subplots(3, 1, figsize=(7, 6.5), sharex=True)
    colours = _colours(["ideal", *paths])
    for k, axis in enumerate("xyz"):
        ax = axes[k]
        ax.plot(t, ideal[lo:hi, k], color=colours["ideal"], lw=2.2, alpha=0.6,
                label="ideal (no loss)")
        for name, xyz in paths.items():
            ax.plot(t, xyz[lo:hi, k], color=colours[name], ls=_linestyle(name), lw=1.3,
                    label=name)
        for j, (a, b) in enumerate(_lost_spans(lost[lo:hi])):
            ax.axvspan((plan.start + lo + a) * test.period_s, (plan.start + lo + b) * test.period_s,
                       color="grey", alpha=0.2, label="lost commands" if j == 0 else None)
        ax.set_ylabel(f"{axis} [mm]")
        ax.grid(True, alpha=0.3)
    segment = test.metadata.get("segment")
    where = ("the inexperienced operator's stream" if segment is None
             else f"segment {segment} of the test data")
    axes[-1].set_xlabel(f"time in {where} [s]")
    fig.suptitle("End-effector trajectory around a burst of lost commands"
                 + (f"\n{caption}" if caption else ""), fontsize=9)
    _legend_right(fig, *axes[0].get_legend_handles_labels())
    return _save(fig, path)


def _exact_branch(model: Any, j: int, n: int, seed: int = 0) -> np.ndarray:
    """Service times of frames delivered after j retransmissions under the exact law:
    ``T_s + j T_c + sum_{k<=j} sigma_k c_k``, ``c_k ~ U{0 .. W_k - 1}``."""
    from foreco.channel.queue import ExactService

    law = ExactService.from_model(model)
    rng = np.random.default_rng([seed, j])
    sigma = np.broadcast_to(np.asarray(law.decrement_s, dtype=float), law.windows.shape)
    total = np.full(n, law.success_s + j * law.collision_s)
    for k in range(j + 1):
        total += sigma[k] * rng.integers(0, int(law.windows[k]), n)
    return total


def plot_channel(model: Any, delays_s: np.ndarray, deadline_s: float, path: Path,
                 caption: str = "", service: str = "exact") -> Path:
    """Left: MAC service-time law per number of retransmissions (weighted by a_j: the exact
    law's branches, sampled, or the paper's hyper-exponential densities with ``service=
    "hexp"``) and the sampled end-to-end command delays; right: the a_j bars with the loss
    probability."""
    plt = _pyplot()
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4))
    means = np.asarray(model.mean_delay_s)
    a = np.asarray(model.a)
    finite = delays_s[np.isfinite(delays_s)]
    upper = max(float(np.percentile(finite, 99.9)) if finite.size else 0.0, 5 * means.max(), deadline_s)
    t = np.geomspace(max(means.min() / 50, 1e-6), upper, 400)
    cmap = plt.get_cmap("viridis")
    bins = np.geomspace(t[0], t[-1], 61)
    per_log = 60 / np.log(t[-1] / t[0])
    for j, (weight, mean) in enumerate(zip(a[:-1], means)):
        if weight <= 0:
            continue
        colour = cmap(j / max(1, means.size - 1))
        label = f"{j} RTX (a={weight:.3g}, E={mean * 1e3:.2f} ms)"
        if service == "hexp":   # density of delay in log-time: a_j * t * exp(-t/E_j) / E_j
            left.plot(t * 1e3, weight * t / mean * np.exp(-t / mean), color=colour, label=label)
            continue
        counts, _ = np.histogram(_exact_branch(model, j, 20_000), bins=bins)
        left.stairs(weight * counts / 20_000 * per_log, bins * 1e3, color=colour, label=label)
    if finite.size:
        left.hist(finite * 1e3, bins=bins * 1e3, density=False,
                  weights=np.full(finite.size, 1.0 / delays_s.size) * per_log,
                  histtype="step", color="black", label="sampled command delay (queue)")
    left.axvline(deadline_s * 1e3, color="red", ls="--", label=f"deadline {deadline_s * 1e3:g} ms")
    left.set_xscale("log")
    left.set_xlabel("delay [ms]")
    left.set_ylabel("density per log-delay")
    left.legend(fontsize=6)
    left.grid(True, which="both", alpha=0.3)
    labels = [str(j) for j in range(a.size - 1)] + ["lost"]
    right.bar(labels, a, color=[cmap(j / max(1, a.size - 2)) for j in range(a.size - 1)] + ["tab:red"])
    right.set_yscale("log")
    right.set_xlabel("retransmissions (RTX)")
    right.set_ylabel("probability a_j")
    right.grid(True, axis="y", which="both", alpha=0.3)
    fig.tight_layout(rect=(0, 0, 1, 0.9))
    fig.suptitle(f"IEEE 802.11 with interference: {getattr(model, 'n_stations', '?')} stations, "
                 f"p_if={getattr(model, 'p_if', '?')}" + (f"\n{caption}" if caption else ""), fontsize=9)
    return _save(fig, path)


def plot_gains(scores: list[dict[str, Any]], path: Path, caption: str = "",
               top: int = 8) -> Path:
    """RMSE / Hold per scenario for the best ``top`` variants (below 1: better than Hold)."""
    plt = _pyplot()
    shown = [r for r in scores if r["policy"] != "hold"][:top]
    scenarios = [k[:-6] for k in (scores[0] if scores else {})
                 if k.endswith(" /hold") and k not in ("geomean /hold", "worst /hold")]
    fig, ax = plt.subplots(figsize=(8.5, 3.8))
    colours = _colours(["hold"] + [r["policy"] for r in shown])
    width = 0.8 / max(len(shown), 1)
    for j, row in enumerate(shown):
        x = np.arange(len(scenarios)) + (j - (len(shown) - 1) / 2) * width
        ax.bar(x, [row[f"{s} /hold"] for s in scenarios], width,
               color=colours[row["policy"]],
               label=row["policy"] + ("" if row["eligible"] else " (not eligible)"))
    ax.axhline(1.0, color=colours["hold"], lw=1.2, ls="--", label="hold = 1")
    ax.set_xticks(np.arange(len(scenarios)), [t.replace(", ", "\n") for t in scenarios],
                  fontsize=7)
    ax.set_yscale("log")
    ax.set_ylabel("mean RMSE / Hold's")
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=7)
    ax.set_title("Each variant against the stock robot (lower is better)"
                 + (f"\n{caption}" if caption else ""), fontsize=9)
    return _save(fig, path)


def plot_calibration(calibrations: dict[str, Any], path: Path, caption: str = "") -> Path:
    """The calibration curves of ``auto`` policies: mean squared joint error (as RMS joint
    error, rad) after k consecutive misses, of Hold, the stabilised chain and the chosen
    policy, one panel per :class:`~foreco.recovery.policy.Calibration` (by title)."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(calibrations), figsize=(5.2 * len(calibrations), 3.8),
                             squeeze=False)
    for ax, (title, c) in zip(axes[0], calibrations.items()):
        k = np.arange(1, len(c.hold) + 1)
        for name, curve, style in (("Hold", c.hold, dict(color="tab:red", lw=1.5)),
                                   ("chosen auto policy", c.chosen,
                                    dict(color="black", lw=3, alpha=0.5)),
                                   (f"stabilised chain (velocity radius <= {c.max_radius:g})",
                                    c.chain, dict(color="tab:blue", ls="--", lw=1.2))):
            ax.plot(k * c.period_s * 1e3, np.sqrt(np.asarray(curve)), label=name, **style)
        ax.set_xlabel(f"consecutive misses [ms; {c.period_s * 1e3:.4g} ms each]\n"
                      + textwrap.fill(c.note, 80), fontsize=8)
        ax.set_ylabel("RMS joint error after k misses [rad]")
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
        ax.set_title(textwrap.fill(title, 60), fontsize=9)
        ax.legend(fontsize=7, loc="lower right")
    fig.suptitle("Calibration of the auto policy (validation data)" +
                 (f"; {caption}" if caption else ""), fontsize=9, y=1.02)
    return _save(fig, path)
