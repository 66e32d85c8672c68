"""Figures in the style of the paper's Figs. 4-10, and overlays for comparisons.

matplotlib is imported here only, so commands that do not plot do not pay for it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from rail_ocp.io.files import write_atomic
from rail_ocp.model.solution import Solution

__all__ = ["plot_overlay", "plot_solution", "reference_label", "save_figure", "speed_limit_along"]


def save_figure(fig: plt.Figure, path: Path) -> Path:
    """Save a figure as PNG, atomically, and close it."""
    try:
        return write_atomic(path, lambda tmp: fig.savefig(tmp, format="png", dpi=120))
    finally:
        plt.close(fig)


def speed_limit_along(sol: Solution) -> np.ndarray:
    """The speed limit at the locomotive carbody's position at every output time."""
    limits = sol.model.route.speed_limits_mps
    starts = np.array([pos for pos, _ in limits])
    values = np.array([v for _, v in limits])
    return values[np.clip(np.searchsorted(starts, sol.position_m, side="right") - 1, 0, len(values) - 1)]


def reference_label(sol: Solution) -> str:
    """What the reference speed is: the exponential of Eq. (18), or the speed-limit profile."""
    profile = sol.info.get("reference_profile")
    if profile is None:  # as ReferenceSettings' "auto" decides
        profile = "exponential" if len(sol.model.route.speed_limits_mps) == 1 else "speed_limits"
    return {
        "exponential": "reference (Eq. 18)",
        "speed_limits": "speed-limit reference",
        "step": "reference (step)",
        "ramp": "reference (ramp)",
    }.get(str(profile), "reference")


def _limit(ax: plt.Axes, sol: Solution) -> float:
    """Draw the speed limit (a step line over time on a line with several); return its top."""
    limits = sol.model.route.speed_limits_mps
    if len(limits) == 1:
        ax.axhline(limits[0][1], color="tab:red", ls="--", lw=1, label="speed restriction")
        return float(limits[0][1])
    along = speed_limit_along(sol)
    ax.plot(sol.time_s, along, color="tab:red", ls="--", lw=1, drawstyle="steps-post", label="speed limit")
    return float(along.max())


def _speed_axes(ax: plt.Axes, solutions: Sequence[Solution]) -> None:
    """The speed axis from zero to above everything drawn: speeds, the reference, the limit."""
    top = _limit(ax, solutions[0])
    for sol in solutions:
        top = max(top, float(np.nanmax(sol.speed_mps)))
        if sol.reference_speed_mps is not None:
            top = max(top, float(np.nanmax(sol.reference_speed_mps)))
    ax.set_ylim(min(0.0, *(float(np.nanmin(s.speed_mps)) for s in solutions)), top * 1.08)


def plot_solution(sol: Solution, out_dir: Path, prefix: str | None = None) -> list[Path]:
    """Speed, tractive force, voltage and positions against time (paper Figs. 4-10)."""
    prefix = prefix or sol.method
    t = sol.time_s
    paths = []

    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(t, sol.speed_mps, label="carbody speed")
    if sol.reference_speed_mps is not None:
        ax.plot(t, sol.reference_speed_mps, "k:", lw=1, label=reference_label(sol))
    _speed_axes(ax, [sol])
    ax.set(xlabel="Time [s]", ylabel="Speed [m/s]", title=f"Speed, {sol.method} ({sol.model.route.name})")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right" if len(sol.model.route.speed_limits_mps) == 1 else "best", fontsize=8)
    paths.append(save_figure(fig, out_dir / f"{prefix}_speed.png"))

    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(t, sol.tractive_force_N)
    ax.set(xlabel="Time [s]", ylabel="Tractive force [N]", title=f"Tractive force, {sol.method}")
    ax.set_ylim(0, np.percentile(sol.tractive_force_N, 99.5) * 1.3)
    ax.grid(alpha=0.3)
    paths.append(save_figure(fig, out_dir / f"{prefix}_tractive_force.png"))

    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(t, sol.voltage_V)
    ax.set(xlabel="Time [s]", ylabel="Track voltage [V]", title=f"Track voltage, {sol.method}")
    ax.set_ylim(0, max(8.0, np.percentile(sol.voltage_V, 99.5) * 1.2))
    ax.grid(alpha=0.3)
    paths.append(save_figure(fig, out_dir / f"{prefix}_voltage.png"))

    x, y = sol.model.geometry.xy_at(sol.position_m)
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(t, x, label="longitudinal x")
    ax.plot(t, y, label="lateral y")
    ax.set(xlabel="Time [s]", ylabel="Position [m]", title=f"Carbody Earth-frame position, {sol.method}")
    ax.grid(alpha=0.3)
    ax.legend()
    paths.append(save_figure(fig, out_dir / f"{prefix}_positions.png"))
    return paths


def plot_overlay(
    solutions: Sequence[Solution], out_dir: Path, prefix: str = "compare", labels: Sequence[str] | None = None
) -> list[Path]:
    """Speed, voltage and tractive force of several solutions on shared axes."""
    labels = labels or [s.method for s in solutions]
    paths = []
    for key, ylabel in (
        ("speed", "Speed [m/s]"),
        ("voltage", "Track voltage [V]"),
        ("tractive_force", "Tractive force [N]"),
    ):
        fig, ax = plt.subplots(figsize=(7, 4))
        for sol, label in zip(solutions, labels, strict=True):
            series = {
                "speed": sol.speed_mps,
                "voltage": sol.voltage_V,
                "tractive_force": sol.tractive_force_N,
            }[key]
            ax.plot(sol.time_s, series, label=label, lw=1.2)
        if key == "speed" and solutions[0].reference_speed_mps is not None:
            ref = solutions[0]
            ax.plot(ref.time_s, ref.reference_speed_mps, "k:", lw=1, label=reference_label(ref))
        if key == "speed":
            _speed_axes(ax, solutions)
        else:
            vals = np.concatenate(
                [{"voltage": s.voltage_V, "tractive_force": s.tractive_force_N}[key] for s in solutions]
            )
            ax.set_ylim(0, np.percentile(vals, 99.5) * 1.25)
        ax.set(xlabel="Time [s]", ylabel=ylabel, title=f"{ylabel.split(' [')[0]}: {' vs '.join(labels)}")
        ax.grid(alpha=0.3)
        ax.legend()
        paths.append(save_figure(fig, out_dir / f"{prefix}_{key}.png"))
    return paths


def plot_sweep(frame: object, summary: dict, out_dir: Path, prefix: str = "sweep_gain") -> list[Path]:
    """Steady-voltage error of feedback IS against the gain, log-log, per section."""
    import pandas as pd

    assert isinstance(frame, pd.DataFrame)
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for section, grp in frame.groupby("section", sort=False):
        ok = grp[grp["stable"]]
        ax.loglog(ok["gain_V_per_mps"], ok["voltage_error_V"], "o-", label=str(section))
    gains = frame["gain_V_per_mps"].to_numpy()
    ref = frame[frame["stable"]]["voltage_error_V"].max()
    ax.loglog(gains, ref * gains.min() / gains, "k:", lw=1, label="slope -1")
    k_crit = summary.get("critical_gain_V_per_mps")
    if k_crit:
        ax.axvline(k_crit, color="tab:red", ls="--", lw=1, label=f"critical gain {k_crit:.0f}")
    slope = summary.get("fitted_slope")
    title = "Feedback IS steady-voltage error vs gain" + (f" (fitted slope {slope:.3f})" if slope else "")
    ax.set(xlabel="Gain K [V/(m/s)]", ylabel="|V_feedback - V_exact| [V]", title=title)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return [save_figure(fig, out_dir / f"{prefix}.png")]


def plot_zoom(
    solutions: Sequence[Solution],
    out_dir: Path,
    prefix: str,
    labels: Sequence[str] | None = None,
    panels: Sequence[str] = ("speed", "voltage"),
    after_s: float = 1.0,
    levels: dict[str, Sequence[tuple[float, str]]] | None = None,
) -> list[Path]:
    """Stacked panels zoomed onto the values after the start transient.

    The full-scale figures of :func:`plot_solution` and :func:`plot_overlay` start at zero,
    which hides differences of a few per cent (the 1/K error of feedback IS, the curve dip).
    Here each panel's y range is that of the data after ``after_s``, and ``levels`` maps a
    panel (``"speed"``, ``"voltage"``, ``"tractive_force"``) to ``(value, label)`` pairs drawn
    as dashed lines, e.g. the figures a paper reports. Writes ``{prefix}_zoom.png``.
    """
    labels = labels or [s.method for s in solutions]
    levels = levels or {}
    units = {"speed": "Speed [m/s]", "voltage": "Track voltage [V]", "tractive_force": "Tractive force [N]"}

    def series(sol: Solution, key: str) -> np.ndarray:
        return {"speed": sol.speed_mps, "voltage": sol.voltage_V, "tractive_force": sol.tractive_force_N}[key]

    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 3.2 * len(panels)), sharex=True, squeeze=False)
    t_end = max(float(s.time_s[-1]) for s in solutions)
    for ax, key in zip(axes[:, 0], panels, strict=True):
        late = []
        for sol, label in zip(solutions, labels, strict=True):
            y = series(sol, key)
            ax.plot(sol.time_s, y, label=label, lw=1.2)
            late.append(y[sol.time_s > after_s])
        if key == "speed" and solutions[0].reference_speed_mps is not None:
            ax.plot(solutions[0].time_s, solutions[0].reference_speed_mps, "k:", lw=1, label="reference")
        vals = np.concatenate([*late, np.array([v for v, _ in levels.get(key, ())])])
        lo, hi = float(np.min(vals)), float(np.max(vals))
        pad = max(0.08 * (hi - lo), 1e-3 * max(abs(hi), 1.0))
        ax.set_ylim(lo - pad, hi + pad)
        for value, text in levels.get(key, ()):
            ax.axhline(value, color="0.45", ls="--", lw=0.8)
            ax.annotate(text, (t_end, value), xytext=(3, 0), textcoords="offset points",
                        va="center", fontsize=7, color="0.3", annotation_clip=False)  # fmt: skip
        ax.set_xlim(after_s, t_end)
        ax.set_ylabel(units[key])
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    axes[-1, 0].set_xlabel("Time [s]")
    axes[0, 0].set_title(f"After the start transient (t > {after_s:g} s): {', '.join(labels)}", fontsize=10)
    fig.tight_layout()
    return [save_figure(fig, out_dir / f"{prefix}_zoom.png")]
