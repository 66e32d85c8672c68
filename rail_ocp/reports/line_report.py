"""A full-scale train on a real line: feedback inverse simulation and a generated report.

Pipeline position: consist + TTOBench route -> model -> **feedback IS** -> report.

:func:`write_line_report` drives a train over a real line with the feedback IS of Eq. (17)
following the ``"auto"`` reference (90 % of the speed limit, with acceleration and braking
curves, :mod:`rail_ocp.reference.speed_limits`), and writes, after everything has been
computed and each file atomically:

* ``report.md`` (the template ``templates/line_report.md``, filled in from
  :func:`line_metrics`): the scenario, a summary table (journey time, energy, energy per
  tonne-km, coupler forces, shares of time at the traction limits, braking energy, the speed
  against the limit), where and why the train cannot follow the reference, an energy
  balance, the choice of gain, the figures;
* figures against chainage (km of the front of the train), each with the altitude
  profile above it for context: ``speed.png``, ``voltage.png``, ``tractive_force.png``,
  ``brake_force.png``, ``coupler_forces.png``, ``energy.png`` and ``overview.png`` (all
  panels stacked);
* ``feedback.csv`` (:func:`rail_ocp.reports.export.solution_frame`, every output time) and
  ``summary.json`` (every number of the report).

Run it with ``railocp line-report [--out DIR] [--gain K]``.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from rail_ocp.io.files import write_atomic, write_csv, write_json
from rail_ocp.model.solution import Solution
from rail_ocp.model.steady import inverse_steady, traction_coefficients
from rail_ocp.model.train_model import ModelOptions, TrainModel
from rail_ocp.reference.profiles import Reference, ReferenceSettings
from rail_ocp.reference.speed_limits import window_min_limit
from rail_ocp.reports.export import solution_frame, summary
from rail_ocp.reports.templates import render_template
from rail_ocp.scenario import Route, Train, load_route
from rail_ocp.scenario.consist import load_consist
from rail_ocp.simulate.integrate import (
    FeedbackSettings,
    IntegratorSettings,
    simulate_feedback,
    voltage_limits,
)

__all__ = ["DEFAULT_GAIN_V_PER_MPS", "LineRun", "line_metrics", "run_line", "write_line_report"]

log = logging.getLogger(__name__)

DEFAULT_GAIN_V_PER_MPS = 1000.0
"""Gain of the report's main run; why, see the report's "Choice of gain" and :func:`_gain_note`."""

GAIN_STUDY = (100.0, 300.0, 1000.0, 3000.0)
"""Gains compared in the report (each run takes a few seconds on a real line)."""

KMH = 3.6  # km/h per m/s
_LIMIT_TOL_V = 1e-3  # the controller clips exactly; this only absorbs rounding
_STABILITY_SPEED_MPS = 20.0  # level-track operating point of the linear check (below the power limit)


@dataclass
class LineRun:
    """One feedback IS run on a line, and how long it took."""

    model: TrainModel
    solution: Solution
    reference: Reference
    build_time_s: float
    simulation_time_s: float


def run_line(
    route: str | Route = "ttobench:CH_StGallen_Wil",
    train: str | Train = "class232_freight",
    wagons: int | None = 40,
    load: str | None = "loaded",
    fidelity: str = "vehicle",
    gain_V_per_mps: float = DEFAULT_GAIN_V_PER_MPS,
    model: TrainModel | None = None,
    dt_s: float | None = None,
) -> LineRun:
    """Feedback IS with the ``"auto"`` reference on a line (no yaw states, as the CLI at
    ``vehicle``/``point`` fidelity). Pass ``model`` to reuse a built model; ``dt_s`` is
    the output interval (``None``: 1 s on full-scale lines)."""
    tic = time.perf_counter()
    if model is None:
        tr = (
            train
            if isinstance(train, Train)
            else load_consist(train, wagons=wagons, load=load, fidelity=fidelity)
        )
        rt = route if isinstance(route, Route) else load_route(route)
        model = TrainModel(tr, rt, ModelOptions(yaw=fidelity == "multibody"))
    built = time.perf_counter()
    settings = FeedbackSettings(gain_V_per_mps=gain_V_per_mps, reference=ReferenceSettings(profile="auto"))
    sol = simulate_feedback(model, settings, settings=IntegratorSettings(dt_s=dt_s))
    done = time.perf_counter()
    reference = Reference(
        settings.reference,
        model.route,
        model.train.length_m,
        brake_deceleration_mps2=model.train.brake_deceleration_mps2,
    )
    return LineRun(model, sol, reference, built - tic, done - built)


# --------------------------------------------------------------------------- analysis


def _limit_components(model: TrainModel, speed: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Lower voltage limit, and the upper limit's candidates (fixed maximum, current limit,
    power limit) at each speed, checked against :func:`rail_ocp.simulate.integrate.voltage_limits`."""
    train = model.train
    sym = ca.SX.sym("v")
    lo_expr, hi_expr = voltage_limits(model, sym)
    fun = ca.Function("limits", [sym], [lo_expr, hi_expr]).map(speed.size)
    lo, hi = (np.array(a).ravel() for a in fun(speed.reshape(1, -1)))
    comps: dict[str, np.ndarray] = {"voltage": np.full(speed.shape, train.voltage_max_V)}
    if train.motors:
        m = train.motors[0]
        emf = m.back_emf_V_per_rad_per_s * m.gear_ratio * speed / (0.5 * m.wheel_diameter_m)
        if train.current_max_A is not None:
            comps["current"] = m.resistance_ohm * train.current_max_A + emf
        if train.power_max_W is not None:
            per_motor = train.power_max_W / train.motor_count
            comps["power"] = 0.5 * (emf + np.sqrt(emf**2 + 4.0 * m.resistance_ohm * per_motor))
    stacked = np.min(np.vstack(list(comps.values())), axis=0)
    if not np.allclose(stacked, hi, rtol=1e-9, atol=1e-6):
        raise RuntimeError(
            "rail_ocp.simulate.integrate.voltage_limits does not match the limits this report names"
        )
    return lo, comps | {"upper": hi}


def _mechanical_powers(
    model: TrainModel, pos: np.ndarray, speeds: np.ndarray, currents: np.ndarray
) -> dict[str, Any]:
    """Power of every longitudinal force, summed over the bodies it acts on (each at its
    own speed), as the model forms them (rail_ocp.model): traction at the rim, Davis
    resistance, curving resistance, gravity (positive uphill), and the link dampers'
    dissipation; plus the energy in the link springs at the last sample."""
    train = model.train
    index = {b.name: j for j, b in enumerate(train.bodies)}
    masses = np.array([b.mass_kg for b in train.bodies])
    g, vs = train.gravity_mps2, train.sign_speed_mps
    rim = np.zeros(speeds.shape[1])
    for k, m in enumerate(train.motors):
        per_wheelset = m.count * 2.0 * m.torque_Nm_per_A * currents[k] / (0.5 * m.wheel_diameter_m)  # Eq. (7)
        for w in m.wheelsets:
            rim += per_wheelset * speeds[index[w]]
    davis = np.zeros_like(rim)
    for veh in train.vehicles:
        members = [index[n] for n in veh.bodies]
        m_v = masses[members].sum()
        for j in members:
            v = speeds[j]
            r = (
                veh.davis_a_N * np.tanh(v / vs)
                + veh.davis_b_Ns_per_m * v
                + veh.davis_c_Ns2_per_m2 * v * np.abs(v)
            )
            davis += masses[j] / m_v * r * v
    shape = pos.shape
    grad = model.geometry.gradient_at(pos.ravel()).reshape(shape)
    kappa = model.geometry.curvature_at(pos.ravel()).reshape(shape)
    eps = model.options.curvature_abs_eps_per_m
    kappa_abs = np.sqrt(kappa**2 + eps**2) - eps
    gravity = np.sum(masses[:, None] * g * grad / np.sqrt(1.0 + grad**2) * speeds, axis=0)
    curving = np.sum(
        masses[:, None] * g * train.curving_coefficient_m * kappa_abs * np.tanh(speeds / vs) * speeds, axis=0
    )
    dampers = np.zeros_like(rim)
    spring_end = 0.0
    offsets = np.array([b.offset_m for b in train.bodies])
    for link in train.links:
        a, b = index[link.leading], index[link.trailing]
        dampers += link.c_Ns_per_m * (speeds[a] - speeds[b]) ** 2
        stretch = (pos[a, -1] - pos[b, -1]) - (offsets[b] - offsets[a])
        spring_end += 0.5 * link.k_N_per_m * stretch**2
    return {"rim": rim, "davis": davis, "curving": curving, "gravity": gravity, "dampers": dampers,
            "spring_energy_end": spring_end}  # fmt: skip


def _cumulative(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))])


def _balancing_speed(model: TrainModel, gradient: float, v_max: float = 45.0) -> float | None:
    """Highest steady speed the traction limits allow on a straight gradient: 0 where they
    cannot hold the train at any speed, ``None`` above ``v_max`` (gravity drives it)."""
    train = model.train
    speeds = np.linspace(0.05, v_max, 2000)
    need = np.array([inverse_steady(train, float(v), gradient).voltage_V for v in speeds])
    _, comps = _limit_components(model, speeds)
    short = np.nonzero(need > comps["upper"])[0]
    if not short.size:
        return None
    return 0.0 if short[0] == 0 else float(speeds[short[0] - 1])


def _max_tractive_effort(train: Train) -> float | None:
    """Tractive effort at the current limit (the starting tractive effort)."""
    if train.current_max_A is None or not train.motors:
        return None
    return float(
        sum(
            m.count * len(m.wheelsets) * 2.0 * m.torque_Nm_per_A / (0.5 * m.wheel_diameter_m)
            for m in train.motors
        )
        * train.current_max_A
    )


def _chain_modes(train: Train) -> dict[str, float | None]:
    """Lowest longitudinal mode of the vehicles on their couplers: free-free, and with the
    first vehicle held (a locomotive that a stiff loop holds at its speed)."""
    owner = {}
    for j, veh in enumerate(train.vehicles):
        for name in veh.bodies:
            owner[name] = j
    n = len(train.vehicles)
    masses = np.zeros(n)
    for b in train.bodies:
        masses[owner[b.name]] += b.mass_kg
    stiff = np.zeros((n, n))
    for link in train.links:
        if link.kind != "coupler":
            continue
        a, b = owner[link.leading], owner[link.trailing]
        stiff[a, a] += link.k_N_per_m
        stiff[b, b] += link.k_N_per_m
        stiff[a, b] -= link.k_N_per_m
        stiff[b, a] -= link.k_N_per_m
    if n < 2:
        return {"free_free_rad_per_s": None, "held_rad_per_s": None}
    w = 1.0 / np.sqrt(masses)
    free = np.sort(np.linalg.eigvalsh(stiff * np.outer(w, w)))
    held = np.sort(np.linalg.eigvalsh((stiff * np.outer(w, w))[1:, 1:]))
    return {
        "free_free_rad_per_s": float(np.sqrt(max(free[1], 0.0))),
        "held_rad_per_s": float(np.sqrt(held[0])),
    }


def _moving_mean(y: np.ndarray, width: int) -> np.ndarray:
    pad = width // 2
    padded = np.pad(y, pad, mode="edge")
    return np.convolve(padded, np.ones(width) / width, mode="valid")[: y.size]


def _brake_ripple(
    t: np.ndarray, brake: np.ndarray, v: np.ndarray, front: np.ndarray, steady: np.ndarray
) -> dict[str, Any] | None:
    """Ripple of the brake force on the longest continuous stretch of braking while the
    reference is steady (at its target, no braking curve): its standard deviation about a
    31-sample moving mean, its dominant period, and the locomotive's speed ripple measured
    the same way."""
    on = np.concatenate([[False], (brake > 1.0) & steady, [False]])
    edges = np.flatnonzero(np.diff(on.astype(int)))
    runs = list(zip(edges[::2], edges[1::2], strict=True))
    if not runs:
        return None
    a, b = max(runs, key=lambda r: r[1] - r[0])
    a, b = a + 5, b - 5  # clear of the brakes' onset and release
    if b - a < 64:
        return None
    seg, vel = brake[a:b], v[a:b]
    dt = float(np.median(np.diff(t)))
    fb = seg - _moving_mean(seg, 31)
    fv = vel - _moving_mean(vel, 31)
    spectrum = np.abs(np.fft.rfft(fb - fb.mean()))
    freq = np.fft.rfftfreq(fb.size, dt)
    k = int(np.argmax(spectrum[1:]) + 1)
    return {
        "from_km": float(front[a] / 1e3),
        "to_km": float(front[b - 1] / 1e3),
        "duration_s": float(t[b - 1] - t[a]),
        "mean_N": float(seg.mean()),
        "ripple_std_N": float(fb.std()),
        "period_s": float(1.0 / freq[k]),
        "speed_ripple_std_mps": float(fv.std()),
    }


def _steep_climbs(route: Route, limit_gradient: float | None) -> list[tuple[float, float, float]]:
    """Stretches steeper than ``limit_gradient``: (start, end, mean gradient), longest first."""
    if limit_gradient is None:
        return []
    ends = [p for p, _ in route.gradients[1:]] + [route.length_m]
    out: list[list[float]] = []
    for (pos, g), end in zip(route.gradients, ends, strict=True):
        if g > limit_gradient:
            if out and abs(out[-1][1] - pos) < 1e-6:
                out[-1][1] = end
                out[-1][2] += g * (end - pos)
            else:
                out.append([pos, end, g * (end - pos)])
    return sorted(((a, b, rise / (b - a)) for a, b, rise in out), key=lambda r: r[0] - r[1])


@dataclass(frozen=True)
class _Journey:
    """A run's samples up to the finish (bodies by row where there are several)."""

    t: np.ndarray  # time [s]
    pos: np.ndarray  # every body's chainage [m]
    speeds: np.ndarray  # every body's speed [m/s]
    v: np.ndarray  # the controlled speed [m/s]
    front: np.ndarray  # the front body's chainage [m]
    volt: np.ndarray  # voltage [V]
    brake: np.ndarray  # friction-brake force demanded [N]
    traction: np.ndarray  # tractive force [N]
    power: np.ndarray  # electrical power [W]
    currents: np.ndarray  # every motor's current [A]
    v_ref: np.ndarray  # reference speed [m/s]
    masses: np.ndarray  # every body's mass [kg]
    keep: np.ndarray  # which output samples are up to the finish

    @property
    def mass(self) -> float:
        """The train's mass [kg]."""
        return float(self.masses.sum())

    @property
    def n(self) -> int:
        """Number of samples."""
        return self.t.size


def _journey(run: LineRun) -> _Journey:
    sol, train = run.solution, run.model.train
    keep = sol.time_s <= sol.journey_time_s + 1e-9
    t = sol.time_s[keep]
    speeds = sol.speeds_mps[:, keep]
    pos = sol.positions_m[:, keep]
    return _Journey(
        t=t,
        pos=pos,
        speeds=speeds,
        v=sol.speed_mps[keep],
        front=pos[train.front_index],
        volt=sol.voltage_V[keep],
        brake=sol.brake_N[keep] if sol.brake_N is not None else np.zeros_like(t),
        traction=sol.tractive_force_N[keep],
        power=sol.outputs["power_W"].ravel()[keep],
        currents=sol.currents_A[:, keep],
        v_ref=sol.reference_speed_mps[keep],
        masses=np.array([b.mass_kg for b in train.bodies]),
        keep=keep,
    )


@dataclass(frozen=True)
class _LimitState:
    """Where the voltage sits at one of its limits, sample by sample."""

    at_upper: np.ndarray  # at the upper limit, whichever binds
    at: dict[str, np.ndarray]  # at the upper limit, by the limit that binds (voltage, current, power)
    at_lower: np.ndarray  # at the lower limit: the voltage at the back-EMF, zero current
    braking: np.ndarray  # the friction brakes on


def _limit_state(model: TrainModel, j: _Journey) -> _LimitState:
    lo, comps = _limit_components(model, j.v)
    at_upper = j.volt >= comps["upper"] - _LIMIT_TOL_V
    names = [k for k in comps if k != "upper"]
    which = np.argmin(np.vstack([comps[k] for k in names]), axis=0)
    at = {k: at_upper & (which == i) for i, k in enumerate(names)}
    return _LimitState(at_upper, at, j.volt <= lo + _LIMIT_TOL_V, j.brake > 1.0)


def _speed_over_limit(route: Route, ref: Reference, j: _Journey, front_i: int) -> dict[str, float]:
    """Speed against the limit: the front's speed at the front's chainage, every body at its
    own chainage, and the effective limit over the train."""
    v_front = j.speeds[front_i]
    limit_front = window_min_limit(route, j.front, j.front)
    limit_bodies = window_min_limit(route, j.pos, j.pos)
    eff = _effective_limit(route, ref, j)
    over_front = v_front - limit_front
    k_over = int(np.argmax(over_front))
    return {
        "speed_over_limit_front_max_mps": float(over_front[k_over]),
        "speed_over_limit_front_at_km": float(j.front[k_over] / 1e3),
        "speed_over_limit_any_body_max_mps": float((j.speeds - limit_bodies).max()),
        "speed_over_effective_limit_max_mps": float((v_front - eff).max()),
    }


def _effective_limit(route: Route, ref: Reference, j: _Journey) -> np.ndarray:
    """The limit over the train's length at the front's chainage (the front's own limit
    without a speed profile)."""
    if ref.profile is not None:
        return ref.profile.effective_limit_at(j.front)
    return window_min_limit(route, j.front, j.front)


def _energy_metrics(model: TrainModel, j: _Journey, energy_drawn_J: float) -> dict[str, Any]:
    """Electrical (DC link) energy drawn, braking, and a mechanical balance of the rim work."""
    train, t, speeds, masses, mass = model.train, j.t, j.speeds, j.masses, j.mass
    e_drawn = energy_drawn_J
    vs = train.sign_speed_mps
    brake_power = j.brake * np.sum(masses[:, None] / mass * np.tanh(speeds / vs) * speeds, axis=0)
    e_brake = float(np.trapezoid(brake_power, t))
    powers = _mechanical_powers(model, j.pos, speeds, j.currents)
    rim_work = float(np.trapezoid(powers["rim"], t))
    copper = float(
        np.trapezoid(
            np.sum(
                (model.motor_counts * np.array([m.resistance_ohm for m in train.motors]))[:, None]
                * j.currents**2,
                axis=0,
            ),
            t,
        )
    )
    resistance = float(np.trapezoid(powers["davis"], t))
    curving = float(np.trapezoid(powers["curving"], t))
    potential = float(np.trapezoid(powers["gravity"], t))
    dampers = float(np.trapezoid(powers["dampers"], t))
    springs = float(powers["spring_energy_end"])
    kinetic = float(0.5 * np.sum(masses * (speeds[:, -1] ** 2 - speeds[:, 0] ** 2)))
    distance = float(j.front[-1] - j.front[0])
    kwh = 1.0 / 3.6e6
    return {
        "energy_drawn_J": e_drawn,
        "energy_drawn_kWh": e_drawn * kwh,
        "energy_per_tonne_km_Wh": e_drawn * kwh * 1e3 / (mass / 1e3 * distance / 1e3),
        "braking_energy_J": e_brake,
        "braking_energy_kWh": e_brake * kwh,
        "energy_balance_kWh": {
            "drawn (DC link)": e_drawn * kwh,
            "copper loss": copper * kwh,
            "gear loss and rest": (e_drawn - copper - rim_work) * kwh,
            "work at the rim": rim_work * kwh,
            "Davis resistance": resistance * kwh,
            "curving resistance": curving * kwh,
            "friction brakes": e_brake * kwh,
            "potential energy gained": potential * kwh,
            "kinetic energy gained": kinetic * kwh,
            "dissipated in the link dampers": dampers * kwh,
            "stored in the link springs": springs * kwh,
            "residual (rim - the seven above)": (
                rim_work - resistance - curving - e_brake - potential - kinetic - dampers - springs
            )
            * kwh,
        },
    }


def _coupler_metrics(train: Train, link_forces_N: np.ndarray, j: _Journey) -> dict[str, Any]:
    """The largest tension and compression over the couplers, and the first coupler's range."""
    cidx = [k for k, link in enumerate(train.links) if link.kind == "coupler"]
    if not cidx:
        return {}
    cf = link_forces_N[cidx][:, j.keep]
    kmax, kmin = np.unravel_index(np.argmax(cf), cf.shape), np.unravel_index(np.argmin(cf), cf.shape)
    return {
        "max_tension_N": float(cf.max()),
        "max_tension_coupler": train.links[cidx[kmax[0]]].name,
        "max_tension_at_km": float(j.front[kmax[1]] / 1e3),
        "max_compression_N": float(cf.min()),
        "max_compression_coupler": train.links[cidx[kmin[0]]].name,
        "max_compression_at_km": float(j.front[kmin[1]] / 1e3),
        "first_coupler": train.links[cidx[0]].name,
        "first_coupler_max_N": float(cf[0].max()),
        "first_coupler_min_N": float(cf[0].min()),
    }


def _shortfall_by_gradient(
    grad: np.ndarray, shortfall: np.ndarray, cruising: np.ndarray, lim: _LimitState
) -> dict[str, dict[str, Any]]:
    """Following the reference: the shortfall v_ref - v by the mean gradient under the train,
    with the shares of time at a traction limit and braking."""
    n = shortfall.size
    classes = {}
    for label, mask in (
        ("climb (> +2 permil)", grad > 2e-3),
        ("level (within 2 permil)", np.abs(grad) <= 2e-3),
        ("descent (< -2 permil)", grad < -2e-3),
    ):
        m = mask & cruising
        at_limit = m & lim.at_upper
        classes[label] = {
            "time_share": float(m.sum() / n),
            "at_traction_limit_share": float(at_limit.sum() / max(m.sum(), 1)),
            "braking_share": float((m & lim.braking).sum() / max(m.sum(), 1)),
            "mean_shortfall_mps": float(shortfall[m].mean()) if m.any() else None,
            "max_shortfall_mps": float(shortfall[m].max()) if m.any() else None,
        }
    return classes


def _reference_journey_time(ref: Reference) -> float | None:
    """Journey time of a train that followed the reference exactly (``None`` without a profile)."""
    if ref.profile is None:
        return None
    s_grid = np.linspace(ref.profile.start_m, ref.profile.finish_m, 200_001)
    v_grid = np.maximum(ref.speed_along(np.zeros_like(s_grid), s_grid), 1e-3)
    return float(np.trapezoid(1.0 / v_grid, s_grid))


def _climb_metrics(route: Route, train: Train, j: _Journey) -> dict[str, Any]:
    """The starting tractive effort against the steepest climb, and the stretches too steep
    to hold a steady speed on, with the front's speed entering and leaving them."""
    gradients = [g for _, g in route.gradients]
    te_max = _max_tractive_effort(train)
    davis_a = sum(veh.davis_a_N for veh in train.vehicles)
    g_lim = None if te_max is None else (te_max - davis_a) / (j.mass * train.gravity_mps2)
    climbs = [
        {
            "from_km": a / 1e3,
            "to_km": b / 1e3,
            "mean_gradient": g,
            "speed_front_enters_mps": float(np.interp(a, j.front, j.v)),
            "speed_front_leaves_mps": float(np.interp(min(b, j.front[-1]), j.front, j.v)),
        }
        for a, b, g in _steep_climbs(route, g_lim)[:3]
    ]
    return {
        "max_tractive_effort_N": te_max,
        "steepest_climb_force_needed_N": davis_a + j.mass * train.gravity_mps2 * max(gradients),
        "limiting_gradient": g_lim,
        "steep_climbs": climbs,
    }


def _time_shares(lim: _LimitState, n: int) -> dict[str, float]:
    """Shares of the journey's samples at each traction limit, at zero current and braking."""
    none = np.zeros(n, bool)
    return {
        "power_limit": float(lim.at.get("power", none).sum() / n),
        "current_limit": float(lim.at.get("current", none).sum() / n),
        "voltage_limit": float(lim.at.get("voltage", none).sum() / n),
        "any_traction_limit": float(lim.at_upper.sum() / n),
        "zero_current (voltage at back-EMF)": float(lim.at_lower.sum() / n),
        "braking": float(lim.braking.sum() / n),
    }


def line_metrics(run: LineRun) -> dict[str, Any]:
    """Every number the report states, from one run (SI units unless the key says so)."""
    sol, model, ref = run.solution, run.model, run.reference
    train, route = model.train, model.route
    j = _journey(run)
    v, front, v_ref, n = j.v, j.front, j.v_ref, j.n
    lim = _limit_state(model, j)
    distance = float(front[-1] - front[0])
    shortfall = v_ref - v
    grad = sol.outputs["gravity_force_N"].ravel()[j.keep] / (j.mass * train.gravity_mps2)
    cruising = (v_ref > 5.0) & (front > front[0] + train.length_m)  # past the start curve
    free = cruising & ~lim.at_upper & ~lim.braking & ~lim.at_lower
    at_limit = cruising & lim.at_upper
    # the reference at its target, not on a curve
    slow = cruising & (v_ref >= 0.99 * ref.settings.limit_fraction * _effective_limit(route, ref, j))
    k_slow = int(np.flatnonzero(slow)[np.argmin(v[slow])]) if slow.any() else None
    gradients = [g for _, g in route.gradients]
    return (
        {
            "route": route.name,
            "train": train.name,
            "route_length_m": route.length_m,
            "train_mass_kg": j.mass,
            "train_length_m": train.length_m,
            "bodies": len(train.bodies),
            "states": model.nx,
            "gain_V_per_mps": sol.info.get("gain_V_per_mps"),
            "build_time_s": run.build_time_s,
            "simulation_time_s": run.simulation_time_s,
            "output_samples": int(sol.time_s.size),
            "journey_time_s": sol.journey_time_s,
            "reference_journey_time_s": _reference_journey_time(ref),
            "distance_m": distance,
            "mean_speed_mps": distance / sol.journey_time_s,
            "max_speed_mps": float(v.max()),
            "max_speed_at_km": float(front[int(np.argmax(v))] / 1e3),
            "max_reference_speed_mps": float(v_ref.max()),
            "max_speed_limit_mps": float(max(v for _, v in route.speed_limits_mps)),
        }
        | _speed_over_limit(route, ref, j, train.front_index)
        | {"speed_over_reference_max_mps": float((v - v_ref).max())}
        | _energy_metrics(model, j, sol.energy_J)
        | {
            "time_share": _time_shares(lim, n),
            "max_power_W": float(j.power.max()),
            "max_tractive_force_N": float(j.traction.max()),
            "max_brake_force_N": float(j.brake.max()),
            "brake_max_force_N": train.brake_max_force_N,
            "min_current_A": float(j.currents.min()),
            "min_voltage_V": float(j.volt.min()),
            "max_voltage_V": float(j.volt.max()),
            "coupler": _coupler_metrics(train, sol.outputs["link_forces_N"], j),
            "shortfall_by_gradient": _shortfall_by_gradient(grad, shortfall, cruising, lim),
            "shortfall_unlimited_median_mps": float(np.median(shortfall[free])) if free.any() else None,
            "shortfall_unlimited_share": float(free.sum() / n),
            "shortfall_at_limit_mean_mps": float(shortfall[at_limit].mean()) if at_limit.any() else None,
            "gradient_min": float(min(gradients)),
            "gradient_max": float(max(gradients)),
            "altitude_start_m": float(model.geometry.altitude_at(np.array([0.0]))[0]),
            "altitude_end_m": float(model.geometry.altitude_at(np.array([route.length_m]))[0]),
        }
        | _climb_metrics(route, train, j)
        | {
            "min_cruising_reference_mps": float(v_ref[slow].min()) if slow.any() else None,
            "min_cruising_speed_mps": None if k_slow is None else float(v[k_slow]),
            "min_cruising_speed_at_km": None if k_slow is None else float(front[k_slow] / 1e3),
            "brake_ripple": _brake_ripple(j.t, j.brake, v, front, slow),
            "modes": _chain_modes(train),
            "balancing_speed_mps": {
                "level": _balancing_speed(model, 0.0),
                "10 permil": _balancing_speed(model, 0.010),
                f"{max(gradients) * 1e3:.1f} permil (steepest climb)": _balancing_speed(
                    model, max(gradients)
                ),
            },
        }
    )


def _level_route(speed_limit_mps: float) -> Route:
    return Route(
        name="level",
        length_m=20_000.0,
        gradients=((0.0, 0.0),),
        curvatures=((0.0, 0.0, 0.0),),
        speed_limits_mps=((0.0, speed_limit_mps),),
        sections=(("level", 0.0, 20_000.0),),
        stops_m=(0.0, 20_000.0),
        smoothing_length_m=10.0,
        finish_position_m=20_000.0,
        finish_body="front",
    )


def _loop_stability(train: Train, gains: Sequence[float]) -> dict[float, dict[str, Any]]:
    """Linearised closed loop on level straight track at 20 m/s, per gain."""
    from rail_ocp.simulate.stability import analyse_loop

    model = TrainModel(train, _level_route(30.0), ModelOptions(yaw=False))
    out: dict[float, dict[str, Any]] = {}
    for k in gains:
        try:
            a = analyse_loop(model, k, _STABILITY_SPEED_MPS, "level")
        except RuntimeError as exc:
            out[k] = {"error": str(exc).splitlines()[-1][:160]}
            continue
        e = a.eigenvalues[np.argmax(a.eigenvalues.real)]
        out[k] = {
            "stable": a.stable,
            "slowest_real_per_s": float(e.real),
            "slowest_imag_rad_per_s": float(abs(e.imag)),
            "damping_ratio": float(-e.real / abs(e)) if abs(e) > 0 else None,
        }
    return out


def _gain_study(model: TrainModel, gains: Sequence[float], main: LineRun) -> list[dict[str, Any]]:
    rows = []
    stability = _loop_stability(model.train, gains)
    for k in gains:
        same = math.isclose(k, main.solution.info["gain_V_per_mps"])
        run = main if same else run_line(model=model, gain_V_per_mps=k)
        m = line_metrics(run)
        rows.append(
            {
                "gain_V_per_mps": k,
                "journey_time_s": m["journey_time_s"],
                "energy_drawn_kWh": m["energy_drawn_kWh"],
                "braking_energy_kWh": m["braking_energy_kWh"],
                "shortfall_unlimited_median_mps": m["shortfall_unlimited_median_mps"],
                "speed_over_limit_front_max_mps": m["speed_over_limit_front_max_mps"],
                "max_coupler_tension_N": m["coupler"].get("max_tension_N"),
                "max_coupler_compression_N": m["coupler"].get("max_compression_N"),
                "any_traction_limit_share": m["time_share"]["any_traction_limit"],
                "brake_ripple_std_N": (m["brake_ripple"] or {}).get("ripple_std_N"),
                "simulation_time_s": run.simulation_time_s,
                "linear_loop": stability[k],
            }
        )
    return rows


# --------------------------------------------------------------------------- figures


@dataclass(frozen=True)
class _PlotData:
    """What the figures draw, against the chainage of the front of the train."""

    sol: Solution
    train: Train
    km: np.ndarray  # chainage of the front [km]
    at_upper: np.ndarray  # the voltage at its upper limit
    lower_V: np.ndarray  # lower voltage limit (the back-EMF)
    upper_V: np.ndarray  # upper voltage limit
    s_line: np.ndarray  # chainages of the altitude profile [m]
    altitude_m: np.ndarray
    limit_pos_m: np.ndarray  # where each speed limit starts, and the line's end
    limit_mps: np.ndarray  # the speed limits, the last repeated
    s_dense: np.ndarray  # chainages of the effective limit [m]
    effective_limit_mps: np.ndarray | None  # the limit over the train's length
    brake_N: np.ndarray
    coupler_N: np.ndarray | None  # coupler forces, one row per coupler
    first_coupler: str | None
    drawn_kWh: np.ndarray  # cumulative electrical energy
    braked_kWh: np.ndarray  # cumulative energy dissipated by the brakes


def _plot_data(run: LineRun) -> _PlotData:
    sol, model, ref = run.solution, run.model, run.reference
    train, route = model.train, model.route
    front = sol.positions_m[train.front_index]
    lo, comps = _limit_components(model, sol.speed_mps)
    s_line = np.linspace(0.0, route.length_m, 6000)
    s_dense = np.linspace(front.min(), front.max(), 6000)
    brake = sol.brake_N if sol.brake_N is not None else np.zeros_like(sol.speed_mps)
    cidx = [k for k, link in enumerate(train.links) if link.kind == "coupler"]
    masses = np.array([b.mass_kg for b in train.bodies])
    vs = train.sign_speed_mps
    bp = brake * np.sum(
        masses[:, None] / masses.sum() * np.tanh(sol.speeds_mps / vs) * sol.speeds_mps, axis=0
    )
    return _PlotData(
        sol=sol,
        train=train,
        km=front / 1e3,
        at_upper=sol.voltage_V >= comps["upper"] - _LIMIT_TOL_V,
        lower_V=lo,
        upper_V=comps["upper"],
        s_line=s_line,
        altitude_m=model.geometry.altitude_at(s_line),
        limit_pos_m=np.array([p for p, _ in route.speed_limits_mps] + [route.length_m]),
        limit_mps=np.array([lim for _, lim in route.speed_limits_mps] + [route.speed_limits_mps[-1][1]]),
        s_dense=s_dense,
        effective_limit_mps=ref.profile.effective_limit_at(s_dense) if ref.profile is not None else None,
        brake_N=brake,
        coupler_N=sol.outputs["link_forces_N"][cidx] if cidx else None,
        first_coupler=train.links[cidx[0]].name if cidx else None,
        drawn_kWh=_cumulative(sol.time_s, sol.outputs["power_W"].ravel()) / 3.6e6,
        braked_kWh=_cumulative(sol.time_s, bp) / 3.6e6,
    )


def _shade(ax: Any, d: _PlotData) -> None:
    """Orange where the traction is at its limit."""
    ax.fill_between(d.km, 0, 1, where=d.at_upper, transform=ax.get_xaxis_transform(), color="tab:orange",
                    alpha=0.13, lw=0, label="traction at its limit")  # fmt: skip


def _altitude_panel(ax: Any, d: _PlotData) -> None:
    alt = d.altitude_m
    ax.plot(d.s_line / 1e3, alt, color="tab:brown", lw=1.0)
    floor = alt.min() - 0.1 * np.ptp(alt)
    ax.fill_between(d.s_line / 1e3, alt, floor, color="tab:brown", alpha=0.15)
    ax.set_ylim(floor, alt.max() + 0.1 * np.ptp(alt))
    ax.set_ylabel("Altitude [m]")
    ax.grid(alpha=0.3)


def _speed_panel(ax: Any, d: _PlotData) -> None:
    _shade(ax, d)
    ax.step(
        d.limit_pos_m / 1e3, d.limit_mps * KMH, where="post", color="tab:red", lw=1.4, label="speed limit"
    )
    if d.effective_limit_mps is not None:
        ax.plot(
            d.s_dense / 1e3,
            d.effective_limit_mps * KMH,
            color="tab:red",
            lw=0.9,
            ls="--",
            label="limit over the train's length",
        )
    ax.plot(
        d.km, d.sol.reference_speed_mps * KMH, color="k", lw=1.0, ls=":", label="reference (90 % of limit)"
    )
    ax.plot(d.km, d.sol.speed_mps * KMH, color="tab:blue", lw=1.4, label="train (locomotive)")
    ax.set_ylim(0, d.limit_mps.max() * KMH * 1.12)
    ax.set_ylabel("Speed [km/h]")
    ax.legend(loc="lower center", ncol=3, fontsize=8, framealpha=0.9)


def _voltage_panel(ax: Any, d: _PlotData) -> None:
    _shade(ax, d)
    ax.plot(d.km, d.upper_V, color="tab:red", lw=0.9, ls="--", label="upper limit (power, current, 700 V)")
    ax.plot(d.km, d.lower_V, color="0.4", lw=0.9, ls="--", label="lower limit: back-EMF (rectifier)")
    ax.plot(d.km, d.sol.voltage_V, color="tab:blue", lw=1.1, label="DC-link voltage")
    ax.set_ylim(0, d.train.voltage_max_V * 1.1)
    ax.set_ylabel("Voltage [V]")
    ax.legend(loc="lower center", ncol=2, fontsize=8, framealpha=0.9)


def _tractive_panel(ax: Any, d: _PlotData) -> None:
    _shade(ax, d)
    traction = d.sol.tractive_force_N
    ax.plot(d.km, traction / 1e3, color="tab:green", lw=1.1, label="tractive force at the rim")
    ax.set_ylim(0, max(1.0, float(traction.max()) / 1e3 * 1.1))
    ax.set_ylabel("Tractive force [kN]")
    ax.legend(loc="upper right", fontsize=8, framealpha=0.9)


def _braking_panel(ax: Any, d: _PlotData) -> None:
    limit_kN = d.train.brake_max_force_N / 1e3
    ax.plot(d.km, d.brake_N / 1e3, color="tab:purple", lw=1.1, label="friction brake force (whole train)")
    ax.axhline(limit_kN, color="tab:purple", ls="--", lw=0.9, label="brake limit")
    ax.set_ylim(0, limit_kN * 1.12)
    ax.set_ylabel("Brake force [kN]")
    ax.legend(loc="upper left", fontsize=8, framealpha=0.9)


def _coupler_panel(ax: Any, d: _PlotData) -> None:
    cf = d.coupler_N
    if cf is None:
        return
    ax.fill_between(d.km, cf.min(axis=0) / 1e3, cf.max(axis=0) / 1e3, color="tab:gray", alpha=0.3, lw=0,
                    label="range over all couplers")  # fmt: skip
    ax.plot(d.km, cf.max(axis=0) / 1e3, color="tab:red", lw=0.8, label="max over the train (tension +)")
    ax.plot(d.km, cf.min(axis=0) / 1e3, color="tab:blue", lw=0.8, label="min over the train (compression -)")
    ax.plot(d.km, cf[0] / 1e3, color="k", lw=0.8, ls="--", label=f"first coupler ({d.first_coupler})")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_ylabel("Coupler force [kN]")
    ax.legend(loc="upper center", ncol=2, fontsize=8, framealpha=0.9)


def _current_panel(ax: Any, d: _PlotData) -> None:
    _shade(ax, d)
    per_motor = d.sol.currents_A.mean(axis=0)
    ax.plot(d.km, per_motor, color="tab:blue", lw=1.1, label="current per motor (mean of the motors)")
    if d.train.current_max_A is not None:
        ax.axhline(d.train.current_max_A, color="tab:red", ls="--", lw=0.9, label="current limit")
    ax.set_ylim(0, max(float(per_motor.max()), d.train.current_max_A or 0.0) * 1.12)
    ax.set_ylabel("Current [A]")
    ax.legend(loc="upper right", fontsize=8, framealpha=0.9)


def _energy_panel(ax: Any, d: _PlotData) -> None:
    ax.plot(d.km, d.drawn_kWh, color="tab:blue", lw=1.4, label="electrical energy drawn (DC link)")
    ax.plot(
        d.km, d.braked_kWh, color="tab:purple", lw=1.2, ls="--", label="dissipated in the friction brakes"
    )
    ax.set_ylabel("Cumulative energy [kWh]")
    ax.set_ylim(0, max(d.drawn_kWh.max(), d.braked_kWh.max()) * 1.1)
    ax.legend(loc="upper left", fontsize=8, framealpha=0.9)


_Panel = Callable[[Any, _PlotData], None]

#: The figures of one topic each: file name -> (panels below the altitude, title).
_FIGURES: dict[str, tuple[tuple[_Panel, ...], str]] = {
    "speed": ((_speed_panel,), "Speed against the limit and the reference"),
    "voltage": ((_voltage_panel, _current_panel), "DC-link voltage and its limits, motor current"),
    "tractive_force": ((_tractive_panel,), "Tractive force"),
    "brake_force": ((_braking_panel,), "Friction brake force"),
    "coupler_forces": ((_coupler_panel,), "Coupler forces"),
    "energy": ((_energy_panel,), "Cumulative energy along the line"),
}

#: The overview's panels below the altitude, and their heights.
_OVERVIEW: tuple[tuple[_Panel, float], ...] = (
    (_speed_panel, 2),
    (_voltage_panel, 2),
    (_tractive_panel, 1.5),
    (_braking_panel, 1.5),
    (_coupler_panel, 2),
    (_energy_panel, 1.5),
)


def _draw_below_altitude(axes: Any, d: _PlotData, draws: Sequence[_Panel], title: str, fontsize: int) -> None:
    """The altitude profile in the first axes with the title, each panel in one of the others."""
    _altitude_panel(axes[0], d)
    axes[0].set_title(title, fontsize=fontsize)
    for ax, draw in zip(axes[1:], draws, strict=True):
        draw(ax, d)
        ax.grid(alpha=0.3)


def _figures(run: LineRun, out: Path) -> list[tuple[Any, Path]]:
    """Every figure, built in memory (saved with the other files at the end)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = _plot_data(run)
    route = run.model.route
    xlim = (0.0, route.length_m / 1e3)
    title = (
        f"{route.name}: {d.train.name}, {np.array([b.mass_kg for b in d.train.bodies]).sum() / 1e3:,.0f} t, "
        f"K = {d.sol.info['gain_V_per_mps']:g} V/(m/s)"
    )
    figs: list[tuple[Any, Path]] = []
    for name, (draws, label) in _FIGURES.items():
        ratios = [1, 3] + [2] * (len(draws) - 1)
        fig, axes = plt.subplots(
            len(ratios), 1, figsize=(11, 5.6 + 2.2 * (len(draws) - 1)), sharex=True,
            gridspec_kw={"height_ratios": ratios}, layout="constrained",
        )  # fmt: skip
        _draw_below_altitude(axes, d, draws, f"{label} — {title}", 10)
        axes[-1].set_xlim(*xlim)
        axes[-1].set_xlabel("Chainage of the front of the train [km]")
        figs.append((fig, out / f"{name}.png"))
    fig, axes = plt.subplots(
        7, 1, figsize=(11, 17), sharex=True, gridspec_kw={"height_ratios": [1] + [h for _, h in _OVERVIEW]},
        layout="constrained",
    )  # fmt: skip
    _draw_below_altitude(axes, d, [draw for draw, _ in _OVERVIEW], title, 11)
    axes[-1].set_xlim(*xlim)
    axes[-1].set_xlabel("Chainage of the front of the train [km]")
    figs.append((fig, out / "overview.png"))
    return figs


# --------------------------------------------------------------------------- report


def _f(value: float | None, fmt: str = ".1f", none: str = "–") -> str:
    return none if value is None else format(value, fmt)


def _pct(value: float | None) -> str:
    return "–" if value is None else f"{100.0 * value:.1f} %"


def _gain_note(rows: list[dict[str, Any]], chosen: float) -> str:
    lines = [
        "| K [V/(m/s)] | journey [s] | energy [kWh] | braking [kWh] | median shortfall where traction is free [m/s] "
        "| max v − limit [m/s] | coupler max / min [kN] | brake ripple [kN] | at a traction limit "
        "| linearised loop at 20 m/s, level |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|:---|",
    ]
    for r in rows:
        lp = r["linear_loop"]
        if "error" in lp:
            loop = "steady state not found (rail_ocp.simulate.stability's Newton solve failed)"
        else:
            loop = (
                f"{'stable' if lp['stable'] else '**unstable**'}: slowest mode {lp['slowest_real_per_s']:.3f}"
                f" ± {lp['slowest_imag_rad_per_s']:.2f}j 1/s, damping ratio {lp['damping_ratio']:.2f}"
            )
        mark = " (**this report**)" if math.isclose(r["gain_V_per_mps"], chosen) else ""
        lines.append(
            f"| {r['gain_V_per_mps']:g}{mark} | {r['journey_time_s']:.0f} | {r['energy_drawn_kWh']:.0f} "
            f"| {r['braking_energy_kWh']:.0f} | {_f(r['shortfall_unlimited_median_mps'], '.2f')} "
            f"| {r['speed_over_limit_front_max_mps']:+.2f} | {r['max_coupler_tension_N'] / 1e3:.0f} / "
            f"{r['max_coupler_compression_N'] / 1e3:.0f} | {_f(None if r['brake_ripple_std_N'] is None else r['brake_ripple_std_N'] / 1e3, '.0f')} "
            f"| {_pct(r['any_traction_limit_share'])} | {loop} |"
        )
    return "\n".join(lines)


def _climb_paragraph(m: dict[str, Any]) -> str:
    """Why the train cannot hold its speed on the steep climbs, with the longest one."""
    te, need = m["max_tractive_effort_N"], m["steepest_climb_force_needed_N"]
    if te is None or m["limiting_gradient"] is None:
        return ""
    text = (
        f"On climbs the limit is not power but force: the locomotive's starting tractive effort (current "
        f"limit) is {te / 1e3:.0f} kN, while gravity and the Davis constant term on the steepest climb "
        f"({m['gradient_max'] * 1e3:.1f} ‰) need {need / 1e3:.0f} kN ({need / te:.1f} times as much). The "
        f"train can hold a steady speed only below {m['limiting_gradient'] * 1e3:.1f} ‰; steeper stretches it "
        "climbs on its momentum, losing speed all the way"
    )
    if not m["steep_climbs"]:
        return text + "."
    c0 = m["steep_climbs"][0]
    return text + (
        f": on the longest of them, km {c0['from_km']:.2f}–{c0['to_km']:.2f} at "
        f"{c0['mean_gradient'] * 1e3:.1f} ‰ on average, the front enters at "
        f"{c0['speed_front_enters_mps'] * KMH:.0f} km/h and leaves at "
        f"{c0['speed_front_leaves_mps'] * KMH:.0f} km/h."
    )


def _coupler_paragraph(m: dict[str, Any], per_volt: float) -> str:
    """The largest coupler forces, the chain's longitudinal modes and the brake ripple."""
    cp, modes, rip = m["coupler"], m["modes"], m["brake_ripple"]
    text = (
        f"The largest tension, {cp.get('max_tension_N', 0) / 1e3:.0f} kN, comes at the start (front at km "
        f"{_f(cp.get('max_tension_at_km'), '.2f')}), when the locomotive pulls at its current limit and the wave "
        f"of tension runs down the train; the first coupler then carries {cp.get('first_coupler_max_N', 0) / 1e3:.0f}"
        f" kN. Both exceed the {(m['max_tractive_effort_N'] or 0) / 1e3:.0f} kN starting tractive effort: on stiff, "
        "slack-free couplers the tension wave of a start overshoots its quasi-static value. The largest compression, "
        f"{-cp.get('max_compression_N', 0) / 1e3:.0f} kN, comes when the brakes go on (front at km "
        f"{_f(cp.get('max_compression_at_km'), '.2f')}). Both are far below the 850–1000 kN a UIC screw coupling "
        "is said to be rated for (from memory, for orientation only; not modelled)."
    )
    if modes["free_free_rad_per_s"]:
        text += (
            f" The vehicles on their couplers have a lowest longitudinal mode of "
            f"{modes['free_free_rad_per_s']:.2f} rad/s (period {2 * math.pi / modes['free_free_rad_per_s']:.1f} s) "
            f"free–free, and {modes['held_rad_per_s']:.2f} rad/s (period {2 * math.pi / modes['held_rad_per_s']:.1f} "
            "s) with the locomotive held at its speed; the second is the lightly damped mode of the high-gain loop "
            "below."
        )
    if rip is None:
        return text
    mode_match = ""
    if modes["free_free_rad_per_s"]:
        t_ff = 2 * math.pi / modes["free_free_rad_per_s"]
        close = abs(rip["period_s"] - t_ff) < 0.15 * t_ff
        mode_match = f", {'that of' if close else 'unlike'} the free–free mode ({t_ff:.1f} s)"
    return text + (
        f" While braking, the brake force ripples: on the longest braking stretch (front at km "
        f"{rip['from_km']:.1f}–{rip['to_km']:.1f}, {rip['duration_s']:.0f} s, mean {rip['mean_N'] / 1e3:.0f} kN) "
        f"its standard deviation about a 31-s moving mean is {rip['ripple_std_N'] / 1e3:.0f} kN with a period of "
        f"{rip['period_s']:.1f} s{mode_match}. The brake is commanded from the locomotive's speed "
        f"with the gain A·K = {per_volt * m['gain_V_per_mps'] / 1e6:.1f} MN per m/s, so a speed ripple of "
        f"{100 * rip['speed_ripple_std_mps']:.1f} cm/s (the locomotive oscillating against the wagons, "
        "excited by the track) is enough. It does not grow along the stretch, but it grows with K (gain table "
        "below), and a real air brake could not follow it: read the brake force as its moving mean."
    )


def _balancing_speeds(balancing: dict[str, float | None]) -> str:
    """``"95 km/h on level, ..."``: the steady speed at full traction on each gradient."""
    return ", ".join(
        (
            "no steady speed at all"
            if s == 0.0
            else f"{_f(None if s is None else s * KMH, '.0f', 'above 160')} km/h"
        )
        + f" on {g}"
        for g, s in balancing.items()
    )


def _limit_sentence(m: dict[str, Any]) -> str:
    """Whether the train keeps to the speed limit at the front's position."""
    over = m["speed_over_limit_front_max_mps"]
    if over <= 0:
        return (
            "The train never exceeds the speed limit: its largest excess over the limit at the front's position is "
            f"{over:+.2f} m/s, i.e. it stays at least {-over * KMH:.1f} km/h below the limit everywhere."
        )
    return (
        f"The train **exceeds** the speed limit by up to {over:.2f} m/s at km "
        f"{m['speed_over_limit_front_at_km']:.2f}: a failure of the controller or the reference."
    )


def _shortfall_rows(classes: dict[str, dict[str, Any]]) -> str:
    """The rows of the shortfall table, one per gradient class."""
    return "\n".join(
        f"| {label} | {_pct(c['time_share'])} | {_pct(c['at_traction_limit_share'])} | {_pct(c['braking_share'])} "
        f"| {_f(c['mean_shortfall_mps'], '.2f')} | {_f(c['max_shortfall_mps'], '.2f')} |"
        for label, c in classes.items()
    )


def _scenario_fields(m: dict[str, Any], run: LineRun) -> dict[str, Any]:
    """Fields of the report's scenario and summary sections, in display units."""
    train, route = run.model.train, run.model.route
    cp = m["coupler"]
    return {
        "route_km": route.length_m / 1e3,
        "stops": len(route.stops_m),
        "gradient_min_permil": m["gradient_min"] * 1e3,
        "gradient_max_permil": m["gradient_max"] * 1e3,
        "speed_limits_kmh": ", ".join(
            str(v) for v in sorted({round(v * KMH) for _, v in route.speed_limits_mps})
        ),
        "speed_limit_changes": len(route.speed_limits_mps),
        "curvature_segments": len(route.curvatures),
        "train_mass_t": m["train_mass_kg"] / 1e3,
        "power_max_kW": train.power_max_W / 1e3 if train.power_max_W else None,
        "power_max_MW": train.power_max_W / 1e6 if train.power_max_W else None,
        "brake_max_kN": train.brake_max_force_N / 1e3,
        "limit_percent": 100 * run.reference.settings.limit_fraction,
        "reference_top_kmh": m["max_reference_speed_mps"] * KMH,
        "journey_min": m["journey_time_s"] / 60,
        "distance_km": m["distance_m"] / 1e3,
        "mean_speed_kmh": m["mean_speed_mps"] * KMH,
        "max_tension_kN": cp.get("max_tension_N", 0) / 1e3,
        "max_tension_coupler": cp.get("max_tension_coupler", "–"),
        "max_tension_at_km": cp.get("max_tension_at_km"),
        "max_compression_kN": cp.get("max_compression_N", 0) / 1e3,
        "max_compression_coupler": cp.get("max_compression_coupler", "–"),
        "max_compression_at_km": cp.get("max_compression_at_km"),
        "first_coupler": cp.get("first_coupler", "–"),
        "first_coupler_max_kN": cp.get("first_coupler_max_N", 0) / 1e3,
        "first_coupler_min_kN": cp.get("first_coupler_min_N", 0) / 1e3,
        "max_speed_kmh": m["max_speed_mps"] * KMH,
        "max_speed_limit_kmh": m["max_speed_limit_mps"] * KMH,
        "over": m["speed_over_limit_front_max_mps"],
        "over_kmh": m["speed_over_limit_front_max_mps"] * KMH,
        "max_brake_kN": m["max_brake_force_N"] / 1e3,
        "brake_limit_kN": m["brake_max_force_N"] / 1e3,
    }


def _following_fields(m: dict[str, Any]) -> dict[str, Any]:
    """Fields of the sections on following the reference and on energy, in display units."""
    bal = m["balancing_speed_mps"]
    lost = m["journey_time_s"] - (m["reference_journey_time_s"] or float("nan"))
    return {
        "min_cruising_reference_kmh": m["min_cruising_reference_mps"] * KMH,
        "shortfall_at_limit_mean_kmh": (m["shortfall_at_limit_mean_mps"] or 0) * KMH,
        "balancing_speed_level_kmh": None if bal["level"] is None else bal["level"] * KMH,
        "min_cruising_speed_kmh": (m["min_cruising_speed_mps"] or 0) * KMH,
        "lost": lost,
        "lost_percent": 100 * lost / m["journey_time_s"],
        "altitude_drop_m": m["altitude_start_m"] - m["altitude_end_m"],
    }


def _gain_fields(m: dict[str, Any], train: Train, per_volt: float) -> dict[str, Any]:
    """Fields of the section on the choice of gain: the loop's offset at two gains."""
    loco = train.motors[0] if train.motors else None
    emf_per_mps = (
        loco.back_emf_V_per_rad_per_s * loco.gear_ratio / (0.5 * loco.wheel_diameter_m)
        if loco
        else float("nan")
    )
    k = m["gain_V_per_mps"]
    return {
        "emf_per_mps": emf_per_mps,
        "offset_at_k100_mps": emf_per_mps * 100 / KMH / 100,
        "offset_at_k100_percent": 100 * emf_per_mps / 100,
        "offset_at_k1000_mps": emf_per_mps * 100 / KMH / 1000,
        "offset_at_k1000_percent": 100 * emf_per_mps / 1000,
        "full_brake_overspeed_mps": train.brake_max_force_N / (per_volt * k),
    }


def _render(m: dict[str, Any], gains: list[dict[str, Any]], run: LineRun, args: dict[str, Any],
            figures: list[Path], files: list[str]) -> str:  # fmt: skip
    """The report: the ``line_report.md`` template filled in from the metrics."""
    train = run.model.train
    per_volt = traction_coefficients(train)[0] if train.motors else float("nan")
    classes = m["shortfall_by_gradient"]
    texts = {
        "limit_sentence": _limit_sentence(m),
        "balancing_speeds": _balancing_speeds(m["balancing_speed_mps"]),
        "climb_paragraph": _climb_paragraph(m),
        "shortfall_rows": _shortfall_rows(classes),
        "energy_rows": "\n".join(
            f"| {name} | {value:.1f} |" for name, value in m["energy_balance_kWh"].items()
        ),
        "coupler_paragraph": _coupler_paragraph(m, per_volt),
        "gain_table": _gain_note(gains, m["gain_V_per_mps"]),
        "figure_list": "\n".join(f"![{p.stem}]({p.name})\n" for p in figures),
        "file_list": "\n".join(f"* `{name}`" for name in files),
    }
    inputs = {
        "m": m,
        "args": args,
        "train": train,
        "route": run.model.route,
        "k": m["gain_V_per_mps"],
        "per_volt": per_volt,
        "time_share": m["time_share"],
        "climb": classes["climb (> +2 permil)"],
        "level": classes["level (within 2 permil)"],
        "descent": classes["descent (< -2 permil)"],
    }
    fields = (
        inputs | texts | _scenario_fields(m, run) | _following_fields(m) | _gain_fields(m, train, per_volt)
    )
    return render_template("line_report.md", fields)


def write_line_report(
    route: str = "ttobench:CH_StGallen_Wil",
    train: str = "class232_freight",
    wagons: int | None = 40,
    load: str = "loaded",
    fidelity: str = "vehicle",
    out: Path = Path("results/CH_StGallen_Wil"),
    *,
    gain_V_per_mps: float = DEFAULT_GAIN_V_PER_MPS,
    gain_study: Sequence[float] | None = GAIN_STUDY,
    dt_s: float | None = None,
) -> list[Path]:
    """Run feedback IS on a line and write the report, figures, CSV and summary JSON.

    Parameters
    ----------
    route, train, wagons, load, fidelity
        The scenario, as for ``railocp feedback`` (``load_consist``).
    out
        Directory of the files (created).
    gain_V_per_mps
        Gain K of the main run.
    gain_study
        Further gains to compare in the report (``None``: none); the main gain is added.
    dt_s
        Output interval of the main run (``None``: the default, 1 s on full-scale lines).

    Returns
    -------
    list of Path
        The files written: ``report.md`` first, then the figures, the CSV and the JSON.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"{out} exists and is not a directory")
    main = run_line(route, train, wagons, load, fidelity, gain_V_per_mps, dt_s=dt_s)
    log.info("feedback IS on %s: %.1f s journey, %.2f s simulation", route, main.solution.journey_time_s,
             main.simulation_time_s)  # fmt: skip
    metrics = line_metrics(main)
    gains = sorted({*(gain_study or ()), gain_V_per_mps})
    study = _gain_study(main.model, gains, main)
    figs = _figures(main, out)
    frame = solution_frame(main.solution)
    args = {"route": route, "train": train, "wagons": wagons, "load": load, "fidelity": fidelity}
    files = ["report.md", *(p.name for _, p in figs), "feedback.csv", "summary.json"]
    text = _render(metrics, study, main, args, [p for _, p in figs], files)
    data = {
        "scenario": args | {"gain_V_per_mps": gain_V_per_mps, "reference": "auto"},
        "metrics": metrics,
        "gain_study": study,
        "feedback_summary": summary(main.solution),
    }

    from rail_ocp.reports.plots import save_figure

    written = [write_atomic(out / "report.md", lambda tmp: tmp.write_text(text, encoding="utf-8"))]
    written += [save_figure(fig, path) for fig, path in figs]
    written.append(write_csv(frame, out / "feedback.csv"))
    written.append(write_json(data, out / "summary.json"))
    return written
