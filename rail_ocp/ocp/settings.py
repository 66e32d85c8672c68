"""The settings of the optimal-control layer: the transcription's, Ipopt's, and the one
function that turns Ipopt's settings into its options.

A ``None`` in a setting is decided from the model's scale by :mod:`rail_ocp.ocp.defaults`.
"""

from __future__ import annotations

from dataclasses import field
from typing import Annotated, Any, Literal

from pydantic import Field

from rail_ocp.errors import RailOcpError
from rail_ocp.settings_validation import NonNegativeFloat, PositiveFloat, PositiveInt, settings_dataclass

__all__ = ["CollocationSettings", "InverseError", "IpoptSettings", "ipopt_options"]


class InverseError(RailOcpError):
    """Ipopt failed or did not converge."""


@settings_dataclass
class CollocationSettings:
    """Transcription of the inverse problem.

    Attributes
    ----------
    interval_s
        Length ``h`` of a collocation interval; ``None``: 0.05 s on routes shorter than
        1 km (the G-scale test route), 1 s on full-scale lines. With a reference by
        position, each window scales its intervals by one free factor (see ``window_s``).
    degree
        Number of Radau points per interval; ``None``: 3 on routes shorter than 1 km, 2 on
        full-scale lines (half the time per window with 40 wagons; on CH_StGallen_Wil the
        round trip still agrees with the NLP to 0.02-0.05 m/s with 1-40 wagons).
    voltage_profile
        ``"piecewise_constant"`` (one voltage per interval) or ``"continuous"``
        (piecewise linear between the interval ends).
    regularisation
        Weight of the voltage-change penalty ``sum((dV / (V_max - V_min))^2)`` against
        the normalised tracking error. Small: it only selects the smoothest of the
        voltage histories that track equally well, damping interval-to-interval chatter.
    brake_weight
        Weight of the mean brake force (as a fraction of its limit) in the objective: a
        small price on braking, so that traction and brakes never act together.
    window_s, overlap_s
        ``None``: one NLP over the whole journey; ``"auto"``: that on routes shorter than
        1 km, on full-scale lines 50 s windows overlapping by 15 s; 12 s windows
        overlapping by 3 s for a train of more than 50 states per time point (40 wagons
        at ``vehicle`` fidelity, in one process: the whole of CH_StGallen_Wil in 54-73 s
        instead of 138 s, tracking rms 1.8 % higher, largest coupler force 707 instead
        of 469 kN; see ``parallel``);
        20 s windows overlapping by 5 s for a multibody train (with 40 wagons, 264
        states per time point instead of 88: a 50 s window had not converged after 14
        minutes, 20 s windows took 5-37 iterations, median 6, on CH_StGallen_Wil).
        Otherwise overlapping windows of this length, solved one after the other, each
        from where the previous one's kept part ends (it keeps all but its last
        ``overlap_s``; ``None``: with ``"auto"`` windows theirs, with windows of a given
        length 15 s): the cost grows linearly with the route's length. With a reference
        by position (``speed_limits``) a window is a stretch of *route*, the distance the
        warm start covers in ``window_s``, and its duration is free: see
        :func:`solve_inverse`.
    horizon_margin_s, horizon_margin_fraction
        With a reference by time: extra time beyond the warm start's finish (seconds, plus
        a fraction of its journey; ``None``: 0 on routes shorter than 1 km, 5 % on
        full-scale lines), so the finish falls inside the horizon.
    parallel
        Share windows by position between two processes: a forked one solves from a point
        near the journey's middle, where the warm start tracks the reference, and its
        windows take over where the speeds agree with this process's to 1e-3 of their
        scale, the currents and link forces to 1 % (see ``_solve_split``; needs Linux,
        two cores, a single-threaded process to fork, and at least 20 windows).
        ``None``: for the trains that get 12 s windows (40 wagons on CH_StGallen_Wil:
        about 0.6x the time of one process, the same tracking rms to 0.05 %) and for
        multibody trains on full-scale lines (40 wagons: 552 s against 984 s). With 10
        wagons it gained 10 % in one run, and with one wagon lost in one and gained in
        another: their windows are cheap, and the second process costs about as much as
        it saves.
    """

    interval_s: PositiveFloat | None = None
    degree: Annotated[int, Field(ge=1, le=9)] | None = None
    voltage_profile: Literal["piecewise_constant", "continuous"] = "piecewise_constant"
    regularisation: NonNegativeFloat = 1e-4
    brake_weight: NonNegativeFloat = 1e-3
    window_s: PositiveFloat | Literal["auto"] | None = "auto"
    overlap_s: NonNegativeFloat | None = None
    horizon_margin_s: NonNegativeFloat = 0.5
    horizon_margin_fraction: NonNegativeFloat | None = None
    parallel: bool | None = None


LinearSolver = Literal[
    "mumps", "ma27", "ma57", "ma77", "ma86", "ma97", "pardiso", "pardisomkl", "spral", "wsmp"
]
"""Ipopt's linear solvers (CasADi's wheels ship mumps)."""


@settings_dataclass
class IpoptSettings:
    """Options passed to Ipopt.

    Attributes
    ----------
    linear_solver
        Ipopt's linear solver (``mumps`` ships with CasADi).
    tol
        Ipopt's convergence tolerance; ``None``: 1e-8 on routes shorter than 1 km, 1e-5 on
        full-scale lines (with a heavy train the last barrier stages cost many iterations
        and barely move the optimum: on CH_StGallen_Wil 1e-5 instead of 1e-6 took 369
        instead of 469-499 iterations with 40 wagons, 375 instead of 445 with 10 and 449
        instead of 563 with one; the tracking rms moved by +0.002 m/s (of 4.45), -0.0005
        m/s (of 1.48) and not at all).
    max_iter
        Iteration cap (per window); ``None``: 100 on routes shorter than 1 km, 500 on
        full-scale lines, where a heavy train's window takes 60-140 iterations.
    mumps_scaling
        MUMPS scaling; ``None`` keeps Ipopt's default (77). The default 77 makes MUMPS
        delay pivots and re-factor on this KKT matrix (measured: 13 s instead of 2.6 s on
        the test route), 8 (iterative row/column scaling) does not.
    mumps_pivot_order
        MUMPS fill-reducing ordering: 0 (AMD). On full-scale lines METIS (5) costs the same
        per iteration of a 50 s window and was less robust: with 40 wagons on
        CH_StGallen_Wil three windows took 140-190 iterations under METIS, none more than
        32 under AMD (1177 against 570 iterations in all); on a 1.2 km test the same window
        took 375 iterations under SCOTCH and 16 under AMD.
    mu_init, warm_start_init_point
        Ipopt's initial barrier parameter and whether it starts from the given point as a
        warm start; ``None``: 1e-9 with the warm start on routes shorter than 1 km (the
        feedback warm start is then close to the optimum, and no voltage bound is active
        at it, so the barrier's stages are not needed: on the test route four times over
        as one NLP 3 iterations instead of 5 at 1e-6, the test route itself 3 either
        way, the same optimum), and 1e-6 without the warm start on full-scale lines (where it is not: warm_start_init_point took 1.8x more
        iterations on CH_StGallen_Wil with one wagon). On CH_StGallen_Wil at tol 1e-6,
        mu_init 1e-5 instead of 1e-3 took 469 instead of 590 iterations with 40 wagons
        (103 instead of 193 on the first 6 km; 1e-4: 147, 1e-6: 110); at tol 1e-5, 1e-6
        instead of 1e-5 took 317 instead of 369 with 40 wagons (first 6 km: 76 against 93;
        1e-4: 111, 1e-7: 97), 343 instead of 375 with 10 and 394 instead of 449 with one,
        the tracking rms within 0.001 m/s.
    mu_strategy
        Ipopt's barrier update, ``"monotone"`` (Fiacco-McCormick) or ``"adaptive"``. With
        40 wagons, adaptive took 101 instead of 193 iterations on the first 6 km of
        CH_StGallen_Wil (8-9 per window instead of 13), but 34-70 per window instead of
        13-25 on the descents after km 15: monotone is the default.
    acceptable_tol
        Ipopt's "acceptable" tolerance: a window also ends when its error has stayed below
        this for 5 iterations. ``None``: Ipopt's own (1e-6), and 1e-4 for a multibody
        train on a full-scale line, whose windows can otherwise spend hundreds of
        iterations at a dual infeasibility of 3e-5 (measured on CH_StGallen_Wil with 40
        wagons; the round trip checks every result).
    options
        Any further Ipopt options, by name.
    """

    linear_solver: LinearSolver = "mumps"
    tol: PositiveFloat | None = None
    max_iter: PositiveInt | None = None
    mumps_scaling: Annotated[int, Field(ge=-2, le=77)] | None = 8
    mumps_pivot_order: Annotated[int, Field(ge=0, le=7)] = 0
    mu_init: PositiveFloat | None = None
    warm_start_init_point: bool | None = None
    mu_strategy: Literal["monotone", "adaptive"] = "monotone"
    acceptable_tol: PositiveFloat | None = None
    options: dict[str, Any] = field(default_factory=dict)


def ipopt_options(ipopt: IpoptSettings) -> dict[str, Any]:
    """The ``nlpsol`` options of resolved Ipopt settings (every ``None`` but
    ``mumps_scaling`` and ``acceptable_tol`` filled, see :mod:`rail_ocp.ocp.defaults`).

    The one place that names Ipopt's options: the transcription adds only its own
    derivative functions and the iteration callback.
    """
    opts: dict[str, Any] = {
        "ipopt.linear_solver": ipopt.linear_solver,
        "ipopt.tol": ipopt.tol,
        "ipopt.max_iter": ipopt.max_iter,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "print_time": False,
        "ipopt.mu_init": ipopt.mu_init,
        "ipopt.mu_strategy": ipopt.mu_strategy,
        "ipopt.warm_start_init_point": "yes" if ipopt.warm_start_init_point else "no",
        "ipopt.nlp_scaling_method": "none",
    }
    if ipopt.mumps_scaling is not None:
        opts["ipopt.mumps_scaling"] = ipopt.mumps_scaling
    if ipopt.acceptable_tol is not None:
        opts["ipopt.acceptable_tol"] = ipopt.acceptable_tol
        opts["ipopt.acceptable_iter"] = 5
    opts["ipopt.mumps_pivot_order"] = ipopt.mumps_pivot_order
    opts |= {f"ipopt.{k}": v for k, v in ipopt.options.items()}
    return opts
