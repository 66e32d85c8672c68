"""The closed-form steady states of rail_ocp.steady against a hand calculation from the
paper's equations, and both against the numbers the paper reports.

The hand calculation below is written out from the paper with its constants typed in, not
read from the scenario files, and solves each steady state by bisection rather than by the
quadratic formula that rail_ocp.steady uses, so the two share nothing but the physics.
"""

from __future__ import annotations

import dataclasses
import math

import pytest

from rail_ocp.model.steady import (
    feedback_steady,
    forward_steady,
    inverse_steady,
    traction_coefficients,
)

# ----------------------------------------------------------------- the paper's constants
R_ARMATURE_OHM = 1.5  # §2.2, Eq. (6)
KE_V_PER_RAD_S = 0.01  # back-emf constant, Eq. (6)
KT_NM_PER_A = 0.01  # torque constant, Eq. (7)
GEAR_RATIO = 30.0  # Eq. (4)
WHEEL_DIAMETER_M = 0.055  # Eq. (5)
WHEEL_RADIUS_M = 0.5 * WHEEL_DIAMETER_M
N_MOTORS = 2  # "two DC motors that are dual shafted" ...
WHEELSETS_PER_MOTOR = 2  # ... "connected to the front and rear wheelsets", four powered axles
DAVIS_LOCO = (1.1, 0.14, 0.012)  # Eq. (8): N, N s/m, N s^2/m^2
DAVIS_WAGON = (0.15, 0.02, 0.004)  # Eq. (9)
MASS_LOCO_KG = 4 * 0.1 + 2 * 0.4 + 2.8  # §2.4, the parts: 4.0 kg (the paper's total says 4.2)
MASS_WAGON_KG = 2 * 0.025 + 1.8  # §2.4: 1.85 kg
GRAVITY = 9.81
GRADIENT = 1.0 / 60.0  # "1 in 60", taken as rise over run as scenarios/routes/test.toml says;
# reading it as sin(theta) = 1/60 instead changes every speed below by < 1e-5 m/s.
CURVE_RADIUS_M = 0.92154  # §2.4
SPEED_LIMIT_MPS = 0.5  # §2.4
DESIRED_SPEED_MPS = 0.9 * SPEED_LIMIT_MPS  # 90 % of the restriction: 0.45 m/s
GAIN_V_PER_MPS = 500.0  # §2.5, Eq. (17)
VOLTAGE_V = 5.6  # §2.4


# ----------------------------------------------------------------- hand calculation
def traction_N(voltage: float, v: float) -> float:
    """Total tractive force in steady state (di/dt = 0), Eqs. (4)-(7)."""
    omega_w = v / WHEEL_RADIUS_M  # Eq. (5)
    omega_m = omega_w * GEAR_RATIO  # Eq. (4)
    current = (voltage - KE_V_PER_RAD_S * omega_m) / R_ARMATURE_OHM  # Eq. (6) at di/dt = 0
    per_wheelset = 2.0 * KT_NM_PER_A * current / WHEEL_RADIUS_M  # Eq. (7)
    return N_MOTORS * WHEELSETS_PER_MOTOR * per_wheelset


def resistance_N(
    v: float,
    gradient: float = 0.0,
    mass_kg: float = MASS_LOCO_KG + MASS_WAGON_KG,
    curving_coefficient_m: float = 0.0,
    curvature_per_m: float = 0.0,
) -> float:
    """Davis resistance of both vehicles, Eqs. (8)-(9), plus gravity and curving resistance."""
    davis = sum(a + b * v + c * v * v for a, b, c in (DAVIS_LOCO, DAVIS_WAGON))
    grade = mass_kg * GRAVITY * math.sin(math.atan(gradient))
    curving = mass_kg * GRAVITY * curving_coefficient_m * abs(curvature_per_m)
    return davis + grade + curving


def bisect(fun, lo: float, hi: float) -> float:
    """Root of an increasing function on [lo, hi]."""
    assert fun(lo) < 0 < fun(hi)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if fun(mid) < 0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def hand_forward_speed(voltage: float, gradient: float = 0.0, **kw) -> float:
    """Speed at which traction at a constant voltage balances resistance."""
    return bisect(lambda v: resistance_N(v, gradient, **kw) - traction_N(voltage, v), 0.0, 5.0)


def hand_feedback(gain: float, v_des: float, gradient: float = 0.0) -> tuple[float, float]:
    """Steady (speed, voltage) of the loop V = K (v_des - v), Eq. (17)."""
    v = bisect(lambda v: resistance_N(v, gradient) - traction_N(gain * (v_des - v), v), 0.0, v_des)
    return v, gain * (v_des - v)


def hand_inverse_voltage(v: float, gradient: float = 0.0) -> float:
    """Voltage that holds speed v: traction is linear in V, so solve it directly."""
    slope = traction_N(1.0, v) - traction_N(0.0, v)
    return (resistance_N(v, gradient) - traction_N(0.0, v)) / slope


GRADIENTS = {"flat": 0.0, "incline": GRADIENT, "descent": -GRADIENT}


# ----------------------------------------------------------------- the scenario file
def test_train_file_holds_the_paper_constants(train):
    assert train.mass_kg == pytest.approx(MASS_LOCO_KG + MASS_WAGON_KG, rel=1e-12)
    assert train.gravity_mps2 == GRAVITY
    assert len(train.motors) == N_MOTORS
    for motor in train.motors:
        assert len(motor.wheelsets) == WHEELSETS_PER_MOTOR
        assert motor.resistance_ohm == R_ARMATURE_OHM
        assert motor.back_emf_V_per_rad_per_s == KE_V_PER_RAD_S
        assert motor.torque_Nm_per_A == KT_NM_PER_A
        assert motor.gear_ratio == GEAR_RATIO
        assert motor.wheel_diameter_m == WHEEL_DIAMETER_M
        assert motor.inductance_H == 0.001
    davis = sorted((v.davis_a_N, v.davis_b_Ns_per_m, v.davis_c_Ns2_per_m2) for v in train.vehicles)
    assert davis == sorted([DAVIS_LOCO, DAVIS_WAGON])
    assert (train.voltage_min_V, train.voltage_max_V) == (0.0, 20.0)


def test_traction_coefficients_by_hand(train):
    # traction = A V - B v with A = 8 Kt / (r_w R), B = 8 Kt Ke G / (r_w^2 R)
    a_hand = 8 * KT_NM_PER_A / (WHEEL_RADIUS_M * R_ARMATURE_OHM)
    b_hand = 8 * KT_NM_PER_A * KE_V_PER_RAD_S * GEAR_RATIO / (WHEEL_RADIUS_M**2 * R_ARMATURE_OHM)
    assert a_hand == pytest.approx(1.939394, abs=1e-6)
    assert b_hand == pytest.approx(21.157025, abs=1e-6)
    a, b = traction_coefficients(train)
    assert a == pytest.approx(a_hand, rel=1e-12)
    assert b == pytest.approx(b_hand, rel=1e-12)


# ----------------------------------------------------------------- hand vs worked numbers
# The numbers worked by hand on paper (rounded to the digits given): the hand code above
# must reproduce them to half a unit of the last digit.
def test_hand_calculation_reproduces_the_worked_numbers():
    assert hand_forward_speed(VOLTAGE_V) == pytest.approx(0.4507, abs=5e-5)
    assert hand_forward_speed(VOLTAGE_V, GRADIENT) == pytest.approx(0.406, abs=5e-4)
    assert hand_forward_speed(VOLTAGE_V, -GRADIENT) == pytest.approx(0.496, abs=5e-4)
    v_inc = hand_forward_speed(VOLTAGE_V, GRADIENT)
    assert traction_N(VOLTAGE_V, v_inc) == pytest.approx(2.27, abs=5e-3)
    for name, volts in (("flat", 5.47), ("incline", 5.95), ("descent", 4.99)):
        v, voltage = hand_feedback(GAIN_V_PER_MPS, DESIRED_SPEED_MPS, GRADIENTS[name])
        assert voltage == pytest.approx(volts, abs=5e-3), name
        assert v == pytest.approx(0.439, abs=1.5e-3), name  # 0.4381 ... 0.4400
    for name, volts in (("flat", 5.59), ("incline", 6.09), ("descent", 5.10)):
        assert hand_inverse_voltage(DESIRED_SPEED_MPS, GRADIENTS[name]) == pytest.approx(volts, abs=5e-3)


# ----------------------------------------------------------------- closed form vs hand
@pytest.mark.parametrize("section", list(GRADIENTS))
def test_forward_steady_matches_hand(train, section):
    grad = GRADIENTS[section]
    ss = forward_steady(train, VOLTAGE_V, grad)
    v = hand_forward_speed(VOLTAGE_V, grad)
    assert ss.speed_mps == pytest.approx(v, rel=1e-10)
    assert ss.voltage_V == VOLTAGE_V
    assert ss.tractive_force_N == pytest.approx(traction_N(VOLTAGE_V, v), rel=1e-10)
    assert ss.tractive_force_N == pytest.approx(resistance_N(v, grad), rel=1e-10)
    current = (VOLTAGE_V - KE_V_PER_RAD_S * GEAR_RATIO * v / WHEEL_RADIUS_M) / R_ARMATURE_OHM
    assert ss.current_A == pytest.approx(current, rel=1e-10)


# High gains: the root must be computed without cancellation (error would grow as K^2).


@pytest.mark.parametrize(
    "gain",
    [GAIN_V_PER_MPS, 1e4, 1e6, 1e7],
)
@pytest.mark.parametrize("section", list(GRADIENTS))
def test_feedback_steady_matches_hand(train, section, gain):
    grad = GRADIENTS[section]
    ss = feedback_steady(train, gain, DESIRED_SPEED_MPS, grad)
    v, voltage = hand_feedback(gain, DESIRED_SPEED_MPS, grad)
    assert ss.speed_mps == pytest.approx(v, rel=1e-10)
    assert ss.voltage_V == pytest.approx(voltage, abs=1e-6)
    assert ss.voltage_V == pytest.approx(gain * (DESIRED_SPEED_MPS - ss.speed_mps), rel=1e-12)
    assert ss.tractive_force_N == pytest.approx(resistance_N(v, grad), abs=1e-6)


@pytest.mark.parametrize("section", list(GRADIENTS))
def test_inverse_steady_matches_hand(train, section):
    grad = GRADIENTS[section]
    ss = inverse_steady(train, DESIRED_SPEED_MPS, grad)
    assert ss.speed_mps == DESIRED_SPEED_MPS
    assert ss.voltage_V == pytest.approx(hand_inverse_voltage(DESIRED_SPEED_MPS, grad), rel=1e-12)
    assert ss.tractive_force_N == pytest.approx(resistance_N(DESIRED_SPEED_MPS, grad), rel=1e-12)
    # The inverse is the inverse of the forward map.
    assert forward_steady(train, ss.voltage_V, grad).speed_mps == pytest.approx(DESIRED_SPEED_MPS, rel=1e-12)


@pytest.mark.parametrize("section", list(GRADIENTS))
def test_feedback_tends_to_the_exact_inverse_for_large_gain(train, section):
    # Eq. (16): as 1/K -> 0 the feedback loop approximates the inverse model. To first
    # order in 1/K, v_des - v = V / K and V_exact - V_K = (dV_inv/dv) V / K, with
    # dV_inv/dv = (b + B + 2 c v) / A from traction = A V - B v = a + b v + c v^2 + ...
    grad = GRADIENTS[section]
    exact = inverse_steady(train, DESIRED_SPEED_MPS, grad)
    a_coef, b_coef = traction_coefficients(train)
    b_davis = DAVIS_LOCO[1] + DAVIS_WAGON[1]
    c_davis = DAVIS_LOCO[2] + DAVIS_WAGON[2]
    slope = (b_davis + b_coef + 2 * c_davis * DESIRED_SPEED_MPS) / a_coef
    # The next order is O(V / (K v)), 1.2 % at K = 1e3: hence 2 %.
    for gain in (1e3, 1e4):
        ss = feedback_steady(train, gain, DESIRED_SPEED_MPS, grad)
        assert DESIRED_SPEED_MPS - ss.speed_mps == pytest.approx(ss.voltage_V / gain, rel=1e-9)
        assert gain * (exact.voltage_V - ss.voltage_V) == pytest.approx(slope * exact.voltage_V, rel=0.02)


def test_curving_resistance_closed_form_matches_hand(train):
    kappa = 1.0 / CURVE_RADIUS_M
    c = train.curving_coefficient_m
    assert c > 0
    ss = forward_steady(train, VOLTAGE_V, curvature_per_m=kappa)
    v = hand_forward_speed(VOLTAGE_V, curving_coefficient_m=c, curvature_per_m=kappa)
    assert ss.speed_mps == pytest.approx(v, rel=1e-10)
    # A left and a right curve resist alike.
    assert forward_steady(train, VOLTAGE_V, curvature_per_m=-kappa).speed_mps == pytest.approx(v, rel=1e-12)
    # The paper's curve minimum, 0.447 m/s (§3), to which the coefficient is calibrated.
    assert ss.speed_mps == pytest.approx(0.447, abs=5e-4)


def test_closed_form_follows_a_mass_change(train):
    # The carbody at 3.0 kg instead of 2.8 kg: only gravity changes.
    bodies = tuple(
        dataclasses.replace(b, mass_kg=3.0) if b.name == "loco.carbody" else b for b in train.bodies
    )
    heavy = dataclasses.replace(train, bodies=bodies)
    mass = MASS_LOCO_KG + 0.2 + MASS_WAGON_KG
    for grad in GRADIENTS.values():
        assert forward_steady(heavy, VOLTAGE_V, grad).speed_mps == pytest.approx(
            hand_forward_speed(VOLTAGE_V, grad, mass_kg=mass), rel=1e-10
        )


# ----------------------------------------------------------------- against the paper
# The paper's figures are quoted to 2 or 3 significant digits; "within rounding" below
# means within half a unit of the last digit quoted.


def test_forward_flat_speed_matches_the_paper(train):
    # §2.4/§3: 5.6 V gives "approximately 0.45 m/s", 90 % of the 0.5 m/s restriction.
    v = forward_steady(train, VOLTAGE_V).speed_mps
    assert v == pytest.approx(0.45, abs=0.005)  # within rounding


def test_forward_gradient_speeds_against_the_paper(train):
    # §3: 0.39 m/s up and 0.51 m/s down. Ours: 0.406 and 0.496, 4.1 % and 2.8 % off,
    # beyond the paper's rounding (0.005 m/s). The mean of the two is unaffected by the
    # gravity term and does agree with our flat speed within rounding:
    up = forward_steady(train, VOLTAGE_V, GRADIENT).speed_mps
    down = forward_steady(train, VOLTAGE_V, -GRADIENT).speed_mps
    assert 0.5 * (0.39 + 0.51) == pytest.approx(forward_steady(train, VOLTAGE_V).speed_mps, abs=0.005)
    # The gap itself is the paper's and not explained by rounding: assert it stays < 5 %
    # so that a change that moves us further from the paper fails.
    assert abs(up - 0.39) / 0.39 < 0.05
    assert abs(down - 0.51) / 0.51 < 0.05


def test_mass_choice_does_not_explain_the_gradient_speed_gap(train):
    # The 4.2 kg the paper quotes for the locomotive (against the 4.0 kg of its parts)
    # moves the incline speed by only 0.0015 m/s: a tenth of the 0.016 m/s gap to the
    # paper's 0.39 m/s. So the gap is not the mass choice (results/mass_choice.md).
    v_parts = hand_forward_speed(VOLTAGE_V, GRADIENT)
    v_quoted = hand_forward_speed(VOLTAGE_V, GRADIENT, mass_kg=4.2 + MASS_WAGON_KG)
    shift = v_parts - v_quoted
    assert 0.001 < shift < 0.002
    assert shift < 0.25 * (v_parts - 0.39)
    # Even with 4.2 kg the paper's 0.39 m/s stays out of reach of its rounding.
    assert abs(v_quoted - 0.39) > 0.005


def test_incline_traction_against_the_paper(train):
    # §3: the forward simulation's traction settles at 2.26 N on the incline. Ours is
    # 2.274 N, 0.6 % above: more than the rounding of 2.26 (0.2 %). The paper's traction
    # figure is consistent with its 5.85 kg (the parts) and not with 6.05 kg (4.2 kg
    # quoted), which would give 2.31 N: we check both facts.
    ours = forward_steady(train, VOLTAGE_V, GRADIENT).tractive_force_N
    assert ours == pytest.approx(2.26, rel=0.01)
    v_heavy = hand_forward_speed(VOLTAGE_V, GRADIENT, mass_kg=4.2 + MASS_WAGON_KG)
    heavy = traction_N(VOLTAGE_V, v_heavy)
    assert abs(ours - 2.26) < abs(heavy - 2.26)
    # The IS traction on the incline, 2.27 N in the paper, is the exact inverse's at 0.45 m/s.
    assert inverse_steady(train, DESIRED_SPEED_MPS, GRADIENT).tractive_force_N == pytest.approx(
        2.27, rel=0.01
    )


def test_inverse_voltages_against_the_paper(train):
    # §3: the IS settles at 5.6 V on the flat, 6.07 V up and 5.12 V down, "the voltage
    # required to maintain a speed of 0.45 m/s": the exact inverse at 0.45 m/s.
    flat, up, down = (inverse_steady(train, DESIRED_SPEED_MPS, g).voltage_V for g in GRADIENTS.values())
    assert flat == pytest.approx(5.6, abs=0.05)  # within the rounding of "5.6"
    # The mean of the paper's 3-digit gradient values pins its flat voltage closer,
    # 5.595 +- 0.005 V; gravity cancels in the mean, and ours agrees within that rounding.
    assert 0.5 * (6.07 + 5.12) == pytest.approx(flat, abs=0.005)
    # The gradient values themselves: ours 6.086 and 5.099, 0.26 % and 0.40 % off, more
    # than the paper's rounding (0.1 %): the paper's gravity step (0.47-0.48 V) is smaller
    # than ours (0.49 V). Asserted to 0.5 %, the size of the traction gap above.
    assert up == pytest.approx(6.07, rel=0.005)
    assert down == pytest.approx(5.12, rel=0.005)
