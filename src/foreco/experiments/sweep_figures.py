"""The sweep's figures: the paper's mean-RMSE heatmaps and the policy / Hold ratio heatmaps.
Part of :mod:`foreco.experiments.sweep_report`, which re-exports both; matplotlib is imported
inside them."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from foreco.errors import DataError
from foreco.fileio import atomic_write_bytes
from foreco.experiments.sweep_means import (_as_columns, _format_ms, _format_value, _grid,
                                            _ordered_policies, policy_display_name)
from foreco.experiments.sweep_ratios import (_SPACES, _format_ratio_value, has_column,
                                             ratio_grid)

__all__ = ["plot_heatmaps", "plot_ratio_heatmaps"]

# ---------------------------------------------------------------------------------------------
# figure


def _panel_grid(plt: Any, n_rows: int, robots: np.ndarray, t_if: np.ndarray, p_if: np.ndarray,
                margin_in: tuple[float, float]) -> tuple[Any, Any, int]:
    """Figure and axes of a heatmap grid (rows x robot counts), sized to the cells, and the
    font size of the cell labels; ``margin_in``: extra width and height (colour bar, titles)."""
    cell_in = 0.52 if max(t_if.size, p_if.size) > 6 else 0.8
    panel_w = max(3.2, cell_in * t_if.size + 1.1)
    panel_h = max(2.8, cell_in * p_if.size + 0.9)
    fig, axes = plt.subplots(n_rows, robots.size,
                             figsize=(panel_w * robots.size + margin_in[0],
                                      panel_h * n_rows + margin_in[1]),
                             squeeze=False, layout="constrained")
    n_cells = t_if.size * p_if.size
    return fig, axes, 8 if n_cells <= 36 else 7 if n_cells <= 120 else 6


def plot_heatmaps(means: Any, path: str | Path, caption: str = "") -> Path:
    """The paper's sweep figure: mean RMSE heatmaps, rows = policies, columns = robot counts.

    Each panel spans interference duration (x, in ms, the grid's log-spaced values as labels)
    by interference probability (y); every cell shows its mean RMSE in mm, and all panels
    share one logarithmic colour scale and one colour bar.

    Parameters
    ----------
    means : pyarrow.Table
        Output of :func:`cell_means`.
    path : path
        Where the PNG goes (written atomically).
    caption : str
        An extra line under the title (e.g. seed and config hash).

    Returns
    -------
    Path
        ``path``.
    """
    import io

    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    cols = _as_columns(means)
    if cols["policy"].size == 0:
        raise DataError("'means' has no rows; nothing to plot")
    policies = _ordered_policies(cols["policy"].tolist())
    robots = np.unique(cols["robots"])
    t_if = np.unique(cols["t_if_s"])
    p_if = np.unique(cols["p_if"])
    grids = {(p, int(r)): _grid(cols, p, int(r), t_if, p_if) for p in policies for r in robots}

    values = cols["rmse_mm_mean"]
    positive = values[np.isfinite(values) & (values > 0)]
    vmax = float(positive.max()) if positive.size else 1.0
    # a floor 6 decades below the worst cell: rounding-level errors (1e-16 mm) would
    # otherwise stretch the scale over 18 decades and leave every real difference in one hue
    vmin = max(float(positive.min()), vmax * 1e-6) if positive.size else 1e-3
    if vmax <= vmin:
        vmin, vmax = vmin / 2, vmax * 2
    norm = LogNorm(vmin=vmin, vmax=vmax)
    cmap = plt.get_cmap("viridis").with_extremes(bad="lightgrey")

    fig, axes, font = _panel_grid(plt, len(policies), robots, t_if, p_if, (1.2, 0.8))
    image = None
    for i, policy in enumerate(policies):
        for j, r in enumerate(robots):
            ax = axes[i, j]
            grid = grids[(policy, int(r))]
            # LogNorm cannot show 0 (no command missed): such cells take the lowest colour
            shown = np.where(grid > 0, grid, np.where(grid == 0, vmin, np.nan))
            image = ax.imshow(np.ma.masked_invalid(shown), origin="lower", aspect="auto",
                              cmap=cmap, norm=norm, interpolation="nearest")
            for y in range(p_if.size):
                for x in range(t_if.size):
                    value = grid[y, x]
                    if np.isfinite(value):
                        r_, g_, b_, _ = cmap(norm(max(value, vmin)))
                        dark = 0.299 * r_ + 0.587 * g_ + 0.114 * b_ < 0.5
                        colour = "white" if dark else "black"
                    else:
                        colour = "black"
                    ax.text(x, y, _format_value(value), ha="center", va="center",
                            fontsize=font, color=colour)
            _label_panel(ax, t_if, p_if, f"{policy_display_name(policy)} - {int(r)} robots",
                         last_row=i == axes.shape[0] - 1, first_column=j == 0)
    bar = fig.colorbar(image, ax=axes.ravel().tolist(), shrink=0.9, pad=0.01)
    bar.set_label("mean end-effector RMSE [mm] (log scale)", fontsize=8)
    bar.ax.tick_params(labelsize=7)
    fig.suptitle("Trajectory RMSE under 802.11 interference" + (f"\n{caption}" if caption else ""),
                 fontsize=10)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=130)
    plt.close(fig)
    return atomic_write_bytes(path, buffer.getvalue())


def _ratio_ticks(limit: float) -> list[float]:
    """Colour-bar ticks of a log scale from 1/limit to limit, 1 in the middle."""
    if limit >= 10:
        top = int(math.floor(math.log10(limit)))
        step = max(1, math.ceil(top / 3))
        ups = [10.0 ** k for k in range(step, top + 1, step)]
    else:
        ups = [u for u in (1.05, 1.1, 1.25, 1.5, 2, 3, 5) if u <= limit * 1.0001]
        ups = ups[-3:] if len(ups) > 3 else ups
    return sorted([1 / u for u in ups] + [1.0] + ups)


def plot_ratio_heatmaps(means: Any, policy: str, path: str | Path, baseline: str = "hold",
                        caption: str = "") -> Path:
    """Heatmaps of ``policy mean / baseline mean`` RMSE per cell (see :func:`ratio_grid`).

    Rows: command space (``rmse_mm``) and, when the results have it, arm space
    (``arm_rmse_mm``); columns: robot counts; each panel spans interference duration (x, ms)
    by probability (y). The colour scale is logarithmic and symmetric about 1 (blue: better
    than the baseline, red: worse), shared by all panels; every cell shows its ratio, a cell
    above 1 is outlined and hatched, a cell where the baseline's mean is 0 is grey "n/a" and
    a cell without results grey "-".

    Returns
    -------
    Path
        ``path`` (written atomically).
    """
    import io

    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm
    from matplotlib.patches import Rectangle

    grids = [ratio_grid(means, policy, "rmse_mm", baseline)]
    if has_column(means, "arm_rmse_mm"):
        grids.append(ratio_grid(means, policy, "arm_rmse_mm", baseline))
    first = grids[0]
    robots, t_if, p_if = first.robots, first.t_if_s, first.p_if
    ratios = np.concatenate([g.ratio[g.defined] for g in grids])
    positive = ratios[np.isfinite(ratios) & (ratios > 0)]
    spread = float(np.max(np.abs(np.log10(positive)))) if positive.size else 0.0
    limit = min(max(10.0 ** spread * 1.02, 1.25), 1e4)
    norm = LogNorm(vmin=1 / limit, vmax=limit)
    cmap = plt.get_cmap("RdBu_r").with_extremes(bad="0.62")
    name = "Hold" if baseline == "hold" else baseline

    fig, axes, font = _panel_grid(plt, len(grids), robots, t_if, p_if, (1.4, 1.1))
    image = None
    for i, grid in enumerate(grids):
        for j, r in enumerate(robots):
            ax = axes[i, j]
            ratio = grid.ratio[j]
            shown = np.where(ratio > 0, np.clip(ratio, 1 / limit, limit),
                             np.where(ratio == 0, 1 / limit, np.nan))
            image = ax.imshow(np.ma.masked_invalid(shown), origin="lower", aspect="auto",
                              cmap=cmap, norm=norm, interpolation="nearest")
            worse = grid.worse(1.0)[j]
            for y in range(p_if.size):
                for x in range(t_if.size):
                    value = ratio[y, x]
                    if grid.baseline_zero[j, y, x]:
                        ax.text(x, y, "n/a", ha="center", va="center", fontsize=font,
                                color="black")
                        continue
                    if not grid.present[j, y, x]:
                        ax.text(x, y, "-", ha="center", va="center", fontsize=font,
                                color="black")
                        continue
                    r_, g_, b_, _ = cmap(norm(shown[y, x]))
                    dark = 0.299 * r_ + 0.587 * g_ + 0.114 * b_ < 0.5
                    if worse[y, x]:
                        ax.add_patch(Rectangle((x - 0.5, y - 0.5), 1, 1, fill=False, hatch="///",
                                               edgecolor=(0, 0, 0, 0.35), linewidth=0))
                        ax.add_patch(Rectangle((x - 0.46, y - 0.46), 0.92, 0.92, fill=False,
                                               edgecolor="black", linewidth=1.8))
                        ax.text(x, y, _format_ratio_value(value), ha="center", va="center",
                                fontsize=font, color="black", fontweight="bold",
                                bbox={"boxstyle": "round,pad=0.15", "facecolor": "white",
                                      "edgecolor": "none", "alpha": 0.8})
                    else:
                        ax.text(x, y, _format_ratio_value(value), ha="center", va="center",
                                fontsize=font, color="white" if dark else "black")
            _label_panel(ax, t_if, p_if,
                         f"{_SPACES.get(grid.column, grid.column)} - {int(r)} robots",
                         last_row=i == axes.shape[0] - 1, first_column=j == 0)
    bar = fig.colorbar(image, ax=axes.ravel().tolist(), shrink=0.9, pad=0.01)
    ticks = _ratio_ticks(limit)
    bar.set_ticks(ticks, labels=[f"{t:.3g}" for t in ticks])
    bar.ax.minorticks_off()
    bar.set_label(f"policy / {name} (mean RMSE), log scale; > 1: worse than {name}", fontsize=8)
    bar.ax.tick_params(labelsize=7)
    worst = ", ".join(f"{_SPACES.get(g.column, g.column)} {int(g.worse(1.0).sum())} of "
                      f"{int(g.defined.sum())}" for g in grids)
    fig.suptitle(f"{policy_display_name(policy)} / {policy_display_name(baseline)}: mean RMSE "
                 f"ratio per cell\nboxed, hatched: worse than {name} (ratio > 1; {worst}); "
                 f"n/a: {name}'s error is 0" + (f"\n{caption}" if caption else ""), fontsize=10)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=130)
    plt.close(fig)
    return atomic_write_bytes(path, buffer.getvalue())


def _label_panel(ax, t_if, p_if, title: str, last_row: bool, first_column: bool) -> None:  # noqa: ANN001
    """Ticks, title and (on the outer panels only) axis labels of one heatmap panel."""
    ax.set_xticks(np.arange(t_if.size), [_format_ms(t) for t in t_if],
                  rotation=45 if t_if.size > 5 else 0, fontsize=7)
    ax.set_yticks(np.arange(p_if.size), [f"{p:.3g}" for p in p_if], fontsize=7)
    ax.set_title(title, fontsize=9)
    if last_row:
        ax.set_xlabel("interference duration $t_{if}$ [ms]", fontsize=8)
    if first_column:
        ax.set_ylabel("interference probability $p_{if}$", fontsize=8)

