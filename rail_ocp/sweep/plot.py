"""Plots of a sweep: each summary figure against the swept axes.

One axis: the figure against it (a line). Two axes: a heat map where both are numeric,
else one line per value of the other axis. The grid's axes are plotted where the spec has
a grid (the cases' extra axes are left out, random samples averaged per grid point);
otherwise every axis that varies.

With ``[sweep.plot] x``, each figure is drawn against that column (an axis or another
summary figure: energy against the trip time each run achieved), a line per value of
``lines`` and a panel per value of ``panels``.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pandas as pd

from rail_ocp.sweep.commands import COMMANDS
from rail_ocp.sweep.spec import SweepSpec

__all__ = ["plot_results"]

log = logging.getLogger(__name__)


def _numeric(col: pd.Series) -> bool:
    return pd.api.types.is_numeric_dtype(col) and not pd.api.types.is_bool_dtype(col)


def _log_scale(values: np.ndarray) -> bool:
    """A positive axis spanning more than a decade is drawn on a log scale."""
    values = np.asarray(values, dtype=float)
    return bool(values.min() > 0 and values.max() / values.min() > 10)


def _plot_axes(frame: pd.DataFrame, spec: SweepSpec) -> tuple[pd.DataFrame, list[str]]:
    """The rows and axes to plot (see the module docstring)."""
    if spec.grid:
        others = [a for a in spec.axes if a not in spec.grid and not (spec.random and a in spec.random.axes)]
        keep = np.ones(len(frame), dtype=bool)
        for axis in others:
            default = spec.defaults.get(axis)
            keep &= frame[axis].isna().to_numpy() if default is None else (frame[axis] == default).to_numpy()
        return frame[keep], [a for a in spec.grid if len(spec.grid[a]) > 1]
    return frame, [a for a in spec.axes if frame[a].nunique(dropna=True) > 1]


def plot_results(frame: pd.DataFrame, spec: SweepSpec, out: Path) -> list[Path]:
    """Draw each summary figure (``[sweep.plot] figures``, or the command's) against the
    swept axes; ``[sweep.plot] contours`` marks levels (a contour on a heat map, a line
    elsewhere). Writes ``out/<figure>.png``; returns the paths."""
    import matplotlib.pyplot as plt

    from rail_ocp.reports.plots import save_figure

    ok = frame[frame["status"] == "ok"]
    figures = spec.plot.figures or list(COMMANDS[spec.command].figures)
    if spec.plot.x is not None:
        return _against(ok, spec, figures, out)
    rows, axes = _plot_axes(ok, spec)
    paths = []
    if not 1 <= len(axes) <= 2 or rows.empty:
        log.warning("no plot: %d swept axes with results (plots take one or two)", len(axes))
        return paths
    for fig_name in figures:
        if fig_name not in rows or not _numeric(rows[fig_name]) or rows[fig_name].isna().all():
            log.info("no plot of %s: not a number in these results", fig_name)
            continue
        levels = spec.plot.contours.get(fig_name, [])
        fig, ax = plt.subplots(figsize=(6.4, 4.8))
        if len(axes) == 2 and all(_numeric(rows[a]) for a in axes):
            _heat_map(fig, ax, rows, axes, fig_name, levels)
        else:
            _lines(ax, rows, axes, fig_name, levels)
        ax.set_title(f"{spec.name}: {fig_name}", fontsize=10)
        paths.append(save_figure(fig, out / f"{fig_name.replace('/', '_')}.png"))
    return paths


def _heat_map(
    fig: object, ax: object, rows: pd.DataFrame, axes: list[str], name: str, levels: list[float]
) -> None:
    """A heat map with each cell's value written in it (up to 12 x 12 cells); the colour
    range reaches every marked level, drawn on the colour bar and, where the map crosses
    it, as a contour."""
    from matplotlib.colors import LogNorm, Normalize

    x_axis, y_axis = axes
    table = rows.pivot_table(index=y_axis, columns=x_axis, values=name, aggfunc="mean")
    xs, ys, zs = table.columns.to_numpy(float), table.index.to_numpy(float), table.to_numpy(float)
    lo, hi = min([np.nanmin(zs), *levels]), max([np.nanmax(zs), *levels])
    norm = LogNorm(lo, hi) if lo > 0 and hi / lo > 3 else Normalize(lo, hi)
    mesh = ax.pcolormesh(xs, ys, zs, shading="nearest", cmap="viridis", norm=norm)
    bar = fig.colorbar(mesh, ax=ax, label=name)
    for level in levels:
        bar.ax.axhline(level, color="tab:red", lw=2)
        bar.ax.text(-0.15, level, f"{level:g}", color="tab:red", ha="right", va="center", fontsize=8,
                    transform=bar.ax.get_yaxis_transform())  # fmt: skip
        if len(xs) > 1 and len(ys) > 1 and np.nanmin(zs) < level < np.nanmax(zs):
            cs = ax.contour(xs, ys, zs, levels=[level], colors="tab:red")
            ax.clabel(cs, fmt=f"{level:g}")
    if zs.shape[0] <= 12 and zs.shape[1] <= 12:
        for i, y in enumerate(ys):
            for j, x in enumerate(xs):
                if np.isfinite(zs[i, j]):
                    ax.text(x, y, f"{zs[i, j]:.4g}", ha="center", va="center", fontsize=6, color="w")
    ax.set(xlabel=x_axis, ylabel=y_axis)
    ax.set_xscale("log" if _log_scale(xs) else "linear")
    ax.set_yscale("log" if _log_scale(ys) else "linear")


def _lines(ax: object, rows: pd.DataFrame, axes: list[str], name: str, levels: list[float]) -> None:
    x_axis = next((a for a in axes if _numeric(rows[a])), axes[0])
    groups = [a for a in axes if a != x_axis]
    parts = rows.groupby(groups, sort=False) if groups else [(None, rows)]
    for key, part in parts:
        line = part.groupby(x_axis, sort=True)[name].mean()
        label = None if key is None else f"{groups[0]} = {key[0] if isinstance(key, tuple) else key}"
        ax.plot(line.index, line.to_numpy(), "o-", label=label)
    for level in levels:
        ax.axhline(level, color="tab:red", ls="--", lw=1, label=f"{level:g}")
    if _numeric(rows[x_axis]) and _log_scale(rows[x_axis].to_numpy()):
        ax.set_xscale("log")
    ax.set(xlabel=x_axis, ylabel=name)
    ax.grid(alpha=0.3)
    if groups or levels:
        ax.legend(fontsize=8)


def _against(rows: pd.DataFrame, spec: SweepSpec, figures: list[str], out: Path) -> list[Path]:
    """Each figure against the column ``x``: a panel per value of ``panels``, in each a
    line per value of ``lines`` through the points sorted by ``x``."""
    import matplotlib.pyplot as plt

    from rail_ocp.reports.plots import save_figure

    x, lines, panels = spec.plot.x, spec.plot.lines, spec.plot.panels
    paths: list[Path] = []
    if rows.empty or x not in rows or not _numeric(rows[x]):
        log.warning("no plot: no numeric column %r in the results that succeeded", x)
        return paths
    keys = list(dict.fromkeys(rows[panels])) if panels else [None]
    for fig_name in figures:
        if fig_name not in rows or not _numeric(rows[fig_name]) or rows[fig_name].isna().all():
            log.info("no plot of %s: not a number in these results", fig_name)
            continue
        cols = min(len(keys), 3)
        n_rows = -(-len(keys) // cols)
        fig, axs = plt.subplots(
            n_rows, cols, figsize=(4.8 * cols, 3.8 * n_rows), squeeze=False, layout="constrained"
        )
        for ax, key in zip(axs.flat, keys, strict=False):
            part = rows if key is None else rows[rows[panels] == key]
            groups = part.groupby(lines, sort=True) if lines else [(None, part)]
            for value, line in groups:
                line = line.sort_values(x)
                label = None if value is None else f"{lines} = {value}"
                ax.plot(line[x], line[fig_name], "o-", label=label)
            ax.set(xlabel=x, ylabel=fig_name, title=None if key is None else str(key))
            ax.title.set_fontsize(9)
            ax.grid(alpha=0.3)
            if lines:
                ax.legend(fontsize=7)
        for ax in list(axs.flat)[len(keys) :]:
            ax.set_visible(False)
        fig.suptitle(f"{spec.name}: {fig_name} against {x}", fontsize=10)
        paths.append(save_figure(fig, out / f"{fig_name.replace('/', '_')}.png"))
    return paths
