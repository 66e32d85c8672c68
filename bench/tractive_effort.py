"""Tractive-effort check of the class 232 model against the published figures.

Usage::

    python bench/tractive_effort.py [--out results]

Writes ``class232_tractive_effort.png`` and ``class232_tractive_effort.md`` to ``--out``.

What is computed
----------------
* The steady tractive effort of the paper's DC-motor model (Eqs. 4-7) at a fixed track
  voltage, ``TE = A V - B v`` (``rail_ocp.model.steady.traction_coefficients``), at the maximum
  voltage of the scenario and at lower voltages.
* The same model under the limits a real diesel-electric controller applies. This is a
  POST-PROCESSING of the steady state, not part of the model: at each speed the voltage
  is the largest one that keeps (i) V <= voltage_max_V, (ii) the motor current at or below
  the current that gives the starting tractive effort, (iii) the generator power
  V * sum(i) <= generator_power_max_W; the resulting effort is then capped by (iv) the
  Curtius-Kniffler adhesion of the locomotive's mass. The current limit is the scenario's
  ``controller.current_max_A``, the others come from its ``[traction_limits]`` table.
* Top speeds on level track, locomotive alone and with 40 loaded (and 40 empty) wagons:
  at the maximum voltage with ``rail_ocp.model.steady.forward_steady``, and under the limits
  (the speed where the limited effort meets the Davis resistance, checked against
  ``rail_ocp.model.steady.inverse_steady``).
"""

from __future__ import annotations

import argparse
import tomllib
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from rail_ocp.model.steady import forward_steady, inverse_steady, traction_coefficients
from rail_ocp.scenario import Train, parse_train, scenario_dir
from rail_ocp.scenario.consist import adjust_consist, load_consist

KMH = 3.6
NAME = "class232_freight"


def curtius_kniffler(v_mps: np.ndarray) -> np.ndarray:
    """Dry-rail adhesion coefficient of Curtius and Kniffler, ``7.5/(v_kmh + 44) + 0.161``."""
    return 7.5 / (np.asarray(v_mps) * KMH + 44.0) + 0.161


class Limits:
    """The controller limits of ``[traction_limits]`` applied to the model's motors."""

    def __init__(self, train: Train, table: dict) -> None:
        motors = train.motors
        m = motors[0]
        if any(
            (
                x.resistance_ohm,
                x.back_emf_V_per_rad_per_s,
                x.torque_Nm_per_A,
                x.gear_ratio,
                x.wheel_diameter_m,
            )
            != (
                m.resistance_ohm,
                m.back_emf_V_per_rad_per_s,
                m.torque_Nm_per_A,
                m.gear_ratio,
                m.wheel_diameter_m,
            )
            for x in motors
        ):
            raise ValueError("the limits assume identical motors")
        r_w = 0.5 * m.wheel_diameter_m
        self.train = train
        self.n_motors = len(motors)
        self.n_wheelsets = sum(len(x.wheelsets) for x in motors)
        self.R = m.resistance_ohm
        self.k_emf = m.back_emf_V_per_rad_per_s * m.gear_ratio / r_w  # back-EMF per m/s
        self.k_force = 2.0 * m.torque_Nm_per_A / r_w * len(m.wheelsets)  # rim force per A, Eq. (7)
        self.v_max = train.voltage_max_V
        self.p_gen = float(table["generator_power_max_W"])
        self.i_max = float(train.current_max_A)  # the starting tractive effort, in the model's amperes
        self.te_max = self.i_max * self.n_motors * self.k_force
        self.a_coef, self.b_coef = traction_coefficients(train)

    def voltage(self, v_mps: np.ndarray) -> np.ndarray:
        """Largest voltage within the voltage, current and power limits at speed ``v``."""
        emf = self.k_emf * np.asarray(v_mps, dtype=float)
        p_motor = self.p_gen / self.n_motors
        v_current = emf + self.R * self.i_max
        v_power = 0.5 * (emf + np.sqrt(emf**2 + 4.0 * self.R * p_motor))  # V (V - E)/R = P
        return np.minimum(self.v_max, np.minimum(v_current, v_power))

    def te_fixed(self, voltage_V: float, v_mps: np.ndarray) -> np.ndarray:
        """Steady tractive effort of the model at a fixed voltage, A V - B v (may be < 0)."""
        return self.a_coef * voltage_V - self.b_coef * np.asarray(v_mps)

    def te_limited(self, v_mps: np.ndarray, mass_kg: float, gravity: float) -> np.ndarray:
        """Tractive effort under all four limits (>= 0)."""
        v = np.asarray(v_mps, dtype=float)
        te = self.a_coef * self.voltage(v) - self.b_coef * v
        te = np.minimum(te, curtius_kniffler(v) * mass_kg * gravity)
        return np.maximum(te, 0.0)

    def current(self, voltage_V: np.ndarray, v_mps: np.ndarray) -> np.ndarray:
        """Motor current (each motor) in steady state, >= 0 (the rectifier blocks reverse current)."""
        return np.maximum((np.asarray(voltage_V) - self.k_emf * np.asarray(v_mps)) / self.R, 0.0)


def resistance_N(train: Train, v_mps: np.ndarray) -> np.ndarray:
    """Davis resistance of the whole train on level straight track."""
    v = np.asarray(v_mps)
    return sum(x.davis_a_N + x.davis_b_Ns_per_m * v + x.davis_c_Ns2_per_m2 * v**2 for x in train.vehicles)


def limited_top_speed(lim: Limits, train: Train, loco_mass_kg: float) -> float:
    """Highest speed at which the limited effort still covers the resistance (bisection)."""
    grid = np.linspace(0.01, 40.0, 4001)
    surplus = lim.te_limited(grid, loco_mass_kg, train.gravity_mps2) - resistance_N(train, grid)
    k = int(np.nonzero(surplus > 0)[0].max())
    lo, hi = grid[k], grid[k + 1]
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        f = lim.te_limited(mid, loco_mass_kg, train.gravity_mps2) - resistance_N(train, mid)
        lo, hi = (mid, hi) if f > 0 else (lo, mid)
    return 0.5 * (lo + hi)


def loco_alone(data: dict) -> Train:
    """The locomotive without wagons: the TOML with the wagon entry removed."""
    alone = dict(data)
    alone["consist"] = [e for e in data["consist"] if not e.get("wagon", False)]
    return parse_train(adjust_consist(alone), f"{NAME} (locomotive alone)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent.parent / "results")
    args = parser.parse_args()
    path = scenario_dir() / "trains" / f"{NAME}.toml"
    data = tomllib.loads(path.read_text())
    table = data["traction_limits"]

    trains = {
        "locomotive alone": loco_alone(data),
        "+ 40 loaded wagons": load_consist(NAME, wagons=40, load="loaded"),
        "+ 40 empty wagons": load_consist(NAME, wagons=40, load="empty"),
    }
    loco = trains["locomotive alone"]
    m_loco = loco.mass_kg
    g = loco.gravity_mps2
    lim = Limits(loco, table)
    v_top = float(table["max_speed_mps"])
    p_engine = float(table["engine_power_W"])

    # ------------------------------------------------------------ numbers
    speeds_kmh = np.array([0, 5, 10, 15, 20, 24.2, 30, 35.5, 40, 50, 60, 70, 80, 90, 100, 110, 120, 122])
    v = speeds_kmh / KMH
    volt = lim.voltage(v)
    te_lim = lim.te_limited(v, m_loco, g)
    te_vmax = lim.te_fixed(lim.v_max, v)
    cur = lim.current(volt, v)
    p_el = volt * cur * lim.n_motors
    adhesion = curtius_kniffler(v) * m_loco * g

    rows = []
    for name, train in trains.items():
        st = forward_steady(train, lim.v_max)
        v_lim = limited_top_speed(lim, train, m_loco)
        inv = inverse_steady(train, v_lim)
        v_env = float(lim.voltage(v_lim))
        rows.append(
            (
                name,
                train.mass_kg,
                st.speed_mps,
                st.tractive_force_N,
                lim.v_max * st.current_A * lim.n_motors,
                v_lim,
                inv.tractive_force_N,
                inv.voltage_V,
                v_env,
                inv.voltage_V * inv.current_A * lim.n_motors,
            )
        )

    # continuous ratings reproduced by the limited model
    cont = [
        (kmh, te_pub, float(lim.te_limited(kmh / KMH, m_loco, g)))
        for kmh, te_pub in table["continuous_points_kmh_N"]
    ]

    # ------------------------------------------------------------ figure
    vv = np.linspace(0.0, 130.0 / KMH, 1301)
    fig, (ax, axp) = plt.subplots(1, 2, figsize=(13, 5.6), gridspec_kw={"width_ratios": [1.6, 1]})
    for volt_fixed in (100, 200, 300, 400, 500, 600):
        te = lim.te_fixed(volt_fixed, vv)
        ok = te >= 0
        ax.plot(vv[ok] * KMH, te[ok] / 1e3, color="0.75", lw=0.8)
        k = np.nonzero(ok)[0][-1]
        ax.annotate(f"{volt_fixed} V", (vv[k] * KMH, 8), fontsize=7, color="0.45", ha="right", rotation=90)
    te = lim.te_fixed(lim.v_max, vv)
    ok = te >= 0
    ax.plot(
        vv[ok] * KMH,
        te[ok] / 1e3,
        color="tab:red",
        lw=2,
        label=f"model at fixed V = {lim.v_max:.0f} V (A V - B v)",
    )
    ax.plot(
        vv * KMH,
        lim.te_limited(vv, m_loco, g) / 1e3,
        color="tab:blue",
        lw=2.5,
        label="model + controller limits (I, P, V, adhesion)",
    )
    vh = vv[vv > 2.0]
    p_rail_pub = 1.70e6
    ax.plot(
        vh * KMH,
        np.minimum(p_rail_pub / vh, lim.te_max) / 1e3,
        "k--",
        lw=1.2,
        label="published: 340 kN start, ~1700 kW at rail (TE109 continuous ratings)",
    )
    ax.plot(vh * KMH, p_engine / vh / 1e3, "k:", lw=1.0, label="engine power 2208 kW (no losses)")
    ax.plot(
        vv * KMH,
        curtius_kniffler(vv) * m_loco * g / 1e3,
        color="tab:green",
        ls="-.",
        lw=1.0,
        label="adhesion, Curtius-Kniffler, 120 t",
    )
    ax.plot([0], [lim.te_max / 1e3], "ks", ms=7, label="starting TE 340 kN")
    ax.plot([c[0] for c in cont], [c[1] / 1e3 for c in cont], "k^", ms=7, label="TE109 continuous ratings")
    ax.axvline(v_top * KMH, color="k", lw=0.8, alpha=0.6)
    ax.annotate("120 km/h", (v_top * KMH - 0.5, 280), fontsize=8, ha="right", rotation=90)
    colors = {
        "locomotive alone": "tab:brown",
        "+ 40 loaded wagons": "tab:purple",
        "+ 40 empty wagons": "tab:olive",
    }
    for row in rows:
        name = row[0]
        ax.plot(
            vv * KMH,
            resistance_N(trains[name], vv) / 1e3,
            color=colors[name],
            lw=1.2,
            label=f"resistance, {name}",
        )
        ax.plot(row[5] * KMH, row[6] / 1e3, "o", color=colors[name], ms=7, mfc="white", mew=2)
    ax.set_xlim(0, 130)
    ax.set_ylim(0, 460)
    ax.set_xlabel("speed [km/h]")
    ax.set_ylabel("tractive effort at the rim [kN]")
    ax.set_title("Class 232: steady tractive effort (circles: top speeds under the limits)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7.5, loc="upper right")
    ax.annotate(
        f"at {lim.v_max:.0f} V the red line starts at {lim.te_fixed(lim.v_max, 0.0) / 1e6:.1f} MN",
        (2, 445),
        fontsize=8,
        color="tab:red",
    )

    te_env = lim.te_limited(vv, m_loco, g)
    axp.plot(vv * KMH, te_env * vv / 1e3, color="tab:blue", lw=2, label="rim power, limited model")
    pe = lim.voltage(vv) * lim.current(lim.voltage(vv), vv) * lim.n_motors
    axp.plot(
        vv * KMH,
        np.where(te_env > 0, pe, np.nan) / 1e3,
        color="tab:cyan",
        lw=1.5,
        label="generator power V sum(i), limited model",
    )
    te_r = np.maximum(lim.te_fixed(lim.v_max, vv), 0.0)
    axp.plot(
        vv * KMH, te_r * vv / 1e3, color="tab:red", lw=1.5, label=f"rim power at fixed {lim.v_max:.0f} V"
    )
    axp.axhline(p_engine / 1e3, color="k", ls=":", lw=1, label="engine 2208 kW")
    axp.axhline(p_rail_pub / 1e3, color="k", ls="--", lw=1, label="1700 kW at rail")
    axp.set_xlim(0, 130)
    axp.set_ylim(0, 5000)
    axp.set_xlabel("speed [km/h]")
    axp.set_ylabel("power [kW]")
    axp.set_title("Power")
    axp.grid(alpha=0.3)
    axp.legend(fontsize=7.5, loc="upper left")
    fig.tight_layout()
    args.out.mkdir(parents=True, exist_ok=True)
    png = args.out / "class232_tractive_effort.png"
    fig.savefig(png, dpi=130)

    # ------------------------------------------------------------ report
    a, b = lim.a_coef, lim.b_coef
    lines = [
        "# Class 232 tractive effort: the paper's DC-motor model against the published figures",
        "",
        "Generated by `python bench/tractive_effort.py` from `scenarios/trains/class232_freight.toml`",
        "(see its header for every source and estimate). Figure: `class232_tractive_effort.png`.",
        "",
        "## Model",
        "",
        f"Six motors, one per axle: R = {lim.R} ohm, back-EMF {lim.k_emf:.3f} V per m/s of train speed,",
        f"{lim.k_force:.2f} N of rim force per A (Eq. 7 with the effective Kt), V_max = {lim.v_max:.0f} V.",
        f"Steady state at a fixed voltage: TE = A V - B v with A = {a:.1f} N/V and B = {b / 1e3:.1f} kN per m/s.",
        f"At V_max that line runs from {a * lim.v_max / 1e6:.2f} MN at standstill to zero at",
        f"{lim.v_max / lim.k_emf * KMH:.1f} km/h. Controller limits of the post-processing: current",
        f"{lim.i_max:.0f} A per motor (= 340 kN), generator power {lim.p_gen / 1e3:.0f} kW, V <= {lim.v_max:.0f} V,",
        "Curtius-Kniffler adhesion 7.5/(v_kmh + 44) + 0.161 of the 120 t locomotive.",
        "",
        "## Tractive-effort curve",
        "",
        "| v [km/h] | TE at V_max [kN] | limited TE [kN] | V [V] | i per motor [A] | generator P [kW] | rim P [kW] | adhesion [kN] |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for k, kmh in enumerate(speeds_kmh):
        lines.append(
            f"| {kmh:g} | {te_vmax[k] / 1e3:,.0f} | {te_lim[k] / 1e3:.1f} | {volt[k]:.0f} | {cur[k]:.0f} | "
            f"{p_el[k] / 1e3:.0f} | {te_lim[k] * v[k] / 1e3:.0f} | {adhesion[k] / 1e3:.0f} |"
        )
    lines += [
        "",
        "Published figures: starting TE about 340 kN (TE109: 373 kN), 2208 kW engine, 120 km/h; TE109",
        "continuous ratings, which the limited model reproduces:",
        "",
        "| v [km/h] | published TE [kN] | limited model [kN] | error |",
        "|---:|---:|---:|---:|",
    ]
    for kmh, te_pub, te_mod in cont:
        lines.append(
            f"| {kmh:g} | {te_pub / 1e3:.1f} | {te_mod / 1e3:.1f} | {100 * (te_mod / te_pub - 1):+.1f} % |"
        )
    lines += [
        "",
        "## Top speed on level straight track",
        "",
        "| train | mass [t] | at V_max: v [km/h] | TE [kN] | generator P [kW] | limited: v [km/h] | TE [kN] | V (inverse_steady) [V] | V (limit law) [V] | generator P [kW] |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, mass, v_vm, te_vm, p_vm, v_l, te_l, volt_inv, volt_env, p_l in rows:
        lines.append(
            f"| {name} | {mass / 1e3:.0f} | {v_vm * KMH:.1f} | {te_vm / 1e3:.1f} | {p_vm / 1e3:,.0f} | "
            f"{v_l * KMH:.1f} | {te_l / 1e3:.1f} | {volt_inv:.1f} | {volt_env:.1f} | {p_l / 1e3:,.0f} |"
        )
    lines += [
        "",
        "The empty train is slower than the loaded one because the Davis C of an empty open wagon",
        "is taken 3x that of a loaded one (FCalc's empty-hopper factor, see the TOML): above ~66 km/h",
        "each empty wagon then resists more than a loaded one. This is the least certain number here.",
        "",
        '"At V_max" is `rail_ocp.model.steady.forward_steady(train, voltage_max_V)`: what the model does',
        'with the voltage limit as its only limit. "Limited" is where the limited effort meets',
        "the resistance; `inverse_steady` at that speed returns the voltage of the limit law,",
        "which checks the post-processing against the model's own steady state.",
        "",
        "## What the linear model can and cannot do",
        "",
        "* At a FIXED voltage the model's effort is a straight line, TE = A V - B v. A constant-",
        "  power hyperbola TE = P/v is not a straight line, so no choice of R, Ke, Kt makes the",
        "  fixed-voltage curve follow it: a line through 340 kN at standstill and zero near",
        "  120 km/h would deliver F0 v0 / 4 = 2.9 MW at 60 km/h, a line that never exceeds the",
        "  1.7-1.9 MW of the engine starts at only ~215 kN, and with the effective R of this",
        f"  file (chosen for correct losses) the line at {lim.v_max:.0f} V is nearly vertical: any train",
        "  reaches ~119-122 km/h at V_max, at several MW (table above), which the engine cannot supply.",
        "* With the voltage SCHEDULED against speed the same model follows the published envelope",
        "  exactly (blue curve): any effort below the V_max line is reached by",
        "  V = (TE + B v) / A. The hyperbola is a controller property, not a motor property;",
        "  a real diesel-electric locomotive gets it from the excitation control of the traction",
        "  generator, which holds the engine at constant power.",
        "* One constant Ke cannot be both the full field of a series motor at low speed and its",
        "  weakened field at 120 km/h. We chose the weakened field, so the model needs ~2.5x the",
        f"  real current at low speed ({lim.i_max:.0f} A per motor at 340 kN) and R is effective.",
        "",
        "A controller (feedback IS, Eq. 17, or the OCP) would need, in place of the constant",
        "`voltage_max_V` clip:",
        "",
        "1. a current limit 0 <= i_m <= i_max per motor (here 2790 A, = 340 kN at the rim);",
        "2. a power limit u * sum(i_m) <= P_gen (here 1930 kW), i.e. the speed-dependent voltage",
        "   V_P(v) = (E + sqrt(E^2 + 4 R P_gen / n_m)) / 2 with E = Ke G v / r_w;",
        "3. the voltage limit u <= voltage_max_V, as now;",
        "4. optionally an adhesion limit 2 Kt i / r_w <= mu(v) m_w g per wheelset;",
        "5. i_m >= 0: the rectified generator cannot sink current. With voltage_min_V = 0 the",
        "   model short-circuits the motors when the controller asks for 0 V at speed, a braking",
        f"   current of E/R ({lim.k_emf * 20 / lim.R / 1e3:.0f} kA per motor at 72 km/h) that the real locomotive does not have.",
        "",
        "For the feedback IS of Eq. (17) items 1-3 are one speed-dependent clip,",
        "u = min(K (v_ref - v), V_max, R i_max + E(v), V_P(v)), and item 5 a lower clip u >= E(v)",
        "(or a diode in the model: di/dt = max(., .) at i = 0). For the OCP they are smooth path",
        "constraints on the states i_m and the control u.",
        "",
    ]
    md = args.out / "class232_tractive_effort.md"
    md.write_text("\n".join(lines))
    print(f"wrote {png} and {md}")
    for row in rows:
        print(f"{row[0]:>20s}: at V_max {row[2] * KMH:6.1f} km/h, limited {row[5] * KMH:6.1f} km/h")
    print(
        "continuous ratings:", ", ".join(f"{k:g} km/h {p / 1e3:.1f} -> {m / 1e3:.1f} kN" for k, p, m in cont)
    )


if __name__ == "__main__":
    main()
