"""Figures of the report, drawn with rliable's plot helpers on figures that never touch pyplot's global state.

Figures are :class:`matplotlib.figure.Figure` objects rendered by the Agg canvas: no display, no backend switch
(importing this module in a notebook leaves its inline backend alone). Legends are always built from the line
handles: rliable's ``plot_performance_profiles`` draws a CI band after each line, so a legend given plain names
labels the bands instead of the lines.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from rliable import plot_utils

PANEL_SIZE = (4.2, 3.2)  # inches per panel
Y_SCALES = ("auto", "linear", "symlog")  # the learning curves' y axis (mp3rl report --y-scale)
SYMLOG_SPREAD = 30.0  # auto: symlog when the labels' typical |values| differ by this factor or more


def choose_y_scale(curves: pd.DataFrame, y_scale: str = "auto") -> tuple[str, float | None]:
    """The y axis for ``curves`` (columns label, iqm, ...): ``("linear", None)`` or ``("symlog", linthresh)``.

    ``"auto"`` takes symlog when the labels' median ``|iqm|`` over their curves differ by ``SYMLOG_SPREAD`` or more
    (one method's returns in the thousands flatten the others' on a linear axis, as SAC's on the sparse reacher);
    the linear band is ``|y| < linthresh``, the power of ten at or below a tenth of the smallest such median.
    """
    if y_scale not in Y_SCALES:
        raise ValueError(f"y_scale: {y_scale!r}; allowed: {list(Y_SCALES)}")
    magnitude = curves.assign(magnitude=curves["iqm"].abs()).groupby("label")["magnitude"].median()
    typical = magnitude.dropna().to_numpy(float)
    typical = typical[typical > 0]
    spread = len(typical) >= 2 and typical.max() >= SYMLOG_SPREAD * typical.min()
    if y_scale == "linear" or (y_scale == "auto" and not spread):
        return "linear", None
    smallest = typical.min() if len(typical) else 1.0
    return "symlog", float(10.0 ** math.floor(math.log10(smallest / 10.0)))


def label_colors(labels: Sequence[str]) -> dict[str, tuple]:
    """A fixed colour per label (tab10, tab20 beyond 10 labels), the same in every figure of a report."""
    from matplotlib import colormaps

    cmap = colormaps["tab10" if len(labels) <= 10 else "tab20"]
    return {label: cmap(i % cmap.N) for i, label in enumerate(labels)}


def _new_figure(num_panels: int, max_cols: int = 4) -> tuple[Figure, list]:
    cols = min(num_panels, max_cols)
    rows = math.ceil(num_panels / cols)
    fig = Figure(figsize=(PANEL_SIZE[0] * cols, PANEL_SIZE[1] * rows + 0.6), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False).ravel().tolist()
    for ax in axes[num_panels:]:
        ax.set_visible(False)
    return fig, axes[:num_panels]


def legend_from_lines(fig: Figure, axes: Sequence) -> None:
    """One figure legend with one entry per labelled line (``Line2D``) of the axes, never the CI bands."""
    handles: dict[str, Line2D] = {}
    for ax in axes:
        for line in ax.get_lines():
            label = line.get_label()
            if label and not label.startswith("_") and label not in handles:
                handles[label] = line
    if not handles:
        return
    # as many columns as fit the figure's width (at most 5): a legend wider than the figure is cut off on both sides
    for ncols in range(min(len(handles), 5), 0, -1):
        legend = fig.legend(
            list(handles.values()), list(handles), loc="outside lower center", ncols=ncols, frameon=False
        )
        if ncols == 1 or legend.get_window_extent().width <= fig.bbox.width:
            return
        legend.remove()


def _per_label(
    frame: pd.DataFrame, colors: Mapping[str, tuple], x: str, value: str
) -> tuple[list[str], np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]]:
    """rliable's plotting inputs from a tidy ``frame`` (columns label, ``x``, ``value``, lower, upper): the labels
    of the frame in ``colors`` order, the sorted x values [X], and per label ``value`` [X] and its (lower, upper)
    band [2, X] on them (NaN where the label lacks an x: rliable takes one x array for all labels)."""
    labels = [label for label in colors if label in set(frame["label"])]
    xs = np.sort(frame[x].unique())
    point, interval = {}, {}
    for label in labels:
        rows = frame[frame["label"] == label].set_index(x).reindex(xs)
        point[label] = rows[value].to_numpy(float)
        interval[label] = np.stack([rows["lower"].to_numpy(float), rows["upper"].to_numpy(float)])
    return labels, xs, point, interval


def _curve_on_axis(
    ax, curves: pd.DataFrame, colors: Mapping[str, tuple], xlabel: str, ylabel: str, y_scale: str = "auto"
) -> None:
    """rliable's sample-efficiency plot of ``curves`` (columns label, env_steps, iqm, lower, upper); labels that
    lack a step get NaN there (a gap in the line), since rliable takes one x array for all labels. The y axis as
    :func:`choose_y_scale` says; a symlog axis says so in its label."""
    scale, linthresh = choose_y_scale(curves, y_scale)
    if scale == "symlog":
        ylabel = f"{ylabel} (symlog, linear within ±{linthresh:g})"
    labels, steps, point, interval = _per_label(curves, colors, "env_steps", "iqm")
    plot_utils.plot_sample_efficiency_curve(
        steps,
        point,
        interval,
        algorithms=labels,
        colors=dict(colors),
        ax=ax,
        xlabel=xlabel,
        ylabel=ylabel,
        labelsize="medium",
        ticklabelsize="small",
        marker="",
        linewidth=1.8,
        wrect=4,
        hrect=4,
    )
    if scale == "symlog":
        ax.set_yscale("symlog", linthresh=linthresh)


def plot_learning_curves(
    curves_by_task: Mapping[str, pd.DataFrame],
    colors: Mapping[str, tuple],
    title: str,
    ylabel: str,
    y_scale: str = "auto",
) -> Figure:
    """Figures 3, 4, 6: one panel per task, IQM over seeds vs env steps with its bootstrap band, one line per
    label. ``curves_by_task``: task id -> :func:`~mp3rl.analysis.metrics.sample_efficiency` frame of that task;
    ``y_scale``: see :func:`choose_y_scale` (per panel)."""
    fig, axes = _new_figure(len(curves_by_task))
    for ax, (task, curves) in zip(axes, curves_by_task.items()):
        _curve_on_axis(ax, curves, colors, "env steps", ylabel, y_scale)
        ax.set_title(task, fontsize="medium")
    fig.suptitle(title)
    legend_from_lines(fig, axes)
    return fig


def plot_aggregate_curve(
    curves: pd.DataFrame, colors: Mapping[str, tuple], title: str, ylabel: str, y_scale: str = "auto"
) -> Figure:
    """Figure 5a: IQM over all runs and tasks of an experiment vs env steps, with bootstrap bands."""
    fig, axes = _new_figure(1)
    _curve_on_axis(axes[0], curves, colors, "env steps", ylabel, y_scale)
    fig.suptitle(title)
    legend_from_lines(fig, axes)
    return fig


def plot_performance_profile(profiles: pd.DataFrame, colors: Mapping[str, tuple], title: str, xlabel: str) -> Figure:
    """Figure 5b: fraction of runs with score > tau, with bootstrap bands, by rliable's
    ``plot_performance_profiles``; legend from the line handles."""
    labels, taus, point, interval = _per_label(profiles, colors, "tau", "fraction")
    fig, axes = _new_figure(1)
    plot_utils.plot_performance_profiles(
        point,
        taus,
        performance_profile_cis=interval,
        colors={label: colors[label] for label in labels},
        ax=axes[0],
        xlabel=xlabel,
        ylabel=r"fraction of runs with score > $\tau$",
        labelsize="medium",
        ticklabelsize="small",
        wrect=4,
        hrect=4,
    )
    fig.suptitle(title)
    legend_from_lines(fig, axes)
    return fig


def plot_ablation_heatmaps(
    table: pd.DataFrame, metric: str, rows: str = "replan_every", cols: str = "num_basis"
) -> Figure:
    """Figure 7: per (task, algorithm) a heat map of the median final score over k (rows) x N (columns), each
    cell annotated with median and standard deviation; empty cells are grid points without runs."""
    panels = list(table.groupby(["task", "algorithm"], sort=True))
    fig, axes = _new_figure(len(panels), max_cols=2)
    image = None
    low, high = float(np.nanmin(table["median"])), float(np.nanmax(table["median"]))
    if low >= 0.0 and high <= 1.0:  # a rate: the full [0, 1] scale, comparable across panels and reports
        low, high = 0.0, 1.0
    high = max(high, low + 1e-9)
    for ax, ((task, algorithm), cells) in zip(axes, panels):
        ks, ns = sorted(cells[rows].unique()), sorted(cells[cols].unique())
        median = np.full((len(ks), len(ns)), np.nan)
        std = np.full_like(median, np.nan)
        for cell in cells.itertuples(index=False):
            i, j = ks.index(getattr(cell, rows)), ns.index(getattr(cell, cols))
            median[i, j], std[i, j] = cell.median, cell.std
        image = ax.imshow(median, cmap="viridis", vmin=low, vmax=high, aspect="auto")
        for i in range(len(ks)):
            for j in range(len(ns)):
                if not np.isnan(median[i, j]):
                    ax.text(
                        j,
                        i,
                        f"{median[i, j]:.2f}\n±{std[i, j]:.2f}",
                        ha="center",
                        va="center",
                        fontsize="x-small",
                        color="white" if median[i, j] < (low + high) / 2 else "black",
                    )
        ax.set_xticks(range(len(ns)), [str(n) for n in ns])
        ax.set_yticks(range(len(ks)), [str(k) for k in ks])
        ax.set_xlabel(f"number of basis functions N ({cols})")
        ax.set_ylabel(f"replanning every k steps ({rows})")
        ax.set_title(f"{task}\n{algorithm}", fontsize="medium")
    if image is not None:
        fig.colorbar(image, ax=axes, label=f"median final {metric}")
    return fig


def save_figure(fig: Figure, out_dir: Path, stem: str) -> tuple[str, str]:
    """Write ``<stem>.png`` (150 dpi) and ``<stem>.svg`` into ``out_dir``; returns the two file names."""
    out_dir = Path(out_dir)
    fig.savefig(out_dir / f"{stem}.png", dpi=150)
    fig.savefig(out_dir / f"{stem}.svg")
    return f"{stem}.png", f"{stem}.svg"
