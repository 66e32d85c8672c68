"""Figures of a route: vertical and speed profiles against chainage, and the plan view.

Full-scale routes (1 km or longer) are drawn in km of chainage, km/h, permil and 1/km;
short ones such as the paper's test route in m, m/s, rise over run and 1/m.
"""

from __future__ import annotations

import logging
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from rail_ocp.model.geometry import RouteGeometry
from rail_ocp.reports.plots import save_figure
from rail_ocp.scenario import Route

__all__ = ["plot_route"]

logger = logging.getLogger(__name__)

FULL_SCALE_LENGTH_M = 1000.0
"""Routes at least this long are drawn in km, km/h, permil and 1/km."""

_MAX_SAMPLES = 200_000
# Legends above the panel's top right corner, clear of dense profiles.
_LEGEND = {
    "loc": "lower right",
    "bbox_to_anchor": (1.0, 1.0),
    "ncol": 2,
    "fontsize": "small",
    "frameon": False,
}


def _samples(route: Route) -> np.ndarray:
    """Chainages dense enough to resolve every smoothing transition."""
    length_m = route.length_m
    n = int(np.clip(8.0 * length_m / route.smoothing_length_m, 2000, _MAX_SAMPLES))
    return np.linspace(0.0, length_m, n)


def _exact_steps(profile: tuple[tuple[float, float], ...], length_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Breakpoints and values of a piecewise-constant profile for ``step(where="post")``."""
    pos = np.array([p for p, _ in profile] + [length_m])
    val = np.array([v for _, v in profile] + [profile[-1][1]])
    return pos, val


def plot_route(route: Route, out_dir: Path, prefix: str = "route") -> list[Path]:
    """Plot a route's profiles and plan view as PNG files.

    The profile figure has four stacked panels against chainage: altitude (from the
    exact gradient profile), gradient (exact steps and the smoothed profile the model
    uses), speed limits (steps) and curvature (exact, piecewise linear, and smoothed;
    positive to the left). The plan view is the exact Earth-frame track, equal aspect.
    Stops are marked in both (dotted lines, dots), and the finish if it is not a stop.

    Parameters
    ----------
    route
        The route to draw.
    out_dir
        Directory for the files; created if needed.
    prefix
        File names are ``<prefix>_profile.png`` and ``<prefix>_plan.png``.

    Returns
    -------
    list of Path
        The files written: profile figure, then plan view.
    """
    out_dir = Path(out_dir)
    geometry = RouteGeometry(route)
    full_scale = route.length_m >= FULL_SCALE_LENGTH_M
    chain_scale, chain_unit = (1e-3, "km") if full_scale else (1.0, "m")
    speed_scale, speed_unit = (3.6, "km/h") if full_scale else (1.0, "m/s")
    grad_scale, grad_unit = (1e3, "‰") if full_scale else (1.0, "rise/run")
    curv_scale, curv_unit = (1e3, "1/km") if full_scale else (1.0, "1/m")

    s_m = _samples(route)
    s_plot = s_m * chain_scale
    stops = np.asarray(route.stops_m or (0.0, route.length_m))
    paths: list[Path] = []

    fig, axes = plt.subplots(4, 1, figsize=(10, 9), sharex=True, layout="constrained")
    ax_alt, ax_grad, ax_speed, ax_curv = axes

    altitude = geometry.altitude_at(s_m)
    span_m = float(np.ptp(altitude))
    floor_m = float(altitude.min()) - (0.08 * span_m if span_m > 0.0 else 1.0)
    ax_alt.plot(s_plot, altitude, color="tab:brown", lw=1.2)
    ax_alt.fill_between(s_plot, altitude, floor_m, color="tab:brown", alpha=0.15)
    ax_alt.set_ylim(bottom=floor_m)
    ax_alt.set_ylabel("Altitude [m]")
    ax_alt.set_title(
        f"Route {route.name}: {route.length_m * chain_scale:.4g} {chain_unit}, {len(stops)} stops"
    )

    pos, grad = _exact_steps(route.gradients, route.length_m)
    ax_grad.step(pos * chain_scale, grad * grad_scale, where="post", color="0.4", lw=1.0, label="exact")
    ax_grad.plot(
        s_plot, geometry.gradient_at(s_m) * grad_scale, color="tab:green", lw=1.0, ls="--", label="smoothed"
    )
    ax_grad.set_ylabel(f"Gradient [{grad_unit}]")
    ax_grad.legend(**_LEGEND)

    pos, limit = _exact_steps(route.speed_limits_mps, route.length_m)
    ax_speed.step(pos * chain_scale, limit * speed_scale, where="post", color="tab:red", lw=1.4)
    top = float(limit.max()) * speed_scale
    ax_speed.set_ylim(0.0, 1.15 * top)
    ax_speed.set_ylabel(f"Speed limit [{speed_unit}]")

    exact_s, exact_k = [], []
    for start, length, k0, k1 in geometry.segments:
        exact_s += [start, start + length]
        exact_k += [k0, k1]
    ax_curv.plot(
        np.array(exact_s) * chain_scale, np.array(exact_k) * curv_scale, color="0.4", lw=1.0, label="exact"
    )
    ax_curv.plot(
        s_plot, geometry.curvature_at(s_m) * curv_scale, color="tab:blue", lw=1.0, ls="--", label="smoothed"
    )
    ax_curv.axhline(0.0, color="k", lw=0.5)
    ax_curv.set_ylabel(f"Curvature [{curv_unit}]\n(+ left, − right)")
    ax_curv.set_xlabel(f"Chainage [{chain_unit}]")
    ax_curv.legend(**_LEGEND)

    finish_m = route.finish_position_m
    show_finish = finish_m is not None and not np.isclose(stops, finish_m).any()
    for ax in axes:
        ax.grid(alpha=0.3)
        for stop in stops:
            ax.axvline(stop * chain_scale, color="k", ls=":", lw=0.8)
        if show_finish:
            ax.axvline(finish_m * chain_scale, color="tab:purple", ls="--", lw=0.8)
    ax_curv.set_xlim(0.0, route.length_m * chain_scale)
    paths.append(save_figure(fig, out_dir / f"{prefix}_profile.png"))

    x_m, y_m = geometry.xy_at(s_m)
    fig, ax = plt.subplots(figsize=(8, 7), layout="constrained")
    ax.plot(x_m * chain_scale, y_m * chain_scale, color="tab:blue", lw=1.5)
    sx, sy = geometry.xy_at(stops)
    ax.plot(sx * chain_scale, sy * chain_scale, "o", color="k", ms=5, label="stops")
    ax.plot(sx[:1] * chain_scale, sy[:1] * chain_scale, "o", color="tab:green", ms=9, label="start", zorder=3)
    for i, (px, py) in enumerate(zip(sx, sy, strict=True)):
        ax.annotate(
            f"stop{i}", (px * chain_scale, py * chain_scale), textcoords="offset points", xytext=(6, 6)
        )
    if show_finish:
        fx, fy = geometry.xy_at(np.array([finish_m]))
        ax.plot(
            fx * chain_scale,
            fy * chain_scale,
            "s",
            color="tab:purple",
            ms=6,
            label=f"finish ({route.finish_body})",
        )
    ax.set_aspect("equal", adjustable="datalim")
    ax.set(
        xlabel=f"x [{chain_unit}] (along the initial heading)",
        ylabel=f"y [{chain_unit}] (to the left)",
        title=f"Plan view of route {route.name}",
    )
    ax.grid(alpha=0.3)
    ax.legend(loc="best")
    paths.append(save_figure(fig, out_dir / f"{prefix}_plan.png"))
    logger.debug("wrote route figures %s", ", ".join(str(p) for p in paths))
    return paths
