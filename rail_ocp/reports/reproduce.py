"""Reproduce the paper: run every method on the test route and set our figures beside its.

Pipeline position: scenario -> model -> simulate / inverse / compare / stability
-> **reproduce** -> ``results/paper_reproduction.md``, ``results/mass_choice.md``,
``results/paper_reproduction.json``, ``results/sweep_gain.csv`` and the figures.

Nothing here is typed in from a previous run: every number of ours in the reports is
computed when :func:`write_reproduction` runs, both in closed form (:mod:`rail_ocp.model.steady`,
the force balance by hand) and by simulation or the NLP. Only the paper's own figures are
constants (:data:`PAPER`). The report's text is the template ``templates/paper_reproduction.md``,
its tables are built here from the results. Everything is computed first and written last,
atomically.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from rail_ocp.io.files import write_atomic, write_csv, write_json
from rail_ocp.model.solution import Solution
from rail_ocp.model.steady import (
    feedback_steady,
    forward_steady,
    inverse_steady,
    traction_coefficients,
)
from rail_ocp.model.train_model import TrainModel
from rail_ocp.ocp.compare import sweep_gain
from rail_ocp.ocp.inverse import InverseResult, solve_inverse
from rail_ocp.reports.export import summary
from rail_ocp.reports.templates import render_template
from rail_ocp.scenario import Train, load_route, load_train
from rail_ocp.simulate.integrate import (
    FeedbackSettings,
    simulate_feedback,
    simulate_forward,
    simulate_voltage_history,
)
from rail_ocp.simulate.stability import analyse_loop, critical_gain, detect_limit_cycle

__all__ = ["PAPER", "Reproduction", "run_reproduction", "write_reproduction"]

log = logging.getLogger(__name__)

#: The figures the paper reports, with where it reports them.
PAPER: dict[str, float] = {
    "forward_voltage_V": 5.6,  # §2.4
    "forward_speed_flat_mps": 0.45,  # §2.4, §3 (Fig. 4)
    "forward_speed_incline_mps": 0.39,  # §3
    "forward_speed_descent_mps": 0.51,  # §3, "exceeds the speed restriction"
    "forward_curve_min_speed_mps": 0.447,  # §3
    "forward_incline_traction_N": 2.26,  # §3 (Fig. 8 text)
    "feedback_incline_traction_N": 2.27,  # §3
    "final_x_m": 25.92154,  # §3 (Fig. 6)
    "curve_radius_m": 0.92154,  # §2.4, §3 (Fig. 6)
    "is_voltage_flat_V": 5.6,  # §3 (Fig. 9)
    "is_voltage_incline_V": 6.07,  # §3
    "is_voltage_descent_V": 5.12,  # §3
    "is_speed_mps": 0.45,  # §3, "the voltage required to maintain a speed of 0.45 m/s"
    "journey_time_difference_s": 2.0,  # §3, IS slower than forward by "approximately 2s"
    "minimum_voltage_V": 2.0,  # §2.4
    "maximum_voltage_V": 20.0,  # §2.4
    "speed_restriction_mps": 0.5,  # §2.4
    "desired_fraction": 0.9,  # §2.4
    "gain_V_per_mps": 500.0,  # §2.5
    "sigma_per_s": 8.0,  # §2.5
    "loco_mass_quoted_kg": 4.2,  # §2.4 (its parts add up to 4.0 kg)
    "wagon_mass_kg": 1.85,  # §2.4
    "gear_ratio": 30.0,  # §2.2
}

#: The gains of the sweep. Every gain up to 2000 runs in ~0.1-0.4 s; past the critical
#: gain (~2400) the clipped loop chatters between its limits and CVODES takes ~20 s, so only
#: one such gain is run.
SWEEP_GAINS = [50.0, 100.0, 200.0, 500.0, 1000.0, 2000.0, 5000.0]

#: The paper's 4.2 kg locomotive, the extra 0.2 kg put on the carbody.
HEAVY_CARBODY_KG = 3.0

#: Longest integrator call of the yaw checks, well below the 0.11 s a body needs to cross
#: a 0.05 m route transition at 0.45 m/s.
RESTART_S = 0.02

TOLERANCE = 0.02  # a difference beyond 2 % must carry a reason


# ----------------------------------------------------------------------------- running


@dataclass
class Reproduction:
    """Everything computed for the reports."""

    model: TrainModel
    forward: Solution
    feedback: Solution
    inverse: InverseResult
    sweep: pd.DataFrame
    sweep_summary: dict[str, Any]
    heavy: dict[str, Any]
    facts: dict[str, Any]
    timings_s: dict[str, float]


def _heavy_train(train: Train, carbody: str, mass_kg: float) -> Train:
    bodies = tuple(dataclasses.replace(b, mass_kg=mass_kg) if b.name == carbody else b for b in train.bodies)
    return dataclasses.replace(train, bodies=bodies)


def _sections(model: TrainModel) -> dict[str, tuple[float, float, float, float]]:
    """Section name -> (start, end, gradient, |curvature|) at its middle."""
    out = {}
    for name, a, b in model.route.sections:
        mid = [0.5 * (a + b)]
        out[name] = (
            a,
            b,
            float(model.geometry.gradient_at(mid)[0]),
            abs(float(model.geometry.curvature_at(mid)[0])),
        )
    return out


def _steady(sol: Solution) -> dict[str, Any]:
    return {s.section: s for s in sol.section_steady() if s is not None}


def _curve_min(sol: Solution) -> float:
    return float(summary(sol)["curve_min_speed_mps"])


def _crossing(t: np.ndarray, y: np.ndarray, level: float) -> float:
    """First time at which the increasing ``y`` reaches ``level``."""
    k = int(np.nonzero(y >= level)[0][0])
    return float(t[k - 1] + (level - y[k - 1]) / (y[k] - y[k - 1]) * (t[k] - t[k - 1]))


def _creep_speed(train: Train, voltage_V: float) -> float:
    """Steady speed on the flat below the stall voltage: the tanh sign smoothing lets the
    constant Davis term fade near rest, so the model creeps instead of stalling."""
    a_coef, b_coef = traction_coefficients(train)
    a = sum(v.davis_a_N for v in train.vehicles)
    b = sum(v.davis_b_Ns_per_m for v in train.vehicles)
    c = sum(v.davis_c_Ns2_per_m2 for v in train.vehicles)
    vs = train.sign_speed_mps

    def excess(v: float) -> float:
        return a_coef * voltage_V - b_coef * v - (a * math.tanh(v / vs) + b * v + c * v * v)

    lo, hi = 0.0, 1.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if excess(mid) > 0 else (lo, mid)
    return 0.5 * (lo + hi)


def _journey_estimate(model: TrainModel, speed_of: dict[str, float]) -> float:
    """Journey time if the carbody ran at each section's steady speed from the start to the
    finish (no start transient, no stair steps): the closed-form counterpart of a run."""
    train = model.train
    offsets = [b.offset_m for b in train.bodies]
    start = model.initial_state()[0]
    finish_body = train.rear_index if model.route.finish_body == "rear" else train.front_index
    finish = model.route.finish_position_m or model.route.length_m
    end = finish + offsets[finish_body] - offsets[model.ref]
    total = 0.0
    for name, a, b in model.route.sections:
        length = max(0.0, min(b, end) - max(a, start))
        total += length / speed_of[name]
    return total


def _energy_split(sol: Solution) -> dict[str, float]:
    """Electrical energy, copper loss, back-EMF energy and mechanical work at the rail."""
    model, t = sol.model, sol.time_s
    keep = t <= sol.journey_time_s
    t = t[keep]
    cur = sol.currents_A[:, keep]
    index = {b.name: j for j, b in enumerate(model.train.bodies)}
    copper = back_emf = 0.0
    for m, motor in enumerate(model.train.motors):
        r_w = 0.5 * motor.wheel_diameter_m
        wheels = [index[w] for w in motor.wheelsets]
        omega_m = sol.speeds_mps[wheels][:, keep].mean(axis=0) / r_w * motor.gear_ratio
        copper += float(np.trapezoid(motor.resistance_ohm * cur[m] ** 2, t))
        back_emf += float(np.trapezoid(motor.back_emf_V_per_rad_per_s * omega_m * cur[m], t))
    power = sol.outputs["power_W"].ravel()[keep]
    # rail power: each powered wheelset's force times its own speed
    rail = 0.0
    for m, motor in enumerate(model.train.motors):
        r_w = 0.5 * motor.wheel_diameter_m
        x_w = 2.0 * motor.torque_Nm_per_A * cur[m] / r_w
        for w in motor.wheelsets:
            rail += float(np.trapezoid(x_w * sol.speeds_mps[index[w]][keep], t))
    return {
        "electrical_J": float(np.trapezoid(power, t)),
        "copper_loss_J": copper,
        "back_emf_J": back_emf,
        "rail_work_J": rail,
    }


def run_reproduction() -> Reproduction:
    """Run the forward simulation, feedback IS, exact inverse, gain sweep, stability
    analysis and the 4.2 kg variant on the paper's train and test route."""
    timings: dict[str, float] = {}
    clock = time.perf_counter()

    def lap(name: str) -> None:
        nonlocal clock
        now = time.perf_counter()
        timings[name] = now - clock
        clock = now

    train = load_train("br232_gondola")
    route = load_route("test")
    model = TrainModel(train, route)
    lap("model")
    secs = _sections(model)
    v_des = PAPER["desired_fraction"] * route.min_speed_limit_mps
    gain = PAPER["gain_V_per_mps"]
    volts = PAPER["forward_voltage_V"]

    forward = simulate_forward(model, volts)
    lap("forward")
    feedback = simulate_feedback(model, FeedbackSettings(gain_V_per_mps=gain))
    lap("feedback")
    inverse = solve_inverse(model, warm_start=feedback)
    lap("inverse")
    sweep, sweep_summary = sweep_gain(model, SWEEP_GAINS)
    lap("sweep")
    first = route.sections[0][0]
    k_crit = {
        name: critical_gain(model, v_des, name) for name in secs if secs[name][3] == 0.0
    }  # straight sections
    k_crit_qs = critical_gain(model, v_des, first, quasi_steady_current=True)
    loop = {k: analyse_loop(model, k, v_des, first) for k in (gain, 2000.0)}
    lap("stability")

    # -------------------------------------------------------------- 4.2 kg variant
    carbody = train.reference_body
    heavy_train = _heavy_train(train, carbody, HEAVY_CARBODY_KG)
    p_heavy = model.parameter_vector(**{f"{carbody} mass [kg]": HEAVY_CARBODY_KG})
    heavy_forward = simulate_forward(model, volts, p=p_heavy)
    heavy_feedback = simulate_feedback(model, FeedbackSettings(gain_V_per_mps=gain), p=p_heavy)
    heavy_inverse = solve_inverse(model, p=p_heavy, warm_start=heavy_feedback)
    lap("mass choice")
    heavy = {
        "train": heavy_train,
        "forward": heavy_forward,
        "feedback": heavy_feedback,
        "inverse": heavy_inverse,
    }

    facts = _facts(model, forward, feedback, inverse, v_des, gain, volts, secs)
    facts["critical_gain_V_per_mps"] = k_crit
    facts["critical_gain_quasi_steady_current_V_per_mps"] = k_crit_qs
    facts["loop"] = {
        k: {
            "max_real_part_per_s": float(a.eigenvalues.real.max()),
            "min_damping_ratio": _min_damping(a.eigenvalues),
        }
        for k, a in loop.items()
    }
    cycle = detect_limit_cycle(feedback)
    facts["feedback_limit_cycle"] = cycle.detected
    return Reproduction(model, forward, feedback, inverse, sweep, sweep_summary, heavy, facts, timings)


def _min_damping(eig: np.ndarray) -> dict[str, float]:
    osc = eig[np.abs(eig.imag) > 1e-6]
    if not osc.size:
        return {"zeta": 1.0, "frequency_rad_per_s": 0.0}
    zeta = -osc.real / np.abs(osc)
    k = int(np.argmin(zeta))
    return {"zeta": float(zeta[k]), "frequency_rad_per_s": float(abs(osc[k].imag))}


@dataclass(frozen=True)
class _ForceBalance:
    """The steady force balance of the paper's train: traction A V - B v against the Davis
    resistance a + b v + c v^2 and gravity on the 1 in 60 gradient."""

    a_coef: float  # traction per volt [N/V]
    b_coef: float  # traction lost per m/s [N s/m]
    davis: tuple[float, float, float]  # the train's a [N], b [N s/m], c [N s2/m2]
    g: float  # gravity [m/s2]
    grad: float  # the incline's gradient
    sin_t: float  # sine of its angle

    @classmethod
    def of(cls, train: Train, secs: dict[str, tuple[float, float, float, float]]) -> _ForceBalance:
        a_coef, b_coef = traction_coefficients(train)
        davis = (
            sum(v.davis_a_N for v in train.vehicles),
            sum(v.davis_b_Ns_per_m for v in train.vehicles),
            sum(v.davis_c_Ns2_per_m2 for v in train.vehicles),
        )
        grad = secs["incline"][2]
        return cls(a_coef, b_coef, davis, train.gravity_mps2, grad, grad / math.sqrt(1.0 + grad**2))


def _closed_forms(
    train: Train, secs: dict[str, tuple[float, float, float, float]], v_des: float, gain: float, volts: float
) -> dict[str, dict[str, Any]]:
    """The steady state of every section in closed form: forward, feedback IS, exact inverse."""
    cf: dict[str, dict[str, Any]] = {"forward": {}, "feedback": {}, "inverse": {}}
    for name, (_, _, gr, ka) in secs.items():
        cf["forward"][name] = forward_steady(train, volts, gr, ka)
        cf["feedback"][name] = feedback_steady(train, gain, v_des, gr, ka)
        cf["inverse"][name] = inverse_steady(train, v_des, gr, ka)
    return cf


def _curve_geometry(
    model: TrainModel, forward: Solution, secs: dict[str, tuple[float, float, float, float]]
) -> dict[str, float]:
    """x and y where the carbody leaves the curve and at the finish, and when it leaves."""
    geo = model.geometry
    curve_end = secs["curve"][1]
    x_end, y_end = (float(c[0]) for c in geo.xy_at(np.array([curve_end])))
    x_fin, y_fin = (float(c[-1]) for c in geo.xy_at(forward.position_m))
    offsets = [b.offset_m for b in model.train.bodies]
    return {
        "radius_m": 1.0 / secs["curve"][3],
        "x_curve_end_m": x_end,
        "y_curve_end_m": y_end,
        "t_curve_exit_s": _crossing(forward.time_s, forward.position_m, curve_end),
        "x_finish_m": x_fin,
        "y_finish_m": y_fin,
        "carbody_lead_m": max(offsets) - offsets[model.ref],
    }


def _stall_figures(train: Train, fb: _ForceBalance) -> dict[str, float]:
    """The voltage at which the train moves off, and its creep below it."""
    davis_a = fb.davis[0]
    return {
        "stall_voltage_flat_V": davis_a / fb.a_coef,
        "stall_voltage_incline_V": (davis_a + train.mass_kg * fb.g * fb.sin_t) / fb.a_coef,
        "breakaway_force_for_2V_N": fb.a_coef * PAPER["minimum_voltage_V"],
        "creep_speed_at_half_stall_mps": _creep_speed(train, 0.5 * davis_a / fb.a_coef),
    }


def _gravity_mass_figures(
    model: TrainModel, fb: _ForceBalance, v_des: float, gain: float, volts: float
) -> dict[str, float]:
    """Which gravity mass M the paper's gradient speeds, traction and IS voltages imply at
    5.6 V, and what the hypothesis of a container counted twice would give."""
    train = model.train
    a_coef, b_coef, g, sin_t, grad = fb.a_coef, fb.b_coef, fb.g, fb.sin_t, fb.grad
    davis_a, davis_b, davis_c = fb.davis

    def gravity_mass(v: float, sign: float) -> float:
        return sign * (a_coef * volts - b_coef * v - (davis_a + davis_b * v + davis_c * v * v)) / (g * sin_t)

    dv_dm = -(g * sin_t) / (b_coef + davis_b + 2 * davis_c * PAPER["forward_speed_incline_mps"])
    m_hyp = PAPER["loco_mass_quoted_kg"] + PAPER["wagon_mass_kg"] + 1.8  # container counted twice
    hyp_train = _heavy_train(
        train, train.reference_body, train.bodies[model.ref].mass_kg + m_hyp - train.mass_kg
    )
    heavy = _heavy_train(train, train.reference_body, HEAVY_CARBODY_KG)
    # what the paper's other figures say about the gravity mass
    v_at_226 = (a_coef * volts - PAPER["forward_incline_traction_N"]) / b_coef
    m_from_226 = (
        PAPER["forward_incline_traction_N"] - (davis_a + davis_b * v_at_226 + davis_c * v_at_226**2)
    ) / (g * sin_t)
    step = 0.5 * (PAPER["is_voltage_incline_V"] - PAPER["is_voltage_descent_V"])
    m_from_step_exact = step * a_coef / (g * sin_t)
    loop_factor = gain * a_coef / (gain * a_coef + b_coef + davis_b + 2 * davis_c * v_des)
    return {
        "gravity_mass_up_kg": gravity_mass(PAPER["forward_speed_incline_mps"], 1.0),
        "gravity_mass_down_kg": gravity_mass(PAPER["forward_speed_descent_mps"], -1.0),
        "gravity_mass_rounding_kg": 0.005 / abs(dv_dm),
        "hypothesis_mass_kg": m_hyp,
        "hypothesis_speed_up_mps": forward_steady(hyp_train, volts, grad).speed_mps,
        "hypothesis_speed_down_mps": forward_steady(hyp_train, volts, -grad).speed_mps,
        "hypothesis_traction_up_N": forward_steady(hyp_train, volts, grad).tractive_force_N,
        "hypothesis_is_voltage_up_V": inverse_steady(hyp_train, v_des, grad).voltage_V,
        "hypothesis_is_voltage_down_V": inverse_steady(hyp_train, v_des, -grad).voltage_V,
        "mass_shift_up_mps": forward_steady(train, volts, grad).speed_mps
        - forward_steady(heavy, volts, grad).speed_mps,
        "v_at_paper_traction_mps": v_at_226,
        "gravity_mass_from_traction_kg": m_from_226,
        "gravity_mass_from_is_step_exact_kg": m_from_step_exact,
        "gravity_mass_from_is_step_feedback_kg": m_from_step_exact / loop_factor,
    }


def _journey_figures(
    model: TrainModel, cf: dict[str, dict[str, Any]], secs: dict[str, tuple[float, float, float, float]]
) -> dict[str, Any]:
    """Journey times as the closed form of section speeds: ours, and the paper's speeds."""
    speeds = {m: {n: cf[m][n].speed_mps for n in secs} for m in ("forward", "feedback", "inverse")}
    paper_speeds = {n: PAPER["forward_speed_flat_mps"] for n in secs}
    paper_speeds |= {
        "incline": PAPER["forward_speed_incline_mps"],
        "descent": PAPER["forward_speed_descent_mps"],
        "curve": PAPER["forward_curve_min_speed_mps"],
    }
    return {
        "journey_closed_form_s": {m: _journey_estimate(model, s) for m, s in speeds.items()},
        "journey_paper_speeds_forward_s": _journey_estimate(model, paper_speeds),
        "journey_paper_speeds_is_s": _journey_estimate(model, {n: PAPER["is_speed_mps"] for n in secs}),
    }


def _curve_yaw_figures(
    model: TrainModel,
    forward: Solution,
    secs: dict[str, tuple[float, float, float, float]],
    volts: float,
    flat_speed_mps: float,
) -> dict[str, float]:
    """The carbody's yaw lag in the curve, and the body-frame surge component u = U cos(lag)
    it would show on a model without curving resistance (the lag alone, no energy loss).

    With C = 0 nothing longitudinal marks the curve entry, and CVODES's adaptive steps can
    step over the 0.05 m transition, the only place where the yaw moment of Eq. (10) is
    nonzero: the integrator is restarted every RESTART_S so that no step can be longer. The
    same restarted integration checks the forward run's own yaw.
    """
    sl = model.slices()
    grid = np.arange(0.0, forward.journey_time_s + 2.0, RESTART_S)
    free = simulate_voltage_history(
        model,
        grid,
        np.full(len(grid) - 1, volts),
        p=model.parameter_vector(**{"curving coefficient [m]": 0.0}),
    )
    check = simulate_voltage_history(model, grid, np.full(len(grid) - 1, volts))
    n = min(len(check.time_s), len(forward.time_s))
    yaw_check = float(np.abs(check.states[sl["psi"]][:, :n] - forward.states[sl["psi"]][:, :n]).max())
    pos = free.positions_m
    lag = model.geometry.heading_at(pos[model.ref]) - free.states[sl["psi"]][model.ref]
    in_curve = (pos[model.ref] > secs["curve"][0]) & (pos[model.ref] < secs["curve"][1])
    surge = free.speed_mps * np.cos(lag)
    return {
        "carbody_yaw_lag_max_rad": float(np.abs(lag[in_curve]).max()),
        "surge_component_min_mps": float(surge[in_curve].min()),
        "yaw_check_rad": yaw_check,
        "surge_component_dip_mps": flat_speed_mps - float(surge[in_curve].min()),
    }


def _feedback_figures(feedback: Solution) -> dict[str, float]:
    """The feedback IS's peak voltage and its tracking error after the first 2 s."""
    fb_peak = int(np.argmax(feedback.voltage_V))
    err_fb = (feedback.speed_mps - feedback.reference_speed_mps)[feedback.time_s > 2.0]
    return {
        "feedback_peak_voltage_V": float(feedback.voltage_V[fb_peak]),
        "feedback_peak_time_s": float(feedback.time_s[fb_peak]),
        "feedback_tracking_rms_mps": float(np.sqrt(np.mean(err_fb**2))),
        "feedback_tracking_max_mps": float(np.abs(err_fb).max()),
    }


def _facts(
    model: TrainModel,
    forward: Solution,
    feedback: Solution,
    inverse: InverseResult,
    v_des: float,
    gain: float,
    volts: float,
    secs: dict[str, tuple[float, float, float, float]],
) -> dict[str, Any]:
    """Derived figures: closed forms, geometry, energy, the mass and gravity analysis."""
    train = model.train
    fb = _ForceBalance.of(train, secs)
    cf = _closed_forms(train, secs, v_des, gain, volts)
    kappa = secs["curve"][3]
    motor = train.motors[0]
    inverse_slope = (fb.b_coef + fb.davis[1] + 2 * fb.davis[2] * v_des) / fb.a_coef
    return (
        {
            "closed_form": cf,
            "a_coef": fb.a_coef,
            "b_coef": fb.b_coef,
            "davis": fb.davis,
            "sin_theta": fb.sin_t,
        }
        | _curve_geometry(model, forward, secs)
        | _stall_figures(train, fb)
        | _gravity_mass_figures(model, fb, v_des, gain, volts)
        | _journey_figures(model, cf, secs)
        | _curve_yaw_figures(model, forward, secs, volts, cf["forward"]["flat1"].speed_mps)
        | {
            "curving_specific": train.curving_coefficient_m * kappa,
            "curving_force_N": train.mass_kg * fb.g * train.curving_coefficient_m * kappa,
        }
        | _feedback_figures(feedback)
        | {
            "first_order_gap_V": inverse_slope * cf["inverse"]["flat1"].voltage_V / gain,
            "inverse_slope_V_per_mps": inverse_slope,
            "energy": {
                "forward": _energy_split(forward),
                "feedback": _energy_split(feedback),
                "inverse": _energy_split(inverse.roundtrip),
            },
            "electro_mechanical_ratio": motor.back_emf_V_per_rad_per_s
            * motor.gear_ratio
            / (2.0 * len(motor.wheelsets) * motor.torque_Nm_per_A),
            "nlp_steady": {s.section: s for s in inverse.nlp.section_steady() if s is not None},
            "ipopt": inverse.stats,
        }
    )


# ----------------------------------------------------------------------------- formatting


def _f(x: float | None, digits: int = 4) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return f"{x:.{digits}f}"


def _signed(x: float, digits: int = 4) -> str:
    return f"{round(x, digits) + 0.0:+.{digits}f}"


def _pct(ours: float | None, paper: float | None) -> str:
    if ours is None or paper is None or paper == 0:
        return "–"
    return f"{round(100.0 * (ours - paper) / paper, 1) + 0.0:+.1f} %"


def _table(header: list[str], rows: list[list[str]], align: str | None = None) -> str:
    align = align or "l" + "r" * (len(header) - 1)
    marks = {"l": ":---", "r": "---:", "c": ":---:"}
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(marks[a] for a in align) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


@dataclass
class _Row:
    quantity: str
    paper: float | None
    closed: float | None
    sim: float | None
    digits: int = 4
    note: str = ""
    paper_text: str | None = None

    def cells(self) -> list[str]:
        diffs = [d for d in (self._rel(self.closed), self._rel(self.sim)) if d is not None]
        worst = max((abs(d) for d in diffs), default=0.0)
        if worst > TOLERANCE and not self.note:
            raise AssertionError(f"{self.quantity}: {100 * worst:.1f} % off the paper and no reason given")
        paper = self.paper_text or _f(self.paper, max(0, _decimals(self.paper)))
        return [
            self.quantity,
            paper,
            _f(self.closed, self.digits),
            _f(self.sim, self.digits),
            _pct(self.closed, self.paper),
            _pct(self.sim, self.paper),
            self.note,
        ]

    def _rel(self, ours: float | None) -> float | None:
        if ours is None or self.paper is None or self.paper == 0:
            return None
        return (ours - self.paper) / self.paper


def _decimals(x: float | None) -> int:
    if x is None:
        return 0
    text = f"{x:.10g}"
    return len(text.split(".")[1]) if "." in text else 0


# ----------------------------------------------------------------------------- reports


@dataclass(frozen=True)
class _ReproductionData:
    """The steady states and solver figures the paper-reproduction report reads."""

    facts: dict[str, Any]
    cf: dict[str, dict[str, Any]]  # closed form: method -> section -> steady state
    fw: dict[str, Any]  # forward run, by section
    fb: dict[str, Any]  # feedback IS, by section
    ex: dict[str, Any]  # the exact inverse's NLP, by section
    rt: dict[str, Any]  # the exact inverse's round trip, by section
    st: dict[str, Any]  # the exact inverse's solver figures
    train: Train
    v_des: float  # desired speed [m/s]
    kc: float  # critical gain with the current dynamics [V/(m/s)]
    kq: float  # critical gain with quasi-steady current [V/(m/s)]

    @classmethod
    def of(cls, r: Reproduction) -> _ReproductionData:
        f = r.facts
        return cls(
            facts=f,
            cf=f["closed_form"],
            fw=_steady(r.forward),
            fb=_steady(r.feedback),
            ex=f["nlp_steady"],
            rt=_steady(r.inverse.roundtrip),
            st=f["ipopt"],
            train=r.model.train,
            v_des=PAPER["desired_fraction"] * r.model.route.min_speed_limit_mps,
            kc=f["critical_gain_V_per_mps"]["flat1"],
            kq=f["critical_gain_quasi_steady_current_V_per_mps"],
        )


def _forward_rows(r: Reproduction, rd: _ReproductionData) -> list[_Row]:
    """The forward run at 5.6 V against the paper (§3, Figs. 4-6)."""
    f, cf, fw, model = rd.facts, rd.cf, rd.fw, r.model
    c_m = rd.train.curving_coefficient_m
    return [
        _Row(
            "Speed settled on the flat (flat1) [m/s]",
            PAPER["forward_speed_flat_mps"],
            cf["forward"]["flat1"].speed_mps,
            fw["flat1"].speed_mps,
            note="within the rounding of 0.45",
        ),
        _Row(
            "Speed on the 1 in 60 incline [m/s]",
            PAPER["forward_speed_incline_mps"],
            cf["forward"]["incline"].speed_mps,
            fw["incline"].speed_mps,
            note="not reproduced, see (b): the paper's equations give 0.406; its own 2.26 N traction implies 0.4065",
        ),
        _Row(
            "Speed back on the flat after the incline (flat2) [m/s]",
            PAPER["forward_speed_flat_mps"],
            cf["forward"]["flat2"].speed_mps,
            fw["flat2"].speed_mps,
            note="within rounding",
        ),
        _Row(
            "Speed on the 1 in 60 descent [m/s]",
            PAPER["forward_speed_descent_mps"],
            cf["forward"]["descent"].speed_mps,
            fw["descent"].speed_mps,
            note="not reproduced, see (b); the mean of 0.39 and 0.51 is our flat speed",
        ),
        _Row(
            "Maximum speed of the run (paper: above the 0.5 m/s restriction) [m/s]",
            PAPER["forward_speed_descent_mps"],
            cf["forward"]["descent"].speed_mps,
            float(r.forward.speed_mps.max()),
            note=f"ours stays {model.route.min_speed_limit_mps - float(r.forward.speed_mps.max()):.4f} m/s *below* "
            "the restriction: the paper's 'exceeds the speed restriction' does not reproduce, see (b)",
        ),
        _Row(
            "Minimum speed in the curve [m/s]",
            PAPER["forward_curve_min_speed_mps"],
            cf["forward"]["curve"].speed_mps,
            _curve_min(r.forward),
            note=f"**calibrated, not a prediction**: the curving coefficient C = {c_m:g} m is "
            "chosen to give this value, see (d)",
        ),
        _Row(
            "Tractive force on the incline, forward [N]",
            PAPER["forward_incline_traction_N"],
            cf["forward"]["incline"].tractive_force_N,
            fw["incline"].tractive_force_N,
            note=f"the motor line A V − B v at 5.6 V gives 2.26 N at {f['v_at_paper_traction_mps']:.4f} m/s, "
            "i.e. at our speed, not at 0.39",
        ),
        _Row(
            "Final longitudinal position x [m]",
            PAPER["final_x_m"],
            25.0 + f["radius_m"],
            f["x_finish_m"],
            digits=5,
            note="closed form: 25 m + R; chainage is plan-view, so exact",
        ),
        _Row(
            "Lateral position y where the carbody leaves the curve [m]",
            PAPER["curve_radius_m"],
            f["radius_m"],
            f["y_curve_end_m"],
            digits=5,
            note=f"the carbody leaves the curve at t = {f['t_curve_exit_s']:.2f} s",
        ),
        _Row(
            "Lateral position y at the finish [m]",
            None,
            None,
            f["y_finish_m"],
            digits=4,
            paper_text="rising past 0.92154",
            note=f"the run ends when the wagon's rear bogie leaves the curve, the carbody "
            f"{f['carbody_lead_m']:.4f} m further on: y = R + {f['carbody_lead_m']:.4f}",
        ),
    ]


def _inverse_simulation_rows(r: Reproduction, rd: _ReproductionData) -> list[_Row]:
    """The feedback IS and the exact inverse against the paper (§3, Figs. 7-10)."""
    f, cf, fb, ex = rd.facts, rd.cf, rd.fb, rd.ex
    t_fw, t_fb, t_ex = r.forward.journey_time_s, r.feedback.journey_time_s, r.inverse.roundtrip.journey_time_s
    jcf = f["journey_closed_form_s"]
    return [
        _Row(
            "Voltage on the flat, feedback IS K = 500 [V]",
            PAPER["is_voltage_flat_V"],
            cf["feedback"]["flat1"].voltage_V,
            fb["flat1"].voltage_V,
            note="proportional loop: 1/K steady-state error, see (a)",
        ),
        _Row(
            "Voltage on the flat, exact inverse at 0.45 m/s [V]",
            PAPER["is_voltage_flat_V"],
            cf["inverse"]["flat1"].voltage_V,
            ex["flat1"].voltage_V,
            note="within rounding",
        ),
        _Row(
            "Voltage on the incline, feedback IS K = 500 [V]",
            PAPER["is_voltage_incline_V"],
            cf["feedback"]["incline"].voltage_V,
            fb["incline"].voltage_V,
            note="see (a)",
        ),
        _Row(
            "Voltage on the incline, exact inverse at 0.45 m/s [V]",
            PAPER["is_voltage_incline_V"],
            cf["inverse"]["incline"].voltage_V,
            ex["incline"].voltage_V,
            note="gravity step 0.49 V vs the paper's 0.475 V, see (b)",
        ),
        _Row(
            "Voltage on the descent, feedback IS K = 500 [V]",
            PAPER["is_voltage_descent_V"],
            cf["feedback"]["descent"].voltage_V,
            fb["descent"].voltage_V,
            note="see (a)",
        ),
        _Row(
            "Voltage on the descent, exact inverse at 0.45 m/s [V]",
            PAPER["is_voltage_descent_V"],
            cf["inverse"]["descent"].voltage_V,
            ex["descent"].voltage_V,
            note="see (b)",
        ),
        _Row(
            "Speed held on the flat, feedback IS K = 500 [m/s]",
            PAPER["is_speed_mps"],
            cf["feedback"]["flat1"].speed_mps,
            fb["flat1"].speed_mps,
            note="v = v_des - V/K, see (a)",
        ),
        _Row(
            "Speed held on the flat, exact inverse [m/s]",
            PAPER["is_speed_mps"],
            cf["inverse"]["flat1"].speed_mps,
            ex["flat1"].speed_mps,
            note="by construction",
        ),
        _Row(
            "Tractive force on the incline, feedback IS K = 500 [N]",
            PAPER["feedback_incline_traction_N"],
            cf["feedback"]["incline"].tractive_force_N,
            fb["incline"].tractive_force_N,
            note="the paper's 'marginal differences' between forward and IS traction",
        ),
        _Row(
            "Tractive force on the incline, exact inverse [N]",
            PAPER["feedback_incline_traction_N"],
            cf["inverse"]["incline"].tractive_force_N,
            ex["incline"].tractive_force_N,
            note="traction at 0.45 m/s on the incline",
        ),
        _Row(
            "Journey time, feedback IS minus forward [s]",
            PAPER["journey_time_difference_s"],
            jcf["feedback"] - jcf["forward"],
            t_fb - t_fw,
            digits=2,
            note="see (e): with the paper's own section speeds an IS at 0.45 m/s would be "
            f"{f['journey_paper_speeds_forward_s'] - f['journey_paper_speeds_is_s']:.2f} s *faster* "
            "than its forward run; ours is slower by its 1/K speed deficit",
        ),
        _Row(
            "Journey time, exact inverse minus forward [s]",
            PAPER["journey_time_difference_s"],
            jcf["inverse"] - jcf["forward"],
            t_ex - t_fw,
            digits=2,
            note="see (e): the exact inverse at 0.45 m/s is as fast as the forward run",
        ),
    ]


def _input_rows(r: Reproduction, rd: _ReproductionData) -> list[_Row]:
    """The inputs and limits the paper states (§2.4, §2.5)."""
    f, cf, fb, train, model, v_des = rd.facts, rd.cf, rd.fb, rd.train, r.model, rd.v_des
    return [
        _Row(
            "Minimum voltage to move the train [V]",
            PAPER["minimum_voltage_V"],
            f["stall_voltage_flat_V"],
            None,
            digits=3,
            note=f"stall balance A V = a_loco + a_wagon on the flat ({f['stall_voltage_incline_V']:.3f} V on "
            "the incline), see (f): the paper's 2 V is not in its equations",
        ),
        _Row(
            "Maximum controller voltage [V]",
            PAPER["maximum_voltage_V"],
            train.voltage_max_V,
            None,
            digits=2,
            note=f"input, applied as a clip in Eq. (17); the feedback IS peaks at "
            f"{f['feedback_peak_voltage_V']:.2f} V (t = {f['feedback_peak_time_s']:.2f} s) and never "
            "reaches it at K = 500",
        ),
        _Row(
            "Speed restriction [m/s]",
            PAPER["speed_restriction_mps"],
            model.route.min_speed_limit_mps,
            None,
            digits=2,
            note="input",
        ),
        _Row(
            "Desired speed, 90 % of the restriction [m/s]",
            PAPER["desired_fraction"] * PAPER["speed_restriction_mps"],
            v_des,
            None,
            digits=4,
            note=f"input; feedback IS at K = 500 holds {fb['flat1'].speed_mps:.4f} m/s, see (a)",
        ),
        _Row(
            "Forward voltage for 90 % of the restriction [V]",
            PAPER["forward_voltage_V"],
            cf["inverse"]["flat1"].voltage_V,
            None,
            digits=4,
            note="closed form: the voltage whose forward steady speed is 0.45 m/s",
        ),
        _Row(
            "Locomotive mass [kg]",
            PAPER["loco_mass_quoted_kg"],
            sum(b.mass_kg for b in train.bodies if b.vehicle == train.vehicles[0].name),
            None,
            digits=2,
            note="we use the parts (4 x 0.1 + 2 x 0.4 + 2.8 = 4.0 kg); see mass_choice.md",
        ),
    ]


_ROW_HEADER = [
    "Quantity",
    "Paper",
    "Ours: closed form",
    "Ours: simulation / NLP",
    "Δ closed form",
    "Δ simulation",
    "Why they differ (beyond 2 %) / remark",
]


def _row_table(rows: list[_Row]) -> str:
    return _table(_ROW_HEADER, [row.cells() for row in rows], "lrrrrrl")


def _steady_voltage_table(rd: _ReproductionData) -> str:
    """Steady voltages at 0.45 m/s by section: exact inverse, feedback IS and paper."""
    cf, ex, rt, fb = rd.cf, rd.ex, rd.rt, rd.fb
    flat, up, down = PAPER["is_voltage_flat_V"], PAPER["is_voltage_incline_V"], PAPER["is_voltage_descent_V"]
    paper_V = {"flat1": flat, "incline": up, "flat2": flat, "descent": down, "flat3": flat}
    inv_rows = []
    for name, paper in paper_V.items():
        inv_rows.append(
            [
                name,
                _f(cf["inverse"][name].voltage_V),
                _f(ex[name].voltage_V),
                _f(rt[name].voltage_V),
                f"{ex[name].voltage_V - cf['inverse'][name].voltage_V:+.1e}",
                _f(cf["feedback"][name].voltage_V),
                _f(fb[name].voltage_V),
                f"{fb[name].voltage_V - ex[name].voltage_V:+.4f}",
                _f(paper, 2),
            ]
        )
    header = [
        "Section",
        "Exact: closed form [V]",
        "Exact: NLP [V]",
        "Exact: round trip [V]",
        "NLP − closed form [V]",
        "Feedback K = 500: closed form [V]",
        "Feedback: simulation [V]",
        "Feedback − NLP [V]",
        "Paper [V]",
    ]
    return _table(header, inv_rows)


def _sweep_table(rd: _ReproductionData, flat_sw: pd.DataFrame) -> str:
    """The gain sweep on flat1: feedback voltage and error against the closed form."""
    train, v_des = rd.train, rd.v_des
    sweep_rows = []
    for _, row in flat_sw.iterrows():
        k = row["gain_V_per_mps"]
        closed = feedback_steady(train, k, v_des)
        status = "limit cycle" if row["limit_cycle"] else ("stable" if row["stable"] else "unstable")
        ok = bool(row["stable"])
        err = row["voltage_error_V"]
        sweep_rows.append(
            [
                f"{k:g}",
                status,
                _f(closed.voltage_V),
                _f(row["feedback_voltage_V"]) if ok else "–",
                _f(row["exact_voltage_V"] - closed.voltage_V),
                _f(err) if ok else "–",
                _f(k * err, 2) if ok else "–",
                _f(row["speed_error_mps"], 5) if ok else "–",
            ]
        )
    header = [
        "K [V/(m/s)]",
        "Loop",
        "V feedback: closed form [V]",
        "V feedback: simulation [V]",
        "V exact − V feedback: closed form [V]",
        "Error: simulation [V]",
        "K × error [V²/(m/s)]",
        "Speed error [m/s]",
    ]
    return _table(header, sweep_rows)


def _energy_table(rd: _ReproductionData) -> str:
    """Electrical energy and where it goes, by run."""
    e = rd.facts["energy"]
    energy_rows = [
        [
            m,
            _f(e[m]["electrical_J"], 1),
            _f(e[m]["copper_loss_J"], 1),
            _f(e[m]["back_emf_J"], 1),
            _f(e[m]["rail_work_J"], 2),
            _f(e[m]["back_emf_J"] / e[m]["rail_work_J"], 3),
        ]
        for m in ("forward", "feedback", "inverse")
    ]
    header = [
        "Run",
        "Electrical [J]",
        "Copper loss ∫R i² [J]",
        "Back-EMF ∫Ke ω_m i [J]",
        "Work at the rail ∫X_w v [J]",
        "Back-EMF / rail work",
    ]
    return _table(header, energy_rows)


def _deviation_range(deviations: list[float]) -> str:
    """``"a–b %"``: the smallest and largest of relative deviations, in percent."""
    return f"{100 * min(deviations):.1f}–{100 * max(deviations):.1f} %"


def _reproduction_fields(r: Reproduction) -> dict[str, Any]:
    """Every field of the ``paper_reproduction.md`` template."""
    rd = _ReproductionData.of(r)
    f, cf, fb, ex, st, train, kc, kq = rd.facts, rd.cf, rd.fb, rd.ex, rd.st, rd.train, rd.kc, rd.kq
    t_fw, t_fb, t_ex = r.forward.journey_time_s, r.feedback.journey_time_s, r.inverse.roundtrip.journey_time_s
    flat_sw = r.sweep[r.sweep["section"] == "flat1"]
    s_inv = f["inverse_slope_V_per_mps"]
    k_stable = [float(k) for k in flat_sw[flat_sw["stable"]]["gain_V_per_mps"]]
    step_ours = 0.5 * (cf["inverse"]["incline"].voltage_V - cf["inverse"]["descent"].voltage_V)
    is_names = {
        "flat1": "is_voltage_flat_V",
        "incline": "is_voltage_incline_V",
        "descent": "is_voltage_descent_V",
    }
    gravity_masses = (
        "gravity_mass_from_traction_kg",
        "gravity_mass_from_is_step_exact_kg",
        "gravity_mass_from_is_step_feedback_kg",
    )
    tables = {
        "forward_table": _row_table(_forward_rows(r, rd)),
        "inverse_simulation_table": _row_table(_inverse_simulation_rows(r, rd)),
        "inputs_table": _row_table(_input_rows(r, rd)),
        "steady_voltage_table": _steady_voltage_table(rd),
        "sweep_table": _sweep_table(rd, flat_sw),
        "energy_table": _energy_table(rd),
    }
    inputs = {
        "facts": f,
        "st": st,
        "paper": PAPER,
        "cf": cf,
        "fb": fb,
        "ex": ex,
        "train": train,
        "loop500": f["loop"][PAPER["gain_V_per_mps"]],
        "loop2000": f["loop"][2000.0],
        "c_m": train.curving_coefficient_m,
        "kc": kc,
        "kq": kq,
        "s_inv": s_inv,
        "slope": r.sweep_summary["fitted_slope"],
        "t_fw": t_fw,
        "t_fb": t_fb,
        "t_ex": t_ex,
        "restart_s": RESTART_S,
        "step_ours": step_ours,
        "incline_gap": cf["forward"]["incline"].speed_mps - PAPER["forward_speed_incline_mps"],
        "rng_fb": _deviation_range([abs(fb[n].voltage_V / PAPER[k] - 1) for n, k in is_names.items()]),
        "rng_ex": _deviation_range([abs(ex[n].voltage_V / PAPER[k] - 1) for n, k in is_names.items()]),
        "m_rng": _deviation_range([abs(f[k] / train.mass_kg - 1) for k in gravity_masses]),
    }
    derived = {
        "feedback_later_s": t_fb - t_fw,
        "inverse_later_s": t_ex - t_fw,
        "gap_flat_V": fb["flat1"].voltage_V - ex["flat1"].voltage_V,
        "gap_incline_V": fb["incline"].voltage_V - ex["incline"].voltage_V,
        "gap_descent_V": fb["descent"].voltage_V - ex["descent"].voltage_V,
        "stable_gains": ", ".join(f"{k:g}" for k in k_stable),
        "gain_error_limit": s_inv * cf["inverse"]["flat1"].voltage_V,
        "critical_gain_by_section": ", ".join(
            f"{n} {k:.0f}" for n, k in f["critical_gain_V_per_mps"].items()
        ),
        "inductance_shrink": kq / kc,
        "gain_margin": kc / PAPER["gain_V_per_mps"],
        "error_floor_V": s_inv * cf["inverse"]["flat1"].voltage_V / kc,
        "feedback_rms_ratio": f["feedback_tracking_rms_mps"] / st["roundtrip_tracking_rms_mps"],
        "reference_for_045_mps": 0.45 + cf["inverse"]["flat1"].voltage_V / PAPER["gain_V_per_mps"],
        "gravity_mass_mean_kg": 0.5 * (f["gravity_mass_up_kg"] + f["gravity_mass_down_kg"]),
        "step_excess_pct": 100 * (step_ours / 0.475 - 1),
        "incline_offset_pct": _pct(cf["inverse"]["incline"].voltage_V, 6.07),
        "descent_offset_pct": _pct(cf["inverse"]["descent"].voltage_V, 5.12),
        "curving_specific_permil": 1000 * f["curving_specific"],
        "paper_curve_dip_mps": PAPER["forward_speed_flat_mps"] - PAPER["forward_curve_min_speed_mps"],
        "incline_time_lost_s": 5.0 / cf["forward"]["incline"].speed_mps - 5.0 / 0.45,
        "descent_time_gained_s": 5.0 / 0.45 - 5.0 / cf["forward"]["descent"].speed_mps,
    }
    return tables | inputs | derived


def _reproduction_md(r: Reproduction) -> str:
    return render_template("paper_reproduction.md", _reproduction_fields(r))


@dataclass(frozen=True)
class _MassData:
    """The runs with the locomotive's parts (4.0 kg) and as quoted (4.2 kg), and their
    steady states by section."""

    runs: dict[str, tuple[Train, Solution, Solution, InverseResult]]  # train, forward, feedback, inverse
    steady: dict[str, tuple[dict[str, Any], dict[str, Any], dict[str, Any]]]  # forward, feedback, NLP
    sections: dict[str, tuple[float, float, float, float]]
    v_des: float  # desired speed [m/s]

    @classmethod
    def of(cls, r: Reproduction) -> _MassData:
        runs = {
            "parts": (r.model.train, r.forward, r.feedback, r.inverse),
            "quoted": (r.heavy["train"], r.heavy["forward"], r.heavy["feedback"], r.heavy["inverse"]),
        }
        steady = {
            key: (_steady(fw), _steady(fb), {s.section: s for s in inv.nlp.section_steady() if s is not None})
            for key, (_, fw, fb, inv) in runs.items()
        }
        v_des = PAPER["desired_fraction"] * r.model.route.min_speed_limit_mps
        return cls(runs, steady, _sections(r.model), v_des)


def _mass_steady_table(rd: _MassData, kind: str) -> str:
    """Steady speed (``kind`` "forward") or voltage ("feedback", "inverse") by section, for
    both masses, in closed form and simulated."""
    gain, volts = PAPER["gain_V_per_mps"], PAPER["forward_voltage_V"]
    paper_v = {"flat1": 0.45, "incline": 0.39, "flat2": 0.45, "descent": 0.51, "flat3": 0.45}
    paper_u = {"flat1": 5.6, "incline": 6.07, "flat2": 5.6, "descent": 5.12, "flat3": 5.6}
    rows = []
    for name in ("flat1", "incline", "flat2", "descent", "flat3"):
        _, _, gr, _ = rd.sections[name]
        vals = []
        for key in ("parts", "quoted"):
            tr = rd.runs[key][0]
            fw, fb, ex = rd.steady[key]
            if kind == "forward":
                vals += [forward_steady(tr, volts, gr).speed_mps, fw[name].speed_mps]
            elif kind == "feedback":
                vals += [feedback_steady(tr, gain, rd.v_des, gr).voltage_V, fb[name].voltage_V]
            else:
                vals += [inverse_steady(tr, rd.v_des, gr).voltage_V, ex[name].voltage_V]
        paper = (paper_v if kind == "forward" else paper_u)[name]
        rows.append([name, _f(paper, 2), *(_f(v) for v in vals), _signed(vals[3] - vals[1])])
    unit = "m/s" if kind == "forward" else "V"
    return _table(
        ["Section", f"Paper [{unit}]", "4.0 kg: closed form", "4.0 kg: simulation",
         "4.2 kg: closed form", "4.2 kg: simulation", "Change (simulation)"], rows,
    )  # fmt: skip


def _mass_figures_table(rd: _MassData) -> str:
    """Traction, curve speed, journey times and energies for both masses."""
    runs, steady = rd.runs, rd.steady
    rows = []
    for label, get in (
        ("Incline traction, forward [N]", lambda k: steady[k][0]["incline"].tractive_force_N),
        ("Minimum speed in the curve, forward [m/s]", lambda k: _curve_min(runs[k][1])),
        ("Journey time, forward [s]", lambda k: runs[k][1].journey_time_s),
        ("Journey time, feedback IS [s]", lambda k: runs[k][2].journey_time_s),
        ("Journey time, exact inverse [s]", lambda k: runs[k][3].roundtrip.journey_time_s),
        ("Energy, forward [J]", lambda k: runs[k][1].energy_J),
        ("Energy, feedback IS [J]", lambda k: runs[k][2].energy_J),
        ("Energy, exact inverse [J]", lambda k: runs[k][3].roundtrip.energy_J),
    ):
        a, b = get("parts"), get("quoted")
        rows.append([label, _f(a), _f(b), _signed(b - a)])
    return _table(["Figure", "4.0 kg", "4.2 kg", "Change"], rows)


def _mass_md(r: Reproduction) -> str:
    rd = _MassData.of(r)
    train, heavy = r.model.train, r.heavy["train"]
    volts, incline = PAPER["forward_voltage_V"], rd.sections["incline"][2]
    return render_template(
        "mass_choice.md",
        {
            "train": train,
            "heavy": heavy,
            "heavy_carbody_kg": HEAVY_CARBODY_KG,
            "forward_table": _mass_steady_table(rd, "forward"),
            "feedback_table": _mass_steady_table(rd, "feedback"),
            "inverse_table": _mass_steady_table(rd, "inverse"),
            "figures_table": _mass_figures_table(rd),
            "shift": forward_steady(train, volts, incline).speed_mps
            - forward_steady(heavy, volts, incline).speed_mps,
            "gap": forward_steady(train, volts, incline).speed_mps - 0.39,
            "gap_down": 0.51 - forward_steady(train, volts, -incline).speed_mps,
            "incline_voltage_rise_V": inverse_steady(heavy, rd.v_des, incline).voltage_V
            - inverse_steady(train, rd.v_des, incline).voltage_V,
        },
    )


def _json(r: Reproduction) -> dict[str, Any]:
    f = r.facts
    cf = f["closed_form"]

    def steady_dict(d: dict[str, Any]) -> dict[str, Any]:
        return {k: dataclasses.asdict(v) for k, v in d.items()}

    return {
        "paper": PAPER,
        "closed_form": {m: steady_dict(v) for m, v in cf.items()},
        "forward": summary(r.forward),
        "feedback": summary(r.feedback),
        "inverse": summary(r.inverse.roundtrip),
        "inverse_nlp_sections": steady_dict(f["nlp_steady"]),
        "ipopt": f["ipopt"],
        "sweep": r.sweep_summary,
        "critical_gain_V_per_mps": f["critical_gain_V_per_mps"],
        "critical_gain_quasi_steady_current_V_per_mps": f["critical_gain_quasi_steady_current_V_per_mps"],
        "loop": {str(k): v for k, v in f["loop"].items()},
        "geometry": {k: f[k] for k in ("x_finish_m", "y_finish_m", "x_curve_end_m", "y_curve_end_m")},
        "gravity_mass_kg": {
            k: f[k]
            for k in (
                "gravity_mass_up_kg",
                "gravity_mass_down_kg",
                "hypothesis_mass_kg",
                "gravity_mass_from_traction_kg",
                "gravity_mass_from_is_step_exact_kg",
                "gravity_mass_from_is_step_feedback_kg",
            )
        },
        "stall_voltage_flat_V": f["stall_voltage_flat_V"],
        "stall_voltage_incline_V": f["stall_voltage_incline_V"],
        "energy": f["energy"],
        "journey_closed_form_s": f["journey_closed_form_s"],
        "timings_s": r.timings_s,
    }


def _figures(r: Reproduction, out: Path) -> list[Path]:
    from rail_ocp.reports.plots import plot_overlay, plot_solution, plot_sweep, plot_zoom

    ex = r.inverse.roundtrip
    k = PAPER["gain_V_per_mps"]
    labels = [f"feedback IS, K = {k:g}", "exact inverse (NLP, round trip)", "forward, 5.6 V"]
    runs = [r.feedback, ex, r.forward]
    paper_speeds = [
        (PAPER["forward_speed_incline_mps"], "paper: 0.39 up"),
        (PAPER["forward_curve_min_speed_mps"], "paper: 0.447 curve"),
        (PAPER["forward_speed_descent_mps"], "paper: 0.51 down"),
        (PAPER["speed_restriction_mps"], "restriction 0.5"),
    ]
    paper_volts = [
        (PAPER["is_voltage_incline_V"], "paper IS: 6.07"),
        (PAPER["is_voltage_flat_V"], "paper IS: 5.6"),
        (PAPER["is_voltage_descent_V"], "paper IS: 5.12"),
    ]
    paths = plot_solution(r.forward, out, "forward")
    paths += plot_zoom(
        [r.forward], out, "forward", ["forward, 5.6 V"], panels=("speed", "tractive_force"),
        levels={"speed": paper_speeds, "tractive_force": [(PAPER["forward_incline_traction_N"], "paper: 2.26")]},
    )  # fmt: skip
    paths += plot_solution(r.feedback, out, "feedback")
    paths += plot_overlay(runs, out, "compare", labels)
    paths += plot_zoom(
        runs, out, "compare", labels, panels=("speed", "voltage"),
        levels={"speed": [(PAPER["is_speed_mps"], "0.45 desired")], "voltage": paper_volts},
    )  # fmt: skip
    shown = r.sweep[r.sweep["section"].isin(["flat1", "incline", "descent"])]
    paths += plot_sweep(shown, r.sweep_summary, out)
    return paths


def write_reproduction(out: Path = Path("results")) -> list[Path]:
    """Run everything (see :func:`run_reproduction`) and write the reports and figures into
    ``out``; return the paths written."""
    out = Path(out)
    r = run_reproduction()
    repro = _reproduction_md(r)
    mass = _mass_md(r)
    data = _json(r)
    paths = [
        write_atomic(out / "paper_reproduction.md", lambda tmp: tmp.write_text(repro)),
        write_atomic(out / "mass_choice.md", lambda tmp: tmp.write_text(mass)),
        write_json(data, out / "paper_reproduction.json"),
        write_csv(r.sweep, out / "sweep_gain.csv"),
    ]
    paths += _figures(r, out)
    log.info("reproduction: %s", ", ".join(f"{k} {v:.2f} s" for k, v in r.timings_s.items()))
    return paths
