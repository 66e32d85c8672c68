"""A binding coupler limit kept by the replay, not only at the NLP's points: constraint
back-off (tightening) from the replay's overshoot.

Pipeline position: transcription (a solved :class:`~rail_ocp.ocp.transcription.Transcription`)
-> **coupler back-off** -> eco's summary (:func:`rail_ocp.ocp.eco.solve_eco` calls
:func:`hold_coupler_limit` once, after its last solve).

A loaded wagon on its draft gear swings at about 1.5 Hz (the class 232's 90 t wagons on
8 MN/m); Radau IIA over intervals of seconds damps that swing to the quasi-static force, so
the NLP keeps the coupler limit at its collocation points while the replay (CVODES driven by
the optimal controls) overshoots it by the swing's amplitude, 2-6 %. The remedy here is the
standard one of robust optimal control: where the replay overshoots, tighten the NLP's
limit by the overshoot, per coupler and interval, and solve the same NLP again from its
optimum, until the replay stays within the limit or a round cap is hit. The tightening is a
change of the constraints' upper bounds (:meth:`Transcription.path_rows`): the NLP and its
grid stay as they are (a second solver of it starts Ipopt warm).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from rail_ocp.model.solution import Solution
from rail_ocp.model.train_model import TrainModel
from rail_ocp.ocp.limits import coupler_constraints
from rail_ocp.ocp.settings import InverseError, IpoptSettings
from rail_ocp.ocp.transcription import NlpResult, Transcription, transcribe

__all__ = ["REPLAY_TOLERANCE", "coupler_forces_N", "hold_coupler_limit"]

log = logging.getLogger(__name__)

REPLAY_TOLERANCE = 1e-3
"""The replay keeps the limit if its largest coupler force is within this share above it."""

BACKOFF_MARGIN = 2e-3
"""Each tightening lowers an interval's limit by its overshoot plus this share of the limit
(the swing does not shrink exactly with the quasi-static force it rides on)."""

BACKOFF_GAIN = 1.0
"""The share of the overshoot by which the NLP's limit comes down in each round."""


def coupler_forces_N(model: TrainModel, sol: Solution) -> np.ndarray:
    """Every coupler's force (tension positive) at every sample of ``sol``, couplers by rows
    in the order of ``model.coupler_names``."""
    n = len(sol.time_s)
    return np.array(model.coupler_forces.map(n)(sol.states[: model.nx], np.asarray(sol.p))).reshape(-1, n)


def _interval_peaks_N(tr: Transcription, forces_N: np.ndarray) -> np.ndarray:
    """The largest force in magnitude of each coupler (rows) in each interval of ``tr``
    (columns): the replay's samples after its initial state fall into the intervals in
    equal numbers (the replay integrates cell by cell, ``d`` cells an interval)."""
    samples = forces_N.shape[1] - 1
    if samples % tr.n_int:
        raise ValueError(f"{samples} replay samples do not fall evenly into {tr.n_int} intervals")
    return np.abs(forces_N[:, 1:]).reshape(forces_N.shape[0], tr.n_int, -1).max(axis=2)


def hold_coupler_limit(
    model: TrainModel,
    tr: Transcription,
    res: NlpResult,
    limit_N: float,
    replayed: tuple[Solution, Any],
    replay: Callable[[NlpResult], tuple[Solution, Any]],
    max_rounds: int,
    warm_ipopt: IpoptSettings | None = None,
) -> tuple[NlpResult, tuple[Solution, Any], dict[str, Any]]:
    """Tighten the NLP's coupler limit where the replay overshoots ``limit_N``, and solve
    again, until the replay keeps it (within :data:`REPLAY_TOLERANCE`) or after
    ``max_rounds`` solves.

    Each round: per coupler and interval, the replay's largest force ``F``; where
    ``F > limit_N``, that interval's NLP limit (at every one of its collocation points, both
    tension and compression) comes down by ``F - limit_N`` plus :data:`BACKOFF_MARGIN` of the
    limit; the same NLP is solved again from the optimum's variables and multipliers, and
    replayed. With ``warm_ipopt`` the tightened solves use a second solver of the same NLP
    built with those settings (a warm start, :data:`rail_ocp.ocp.eco.WARM_IPOPT`: 27 + 7
    iterations instead of 30 + 23 on 4 km with 10 wagons), else ``tr``'s own. A replay
    within the limit costs nothing: no solve, no build.

    Parameters
    ----------
    model
        The train on its route.
    tr, res
        The solved transcription (its coupler limits tagged by
        :func:`rail_ocp.ocp.limits.coupler_limit`) and its optimum.
    limit_N
        The coupler limit the user asked for.
    replayed
        The replay of ``res``: ``(trajectory, anything)``, as ``replay`` returns it.
    replay
        The replay of an optimum of ``tr``: its trajectory, sampled cell by cell as
        :func:`rail_ocp.ocp.eco.solve_eco`'s round trip is, and what else the caller needs.
    max_rounds
        At most this many solves with a tightened limit.
    warm_ipopt
        Ipopt's settings for the tightened solves (``None``: ``tr``'s solver).

    Returns
    -------
    tuple
        The last optimum, its replay and a record for the summary: ``held`` (the replay
        keeps the limit), ``rounds`` (tightened solves), ``nlp_limit_N`` (the lowest limit
        the NLP was given), ``replay_peak_N`` (the last replay's largest coupler force),
        ``build_time_s`` (of the warm solver, 0 without one),
        one entry per replay in ``replays`` (its peak, the NLP's lowest limit, how many
        coupler-intervals overshot, the Ipopt iterations and solve time that gave it; ``None``
        for the first, the caller's solve) and, where the replay does not keep the limit, a
        one-line ``warning`` (also logged).
    """
    rows = [tr.path_rows(k) for k in coupler_constraints(tr.problem)]
    if len(rows) != len(model.coupler_names):
        raise ValueError(f"{len(rows)} coupler limits in the NLP for {len(model.coupler_names)} couplers")
    nlp_limit = np.ones((len(rows), tr.n_int))  # each coupler's NLP limit per interval, in limit_N
    bounds = tr.bounds()
    solver: Transcription | None = None if warm_ipopt is not None else tr
    build_s = 0.0
    records: list[dict[str, Any]] = []
    solve_s = None  # the solve that gave res: not ours in the first round
    while True:
        peaks = _interval_peaks_N(tr, coupler_forces_N(model, replayed[0])) / limit_N
        over = peaks > 1.0
        record = {
            "replay_peak_N": float(peaks.max() * limit_N),
            "nlp_limit_N": float(nlp_limit.min() * limit_N),
            "overshooting_intervals": int(over.sum()),
            "ipopt_iterations": res.iterations,
            "solve_time_s": solve_s,
        }
        records.append(record)
        held = bool(peaks.max() <= 1.0 + REPLAY_TOLERANCE)
        if held or len(records) > max_rounds:
            break
        tightened = np.where(over, nlp_limit - BACKOFF_GAIN * (peaks - 1.0) - BACKOFF_MARGIN, nlp_limit)
        if tightened.min() <= 0.0:
            log.warning("warning: the coupler back-off would lower the NLP's limit to zero: stopped")
            break
        log.info(
            "coupler back-off %d: the replay peaks at %.0f N over the limit %.0f N in %d coupler-interval(s); "
            "the NLP's limit down to %.0f N there",
            len(records),
            record["replay_peak_N"],
            limit_N,
            record["overshooting_intervals"],
            tightened.min() * limit_N,
        )
        for c, sides in enumerate(rows):
            # tension and compression: F / limit - 1 <= nlp_limit - 1, -1 - F / limit <= nlp_limit - 1
            for side in sides:
                if side is not None:
                    bounds.ubg[side] = tightened[c, :, None] - 1.0
        if solver is None:  # the first tightened solve: build the warm solver
            assert warm_ipopt is not None
            solver = transcribe(
                tr.problem,
                tr.n_int,
                tr.h,
                tr.d,
                warm_ipopt,
                tr.voltage_profile,
                tr.p,
                interval_lengths=tr.h_k,
            )
            build_s = solver.build_time_s
        t0 = time.perf_counter()
        try:
            res = solver.solve(
                res.w, bounds, where=" with the coupler limit tightened", lam_w0=res.lam_w, lam_g0=res.lam_g
            )
        except InverseError as exc:  # the last optimum and its replay stand
            log.warning("warning: %s: the back-off stopped", exc)
            break
        solve_s = time.perf_counter() - t0
        nlp_limit = tightened
        replayed = replay(res)
    rounds = len(records) - 1
    summary = {
        "held": held,
        "rounds": rounds,
        "nlp_limit_N": float(nlp_limit.min() * limit_N),
        "replay_peak_N": records[-1]["replay_peak_N"],
        "build_time_s": build_s,
        "replays": records,
    }
    if not held:
        peak_N = records[-1]["replay_peak_N"]
        summary["warning"] = (
            f"the replay exceeds the coupler limit {limit_N:.0f} N by {peak_N / limit_N - 1.0:.2%} "
            f"(peak {peak_N:.0f} N) after {rounds} tightened solve(s)"
        )
        log.warning("warning: %s", summary["warning"])
    return res, replayed, summary
