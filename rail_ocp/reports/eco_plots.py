"""Figures of an energy-optimal run (``railocp eco --plot``) and of its Pareto front.

The figures are drawn from the ``eco.csv`` table (:func:`rail_ocp.ocp.eco.trajectory_table`:
``time_s``, ``position_m``, ``speed_mps``, ``speed_limit_mps``, ``electric_force_N``,
``friction_brake_force_N``, ``power_W``, ``energy_kWh`` and, for trains with couplers,
``coupler_*_N``), so that they show what the file holds. Every sample is given a driving
regime by :func:`classify_regimes`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from rail_ocp.reports.plots import save_figure
from rail_ocp.settings_validation import PositiveFloat, UnitInterval, settings_dataclass

__all__ = [
    "REGIMES",
    "RegimeThresholds",
    "classify_regimes",
    "coupler_columns",
    "plot_eco",
    "plot_pareto",
]

REGIMES = ("traction", "cruise", "coast", "braking")
"""The driving regimes, in the order of the optimal control's phases (Howlett's)."""

REGIME_COLOURS = {"traction": "tab:green", "cruise": "tab:blue", "coast": "tab:orange", "braking": "tab:red"}


@settings_dataclass
class RegimeThresholds:
    """What tells the regimes apart, sample by sample.

    Attributes
    ----------
    force_fraction
        A force counts as applied when it exceeds this fraction of the largest force of the
        run (the largest of ``|electric_force_N|`` and ``friction_brake_force_N``): 2 %
        keeps the NLP's residual forces in a coasting phase (0.75 % of the top traction force
        for the VIRM6 on average) out of traction; a cruise at less than 2 % of the top force
        (the Beijing metro below about 30 km/h) shows as coasting.
    acceleration_mps2
        Speed is held (cruise) while ``|dv/dt|`` is at most this: 0.005 m/s² is half the
        coasting deceleration on level track of the slowest-coasting train shipped (the
        class 232 with 20 loaded wagons at rest, r0 / m = 0.011 m/s²), and a fortieth of the
        VIRM6's acceleration at full power at 70 km/h.
    cruise_speed_min_mps
        Below this speed nothing is a cruise: a train held at rest by its brake is braking.
    window_s
        A force counts as applied only where its mean over a centred window of this
        duration exceeds the threshold too (:func:`classify_regimes`): in the round
        trip of a coasting VIRM6 on a grid of 2 s the force alternates between +3.8 kN and
        -0.8 kN from one second to the next, and a window of 4 s brings the mean under 2.3 kN
        (1.1 % of the top force).
    """

    force_fraction: UnitInterval = 0.02
    acceleration_mps2: PositiveFloat = 0.005
    cruise_speed_min_mps: PositiveFloat = 1.0
    window_s: PositiveFloat = 4.0


def _window_mean(t: np.ndarray, y: np.ndarray, window_s: float) -> np.ndarray:
    """``y`` averaged over a window of ``window_s`` centred on each sample (fewer samples at the ends)."""
    series = pd.Series(y, index=pd.to_timedelta(t, unit="s"))
    return series.rolling(pd.Timedelta(seconds=window_s), center=True, min_periods=1).mean().to_numpy()


def classify_regimes(frame: pd.DataFrame, thresholds: RegimeThresholds | None = None) -> np.ndarray:
    """The driving regime of every sample of an ``eco.csv`` table.

    With ``F`` the electric force (traction positive, regenerative braking negative), ``B``
    the friction brake's force, ``a = dv/dt`` (central differences in time) and ``F_tol``
    the force threshold of :class:`RegimeThresholds`, a condition on a force such as
    ``F > F_tol`` holds where it holds both for the sample and for the force's mean over
    the window centred on it: the mean keeps a ringing residual force out of traction, the
    sample keeps the window from smearing a step of the force into its neighbours.

    * **cruise**: a force applied (``F > F_tol``, ``F < -F_tol`` or ``B > F_tol``) and
      ``|a|`` at most the acceleration threshold, above the cruise's minimum speed (speed
      held by traction, or by braking on a descent);
    * **braking**: otherwise ``F < -F_tol`` or ``B > F_tol``;
    * **traction**: otherwise ``F > F_tol``;
    * **coast**: no force above ``F_tol``.

    Parameters
    ----------
    frame
        Columns ``time_s``, ``speed_mps``, ``electric_force_N``, ``friction_brake_force_N``.
    thresholds
        The thresholds (default: :class:`RegimeThresholds`'s).

    Returns
    -------
    numpy.ndarray
        One of :data:`REGIMES` per row.
    """
    th = thresholds or RegimeThresholds()
    t = frame["time_s"].to_numpy(dtype=float)
    v = frame["speed_mps"].to_numpy(dtype=float)
    electric = frame["electric_force_N"].to_numpy(dtype=float)
    friction = frame["friction_brake_force_N"].to_numpy(dtype=float)
    electric_mean = _window_mean(t, electric, th.window_s)
    friction_mean = _window_mean(t, friction, th.window_s)
    scale = max(float(np.max(np.abs(electric), initial=0.0)), float(np.max(friction, initial=0.0)))
    force_tol = th.force_fraction * scale
    accel = np.gradient(v, t) if len(t) > 1 else np.zeros_like(v)
    traction = (electric > force_tol) & (electric_mean > force_tol)
    braking = ((electric < -force_tol) & (electric_mean < -force_tol)) | (
        (friction > force_tol) & (friction_mean > force_tol)
    )
    held = (np.abs(accel) <= th.acceleration_mps2) & (v >= th.cruise_speed_min_mps)
    return np.select(
        [(traction | braking) & held, braking, traction], ["cruise", "braking", "traction"], default="coast"
    )


def coupler_columns(frame: pd.DataFrame) -> list[str]:
    """The coupler-force columns of a table (``coupler_*_N``), front to back as written."""
    return [c for c in frame.columns if c.startswith("coupler_") and c.endswith("_N")]


def _regime_spans(ax: plt.Axes, x_km: np.ndarray, regimes: np.ndarray) -> None:
    """Shade each run of one regime over its span of ``x_km``, one legend entry per regime."""
    change = np.flatnonzero(regimes[1:] != regimes[:-1]) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [len(regimes) - 1]])
    labelled: set[str] = set()
    for a, b in zip(starts, ends, strict=True):
        name = str(regimes[a])
        ax.axvspan(
            x_km[a], x_km[b], color=REGIME_COLOURS[name], alpha=0.18, lw=0,
            label=None if name in labelled else name,
        )  # fmt: skip
        labelled.add(name)


def plot_eco(
    frame: pd.DataFrame,
    out_dir: Path,
    prefix: str = "eco",
    title: str = "",
    thresholds: RegimeThresholds | None = None,
) -> list[Path]:
    """The figures of an eco run, against the position of the train's front.

    ``<prefix>_speed.png``: speed, the speed limit and the driving regime of each stretch
    (:func:`classify_regimes`) shaded behind; ``<prefix>_forces.png``: the electric force
    and the friction brake; ``<prefix>_energy.png``: the cumulative net energy drawn from
    the supply; ``<prefix>_couplers.png``: the coupler forces, where the table has any.

    Returns
    -------
    list[pathlib.Path]
        The files written.
    """
    x_km = frame["position_m"].to_numpy(dtype=float) / 1e3
    regimes = classify_regimes(frame, thresholds)
    suffix = f" ({title})" if title else ""
    paths = []

    fig, ax = plt.subplots(figsize=(9, 4))
    _regime_spans(ax, x_km, regimes)
    ax.plot(x_km, frame["speed_limit_mps"] * 3.6, color="tab:red", ls="--", lw=1, label="speed limit")
    ax.plot(x_km, frame["speed_mps"] * 3.6, color="k", lw=1.2, label="speed")
    ax.set_ylim(0.0, 1.08 * 3.6 * float(max(frame["speed_limit_mps"].max(), frame["speed_mps"].max())))
    ax.set(
        xlabel="Position of the front [km]", ylabel="Speed [km/h]", title=f"Speed and driving regime{suffix}"
    )
    ax.grid(alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    order = sorted(range(len(labels)), key=lambda i: REGIMES.index(labels[i]) if labels[i] in REGIMES else 9)
    ax.legend([handles[i] for i in order], [labels[i] for i in order], loc="lower center", ncol=6, fontsize=8)
    paths.append(save_figure(fig, out_dir / f"{prefix}_speed.png"))

    fig, ax = plt.subplots(figsize=(9, 4))
    ax.plot(x_km, frame["electric_force_N"] / 1e3, label="electric (traction +, regenerative -)")
    ax.plot(x_km, -frame["friction_brake_force_N"] / 1e3, label="friction brake")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set(xlabel="Position of the front [km]", ylabel="Force [kN]", title=f"Forces{suffix}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    paths.append(save_figure(fig, out_dir / f"{prefix}_forces.png"))

    fig, ax = plt.subplots(figsize=(9, 4))
    ax.plot(x_km, frame["energy_kWh"])
    ax.set(
        xlabel="Position of the front [km]",
        ylabel="Net energy drawn [kWh]",
        title=f"Cumulative energy{suffix}",
    )
    ax.grid(alpha=0.3)
    paths.append(save_figure(fig, out_dir / f"{prefix}_energy.png"))

    couplers = coupler_columns(frame)
    if couplers:
        fig, ax = plt.subplots(figsize=(9, 4))
        for col in couplers:
            ax.plot(x_km, frame[col] / 1e3, lw=0.8, label=col.removeprefix("coupler_").removesuffix("_N"))
        ax.set(xlabel="Position of the front [km]", ylabel="Coupler force [kN] (tension +)",
               title=f"Coupler forces{suffix}")  # fmt: skip
        ax.grid(alpha=0.3)
        if len(couplers) <= 12:
            ax.legend(fontsize=7, ncol=2)
        paths.append(save_figure(fig, out_dir / f"{prefix}_couplers.png"))
    return paths


def plot_pareto(table: pd.DataFrame, path: Path, title: str = "") -> Path:
    """Energy against trip time of a Pareto front (``pareto.csv``), each point labelled with
    its time reserve, the minimum running time as a vertical line; failed reserves are
    left out and named in the legend."""
    ok = table[table["status"] == "ok"]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.plot(ok["trip_time_s"], ok["energy_kWh"], "o-", label="energy-optimal runs")
    for _, row in ok.iterrows():
        ax.annotate(f"{row['reserve_percent']:g} %", (row["trip_time_s"], row["energy_kWh"]),
                    textcoords="offset points", xytext=(5, 5), fontsize=8)  # fmt: skip
    minimum: Any = table["minimum_time_s"].dropna()
    if len(minimum):
        ax.axvline(float(minimum.iloc[0]), color="k", ls=":", lw=1, label="minimum running time")
    failed = table[table["status"] != "ok"]
    if len(failed):
        ax.plot([], [], " ", label="failed: " + ", ".join(f"{r:g} %" for r in failed["reserve_percent"]))
    suffix = f" ({title})" if title else ""
    ax.set(xlabel="Trip time [s]", ylabel="Net energy drawn [kWh]", title=f"Energy against trip time{suffix}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, path)
