"""Energy-optimal driving of a long train on a long line, window by window.

Issue #17. The arrival time couples the whole journey: windows that each optimised alone
would each spend as little time as they could afford and not keep the timetable. Here the
train as one mass sets the timetable inside the journey first:

1. the eco problem of the same consist at point fidelity (one body, the same motors,
   mass and resistance) over the whole line, one NLP of a few states per point;
2. the line cut at chainages about ``window_m`` apart; at each cut, the point solution's
   time and speed at the front of the train;
3. window after window, the eco problem of the train of many bodies from the state the
   previous window ended in to the next cut, reached by the point solution's time at the
   point solution's speed (the finish at rest by the trip time), warm-started from the
   point solution's piece expanded to every body (:func:`rail_ocp.ocp.warm_start.quasi_static`).

Each window is an NLP of fixed size, so the work grows linearly with the line's length.
The windows' energies add up: each window starts at the speed the previous one ended at.
Where the fidelities need the same energy (no coupler limit binds, the point solution's
split of the time is then the many-body train's too) the windows give the single NLP's
answer; ``tests/test_eco_multibody.py`` checks it to 0.2 %.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from rail_ocp.errors import SettingsError
from rail_ocp.model.solution import Solution
from rail_ocp.model.train_model import TrainModel
from rail_ocp.ocp import eco
from rail_ocp.ocp.limits import train_limits
from rail_ocp.ocp.warm_start import quasi_static
from rail_ocp.scenario.consist import reduce_fidelity
from rail_ocp.simulate.integrate import finish_point

__all__ = ["WindowedEco", "point_model", "solve_eco_windows", "window_cuts"]

log = logging.getLogger(__name__)


@dataclass
class WindowedEco:
    """The windows' optimum.

    Attributes
    ----------
    nlp
        The trajectory of the train of many bodies, the windows one after the other.
    point
        The point-mass optimum that set the windows' boundary times and speeds.
    summary
        ``energy_kWh`` (the windows' sum), ``trip_time_s``, ``windows`` (per window: its
        chainages, time, energy, Ipopt's status and iterations, build and solve time),
        ``point_energy_kWh``, ``build_time_s``, ``solve_time_s``, ``wall_time_s``.
    """

    nlp: Solution
    point: eco.EcoResult
    summary: dict[str, Any]


def _front_m(model: TrainModel, states: np.ndarray) -> np.ndarray:
    """The front body's chainage at states (nx by samples, or one state)."""
    train = model.train
    offsets = np.array([b.offset_m for b in train.bodies])
    front, ref = train.front_index, model.ref
    x = np.asarray(states, dtype=float)
    out = x[0] + offsets[ref] - offsets[front]
    if front != ref:
        out = out + x[1 + front - (front > ref)]
    return out


def _front_start_m(model: TrainModel) -> float:
    return float(_front_m(model, model.initial_state()))


def point_model(model: TrainModel) -> TrainModel:
    """The same consist at point fidelity on the same route, its one body starting where
    ``model``'s front body starts (a point train starts with its body at the route's rear
    start position), so that both drive the same distance to a finish reached by the
    front."""
    train = reduce_fidelity(model.train, "point")
    route = replace(model.route, start_rear_position_m=_front_start_m(model))
    return TrainModel(train, route, model.options)


def window_cuts(start_m: float, finish_m: float, window_m: float) -> np.ndarray:
    """Chainages from ``start_m`` to ``finish_m`` (both included) cut into equal windows
    of at most ``window_m``."""
    if not window_m > 0:
        raise SettingsError(f"a window's length must be positive, got {window_m}")
    n = max(int(np.ceil((finish_m - start_m) / window_m - 1e-9)), 1)
    return np.linspace(start_m, finish_m, n + 1)


def _along(sol: Solution, front_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Time and speed of a point-mass trajectory at chainages of its body."""
    s = np.asarray(sol.states[0])
    keep = np.concatenate([[True], np.diff(s) > 0])
    return np.interp(front_m, s[keep], sol.time_s[keep]), np.interp(front_m, s[keep], sol.speed_mps[keep])


def _expanded(model: TrainModel, point: Solution, t0_s: float, t1_s: float) -> Solution:
    """The point solution between ``t0_s`` and ``t1_s``, as a rigid run of ``model``'s
    train (the front body where the point was; every body at its speed, every motor at
    its current), with the quasi-static deflections, on a clock from 0."""
    inside = (point.time_s > t0_s) & (point.time_s < t1_s)
    t = np.concatenate([[t0_s], point.time_s[inside], [t1_s]])
    rows = np.vstack([np.interp(t, point.time_s, row) for row in point.states])
    volts = np.interp(t, point.time_s, point.voltage_V)
    brake = None if point.brake_N is None else np.interp(t, point.time_s, point.brake_N)
    offsets = np.array([b.offset_m for b in model.train.bodies])
    sl, psl = model.slices(), point.model.slices()
    x = np.zeros((model.nx, len(t)))
    x[0] = rows[0] - (offsets[model.ref] - offsets[model.train.front_index])
    x[sl["v"]] = rows[psl["v"]][0]
    x[sl["i"]] = rows[psl["i"]]
    rigid = Solution(model, "eco", t - t0_s, x, volts, model.p0, None, None, {}, brake)
    return quasi_static(model, rigid)


def _window_problem(
    model: TrainModel,
    settings: eco.EcoSettings,
    start: np.ndarray,
    end_m: float,
    duration_s: float,
    end_speed_mps: tuple[float, float],
    scale_J: float,
    limits: bool,
    max_coupler_force_N: float | None,
) -> Any:
    """The eco problem of one window: least net energy from ``start`` until the front
    reaches ``end_m``, within ``duration_s``, at a speed within ``end_speed_mps``; with
    ``limits``, the train's adhesion and coupler-force limits
    (:func:`rail_ocp.ocp.limits.train_limits`)."""
    ocp = eco.eco_problem(model, duration_s, settings, scale_J)
    if limits:
        train_limits(ocp, max_coupler_force_N)
    ocp.events.clear()
    ocp.start_at(start)
    body, _ = finish_point(model)
    ocp.at_position(end_m, time_s=(-np.inf, duration_s), speed_mps=end_speed_mps, body=body)
    return ocp


def solve_eco_windows(
    model: TrainModel,
    settings: eco.EcoSettings,
    trip_time_s: float,
    window_m: float = 2000.0,
    lookahead: int = 1,
    limits: bool = False,
    max_coupler_force_N: float | None = None,
) -> WindowedEco:
    """The energy-optimal run of a train of many bodies, window by window.

    Each window's NLP looks ``lookahead`` windows further ahead than it keeps: it runs
    to the cut ``lookahead`` windows on and meets the point solution's time and speed
    there, and the run keeps it up to the first grid node past its own end; the next
    window starts from that node. The point solution's boundary speeds are then only a
    far boundary condition of each NLP.

    Parameters
    ----------
    model
        The train on its route, without yaw states; the finish is reached by the front.
    settings
        The grid and the solver, for the point-mass problem and every window.
    trip_time_s
        Arrive no later than this (s).
    window_m
        Nominal length of a window along the track (m).
    lookahead
        Windows each NLP looks ahead (0: each window ends at the point solution's speed).
    limits, max_coupler_force_N
        Apply the train's adhesion and coupler-force limits in every window (the coupler
        limit ``max_coupler_force_N``, else the train file's); the point solution has no
        couplers, so a binding coupler limit makes the windows meet its times with more
        energy, or not at all.
    """
    body, finish_m = finish_point(model)
    if body != model.train.front_index:
        raise SettingsError("the windows need a route whose finish is reached by the front of the train")
    if lookahead < 0:
        raise SettingsError(f"lookahead must be a number of windows >= 0, got {lookahead}")
    t_start = time.perf_counter()
    point = eco.solve_eco(point_model(model), settings, trip_time_s=trip_time_s)
    cuts = window_cuts(_front_start_m(model), finish_m, window_m)
    times_s, speeds_mps = _along(point.nlp, cuts)
    times_s[-1] = min(times_s[-1], trip_time_s)
    scale_J = max(0.5 * model.train.mass_kg * float(point.nlp.speed_mps.max()) ** 2, 1.0)
    flows = eco._flows(model, settings)
    state, now_s = model.initial_state(), 0.0
    pieces: list[Solution] = []
    windows: list[dict[str, Any]] = []
    build_s = solve_s = 0.0
    energy_kWh = 0.0
    n_win = len(cuts) - 1
    tail: Solution | None = None
    for k in range(n_win):
        reach = min(k + 1 + lookahead, n_win)
        duration_s = float(times_s[reach] - now_s)
        end_speed = (0.0, eco.STOP_SPEED_MPS) if reach == n_win else (float(speeds_mps[reach]),) * 2
        ocp = _window_problem(
            model,
            settings,
            state,
            float(cuts[reach]),
            duration_s,
            end_speed,
            scale_J,
            limits,
            max_coupler_force_N,
        )
        if tail is None:
            warm = _expanded(model, point.nlp, now_s, float(times_s[reach]))
        else:  # the previous window's run beyond its cut, then the point solution's
            prev_reach = min(k + lookahead, n_win)
            ahead = []
            if reach > prev_reach:
                ahead = [_expanded(model, point.nlp, float(times_s[prev_reach]), float(times_s[reach]))]
            warm = _joined(
                model, [tail] + [_cut(a, len(a.time_s) - 1, float(tail.time_s[-1])) for a in ahead]
            )
        tr, res = eco._solve(ocp, warm, duration_s, settings)
        sol = eco._nlp_solution(model, tr, res)
        weights_s = eco._quadrature_weights_s(tr, res, tr.problem)
        # keep the window up to the first grid node where the front has passed its end
        nodes = _front_m(model, res.states[: model.nx, :: tr.d])
        node = tr.n_int if k == n_win - 1 else int(np.argmax(nodes >= cuts[k + 1] - 1e-9))
        col = node * tr.d
        brake = np.zeros_like(sol.time_s) if sol.brake_N is None else sol.brake_N
        f = np.array(flows.map(len(sol.time_s))(sol.states[: model.nx], sol.voltage_V, brake))
        e_kWh = float(weights_s[: col + 1] @ (f[0] - f[1])[: col + 1]) / eco.J_PER_KWH
        energy_kWh += e_kWh
        build_s, solve_s = build_s + tr.build_time_s, solve_s + tr.solve_time_s
        windows.append(
            {
                "from_m": float(cuts[k]),
                "to_m": float(nodes[node]),
                "horizon_to_m": float(cuts[reach]),
                "time_s": float(res.time_s[node]),
                "energy_kWh": e_kWh,
                "ipopt_status": res.status,
                "ipopt_iterations": res.iterations,
                "intervals": tr.n_int,
                "build_time_s": tr.build_time_s,
                "solve_time_s": tr.solve_time_s,
            }
        )
        log.info("window %d/%d: %.3f kWh, %s", k + 1, n_win, e_kWh, res.status)
        pieces.append(_cut(sol, col, now_s))
        tail = _cut(_from(sol, col), len(sol.time_s) - 1 - col, 0.0)
        state = res.states[: model.nx, col]
        now_s += float(res.time_s[node])
    nlp = _joined(model, pieces)
    summary = {
        "route": model.route.name,
        "train": model.train.name,
        "energy_kWh": energy_kWh,
        "trip_time_s": now_s,
        "trip_time_limit_s": float(trip_time_s),
        "point_energy_kWh": point.summary["energy_kWh"],
        "point_ipopt_iterations": point.summary["ipopt_iterations"],
        "point_wall_time_s": point.summary["wall_time_s"],
        "window_m": float(window_m),
        "lookahead": lookahead,
        "windows": windows,
        "ipopt_status": "Solve_Succeeded"
        if all(w["ipopt_status"] == "Solve_Succeeded" for w in windows)
        else "; ".join(sorted({w["ipopt_status"] for w in windows})),
        "ipopt_iterations": int(sum(w["ipopt_iterations"] for w in windows)),
        "build_time_s": build_s,
        "solve_time_s": solve_s,
        "wall_time_s": time.perf_counter() - t_start,
    }
    return WindowedEco(nlp, point, summary)


def _from(sol: Solution, col: int) -> Solution:
    """``sol`` from column ``col`` on, on a clock from 0 there."""
    return Solution(
        sol.model,
        sol.method,
        sol.time_s[col:] - sol.time_s[col],
        sol.states[:, col:],
        sol.voltage_V[col:],
        sol.p,
        None,
        None,
        {},
        None if sol.brake_N is None else sol.brake_N[col:],
    )


def _cut(sol: Solution, col: int, offset_s: float) -> Solution:
    """``sol``'s columns up to ``col``, on a clock shifted by ``offset_s``."""
    return Solution(
        sol.model,
        sol.method,
        sol.time_s[: col + 1] + offset_s,
        sol.states[:, : col + 1],
        sol.voltage_V[: col + 1],
        sol.p,
        None,
        None,
        {},
        None if sol.brake_N is None else sol.brake_N[: col + 1],
    )


def _joined(model: TrainModel, pieces: list[Solution]) -> Solution:
    """The windows' trajectories one after the other (each window's first sample, the
    previous one's last, dropped)."""
    cat = [pieces[0]] + [
        Solution(
            model,
            p.method,
            p.time_s[1:],
            p.states[:, 1:],
            p.voltage_V[1:],
            p.p,
            None,
            None,
            {},
            None if p.brake_N is None else p.brake_N[1:],
        )
        for p in pieces[1:]
    ]
    brake = None if cat[0].brake_N is None else np.concatenate([p.brake_N for p in cat])
    return Solution(
        model,
        "eco",
        np.concatenate([p.time_s for p in cat]),
        np.hstack([p.states for p in cat]),
        np.concatenate([p.voltage_V for p in cat]),
        model.p0,
        None,
        None,
        {},
        brake,
    )
