"""Closed-form steady states of the train, from the paper's equations by hand.

In a steady state every body moves at one speed ``v``, the springs carry constant forces
that cancel inside the train, ``di/dt = 0`` and only the motors, the Davis resistance,
gravity and curving resistance remain. With ``n_m`` wheelsets on motor ``m``,

    traction  = sum_m n_m * 2 Kt / r_w * (V - Ke G v / r_w) / R     Eqs. (4)-(7)
              = A V - B v
    resistance = sum_vehicles (a + b v + c v^2) + M g sin(theta) + M g C |kappa|

which is quadratic in ``v``: every steady state below is a root of a quadratic, solved
exactly. These are the hand calculations the tests check the simulations against.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rail_ocp.scenario import Train

__all__ = ["SteadyState", "feedback_steady", "forward_steady", "inverse_steady", "traction_coefficients"]


@dataclass(frozen=True)
class SteadyState:
    """A steady operating point."""

    speed_mps: float
    voltage_V: float
    tractive_force_N: float
    current_A: float  # per motor


def traction_coefficients(train: Train) -> tuple[float, float]:
    """``(A, B)`` with traction = A V - B v in steady state."""
    a_coef = b_coef = 0.0
    for m in train.motors:
        r_w = 0.5 * m.wheel_diameter_m
        per_amp = m.count * len(m.wheelsets) * 2.0 * m.torque_Nm_per_A / r_w  # Eq. (7)
        a_coef += per_amp / m.resistance_ohm
        b_coef += per_amp * m.back_emf_V_per_rad_per_s * m.gear_ratio / r_w / m.resistance_ohm
    return a_coef, b_coef


def _resistance(train: Train, gradient: float, curvature_per_m: float) -> tuple[float, float, float]:
    """Resistance as ``r0 + r1 v + r2 v^2`` (v > 0, tanh(v/vs) = 1)."""
    mg = train.mass_kg * train.gravity_mps2
    r0 = sum(v.davis_a_N for v in train.vehicles)
    r0 += mg * gradient / math.sqrt(1.0 + gradient**2)
    r0 += mg * train.curving_coefficient_m * abs(curvature_per_m)
    r1 = sum(v.davis_b_Ns_per_m for v in train.vehicles)
    r2 = sum(v.davis_c_Ns2_per_m2 for v in train.vehicles)
    return r0, r1, r2


def _positive_root(a2: float, a1: float, a0: float) -> float:
    """The positive root of ``a2 v^2 + a1 v + a0 = 0`` (a2 >= 0, a1 > 0)."""
    # The form 2 c / (-b - sqrt(b^2 - 4ac)) avoids cancellation when b^2 >> 4ac (high gains).
    return -2.0 * a0 / (a1 + math.sqrt(a1 * a1 - 4.0 * a2 * a0))


def _state(train: Train, v: float, voltage: float) -> SteadyState:
    a_coef, b_coef = traction_coefficients(train)
    m = train.motors[0]
    r_w = 0.5 * m.wheel_diameter_m
    current = (voltage - m.back_emf_V_per_rad_per_s * m.gear_ratio * v / r_w) / m.resistance_ohm
    return SteadyState(v, voltage, a_coef * voltage - b_coef * v, current)


def forward_steady(
    train: Train, voltage_V: float, gradient: float = 0.0, curvature_per_m: float = 0.0
) -> SteadyState:
    """Steady speed at a constant track voltage (forward simulation)."""
    a_coef, b_coef = traction_coefficients(train)
    r0, r1, r2 = _resistance(train, gradient, curvature_per_m)
    v = _positive_root(r2, r1 + b_coef, r0 - a_coef * voltage_V)
    return _state(train, v, voltage_V)


def inverse_steady(
    train: Train, speed_mps: float, gradient: float = 0.0, curvature_per_m: float = 0.0
) -> SteadyState:
    """Voltage that holds a given speed exactly (the exact inverse)."""
    a_coef, b_coef = traction_coefficients(train)
    r0, r1, r2 = _resistance(train, gradient, curvature_per_m)
    voltage = (r0 + (r1 + b_coef) * speed_mps + r2 * speed_mps**2) / a_coef
    return _state(train, speed_mps, voltage)


def feedback_steady(
    train: Train,
    gain_V_per_mps: float,
    reference_mps: float,
    gradient: float = 0.0,
    curvature_per_m: float = 0.0,
) -> SteadyState:
    """Steady state of the loop V = K (v_ref - v), Eq. (17), without saturation."""
    a_coef, b_coef = traction_coefficients(train)
    r0, r1, r2 = _resistance(train, gradient, curvature_per_m)
    ak = a_coef * gain_V_per_mps
    v = _positive_root(r2, r1 + b_coef + ak, r0 - ak * reference_mps)
    return _state(train, v, gain_V_per_mps * (reference_mps - v))
