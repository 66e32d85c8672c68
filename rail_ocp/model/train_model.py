"""The multi-body train model, built once as symbolic CasADi functions.

Pipeline position: scenario (``Train``, ``Route``) -> **TrainModel** -> simulation / NLP.

Coordinates
-----------
Absolute chainages (tens of metres, or tens of kilometres on a real line) differ from one
body to the next by spring deflections of order 1e-4 m. Integrating every body's absolute
position would bury those deflections in rounding error and make the NLP badly
conditioned. So the state holds

* ``s``: the chainage of the *reference body* (the locomotive carbody), in metres;
* ``e_j``: for every other body, its deflection from the position it would have in a
  rigid train, ``s_j = s + (offset_ref - offset_j) + e_j``, in metres (order 1e-4);
* ``v_j``: every body's speed along the track (m/s);
* ``i_m``: every motor's armature current (A), Eq. (6);
* ``psi_j``, ``r_j``: every body's yaw angle (rad) and rate (rad/s), Eqs. (10)-(15),
  optional (``ModelOptions.yaw``).

Nothing longitudinal depends on yaw: the curve's effect on the surge motion is a curving
resistance that depends on the track curvature at each body (see ``docs/model.md``). The
yaw states can therefore be dropped from the NLP and recovered afterwards by simulation,
exactly.

Parameters
----------
Every physical number (masses, inertias, stiffnesses, motor constants, Davis coefficients,
gravity, curving coefficient) is an entry of one CasADi parameter vector ``p``. A sweep over
mass, gain or voltage re-evaluates the same functions with another ``p``: no rebuild.
(The adhesion law and the axle loads are constants of the build: see below.)

Adhesion
--------
A train whose file has an ``[adhesion]`` table transmits at most ``mu(v) N`` through each
wheel-rail contact (``ModelOptions.adhesion``: ``"dry"``, ``"wet"`` or ``"off"``), with
Curtius and Kniffler's dry-rail law ``mu = 7.5 / (v_kmh + 44) + 0.161``
(:func:`curtius_kniffler`), times the file's wet-rail factor on wet rail. ``N`` is the
static weight on the axle, ``m g`` (the normal component ``m g cos(theta)`` on a gradient
differs by less than 0.08 % up to 4 %, and is not modelled). Each driven wheelset's force,
Eq. (7), and each body's share of the friction brake pass through :func:`saturate`: the
identity up to :data:`ADHESION_KNEE` of the limit, then a smooth approach to the limit
itself. Slip is not modelled: the wheel keeps the train's speed, and the torque beyond
the limit is lost (the motor's current and power are those of the unslipping wheel), which
is what a wheel-slip controller aims at. The optimal control never uses that part: its
adhesion constraint (:mod:`rail_ocp.ocp.limits`) keeps every force below the knee, where
the saturation is exact.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from rail_ocp.errors import SettingsError
from rail_ocp.model.compiled import Compiled
from rail_ocp.model.geometry import RouteGeometry
from rail_ocp.scenario import Motor, Route, Train, check_journey

__all__ = [
    "ADHESION_CONDITIONS",
    "ADHESION_KNEE",
    "ModelOptions",
    "TrainModel",
    "adhesion_factor",
    "curtius_kniffler",
    "saturate",
]

_RANK = {"wheelset": 0, "bogie": 1, "carbody": 2}

ADHESION_CONDITIONS = ("dry", "wet", "off")
"""Rail conditions of ``ModelOptions.adhesion``."""

ADHESION_KNEE = 0.99
"""Fraction of the adhesion limit up to which :func:`saturate` is the identity."""


def curtius_kniffler(speed_mps: ca.SX | float) -> ca.SX | float:
    """Curtius and Kniffler's dry-rail adhesion coefficient, ``7.5 / (v_kmh + 44) + 0.161``,
    of the speed's magnitude (``|v|`` in km/h)."""
    return 7.5 / (3.6 * ca.fabs(speed_mps) + 44.0) + 0.161


def saturate(force_N: ca.SX, limit_N: ca.SX, knee: float = ADHESION_KNEE) -> ca.SX:
    """The force a contact transmits: ``force_N`` while ``|force_N| <= knee * limit_N``,
    beyond that ``sign(F) (k L + (1 - k) L tanh((|F| - k L) / ((1 - k) L)))``.

    Twice continuously differentiable (value, slope 1 and curvature 0 meet at the knee),
    exact below the knee, never above the limit and tending to it as ``|F|`` grows: at
    ``|F| = L`` it transmits ``(1 - 0.24 (1 - k)) L`` (99.76 % for k = 0.99), and ``L`` to
    rounding once ``|F|`` exceeds ``L`` by ``20 (1 - k) L``. A symmetric tanh saturation
    ``L tanh(F / L)`` would be smooth too, but 7.6 % short of ``F`` at half the limit.
    """
    knee_N = knee * limit_N
    band_N = (1.0 - knee) * limit_N
    excess = ca.fabs(force_N) - knee_N
    beyond = ca.sign(force_N) * (knee_N + band_N * ca.tanh(excess / band_N))
    return ca.if_else(excess > 0, beyond, force_N)


def _check_condition(condition: str) -> None:
    if condition not in ADHESION_CONDITIONS:
        raise SettingsError(f"adhesion must be one of {', '.join(ADHESION_CONDITIONS)}, got {condition!r}")


def adhesion_factor(train: Train, condition: str) -> float | None:
    """The multiple of the dry-rail law that limits ``train`` on rail in ``condition``.

    Parameters
    ----------
    train
        The train; its ``adhesion`` is the file's ``[adhesion]`` table.
    condition
        ``"dry"``, ``"wet"`` or ``"off"``.

    Returns
    -------
    float or None
        1 on dry rail, the file's wet-rail factor on wet rail; ``None`` (no limit) for
        ``"off"`` or a train without ``[adhesion]`` on dry rail.

    Raises
    ------
    SettingsError
        An unknown condition, ``"wet"`` for a train without ``[adhesion]``, or a train whose
        driven wheelsets have no axle load.
    """
    _check_condition(condition)
    if condition == "off" or (train.adhesion is None and condition == "dry"):
        return None
    if train.adhesion is None:
        raise SettingsError(f"train {train.name!r} has no [adhesion] table: no wet-rail factor to apply")
    missing = [m.name for m in train.motors if m.axle_load_kg is None]
    if missing:
        raise SettingsError(f"train {train.name!r}: no axle load for motor(s) {', '.join(missing)}")
    return 1.0 if condition == "dry" else train.adhesion.wet_rail_factor


@dataclass(frozen=True)
class ModelOptions:
    """Settings of the symbolic model.

    Attributes
    ----------
    yaw
        Include the yaw angle and rate of every body (Eqs. 10-15).
    curvature_abs_eps_per_m
        Smoothing of ``|kappa|`` in the curving resistance, ``sqrt(k^2 + eps^2) - eps``.
    adhesion
        Rail condition: ``"dry"`` (the default: Curtius-Kniffler where the train's file has
        an ``[adhesion]`` table, no limit otherwise), ``"wet"`` (times the file's wet-rail
        factor) or ``"off"`` (no limit).
    """

    yaw: bool = True
    curvature_abs_eps_per_m: float = 1e-4
    adhesion: str = "dry"

    def __post_init__(self) -> None:
        _check_condition(self.adhesion)


class TrainModel:
    """Symbolic ODE ``dx/dt = f(x, u, p)`` of a train on a route, with ``u`` the track voltage.

    Parameters
    ----------
    train, route
        The scenario.
    options
        Model settings.
    """

    def __init__(self, train: Train, route: Route, options: ModelOptions | None = None) -> None:
        check_journey(train, route)  # a route too short for the train would give an empty run
        self.train = train
        self.route = route
        self.options = options or ModelOptions()
        self.geometry = RouteGeometry(route)
        self.nb = len(train.bodies)
        self.nm = len(train.motors)
        self.motor_counts = np.array([m.count for m in train.motors], dtype=float)
        self.ref = train.body_index(train.reference_body)
        #: multiple of the dry-rail adhesion law in force (None: no adhesion limit)
        self.adhesion_factor = adhesion_factor(train, self.options.adhesion)
        self._build_parameters()
        self._build()

    # ------------------------------------------------------------------ parameters
    def _build_parameters(self) -> None:
        t = self.train
        names: list[str] = []
        values: list[float] = []

        def add(name: str, value: float) -> None:
            names.append(name)
            values.append(float(value))

        for b in t.bodies:
            add(f"{b.name} mass [kg]", b.mass_kg)
            add(f"{b.name} yaw inertia [kg m2]", b.yaw_inertia_kgm2)
        for link in t.links:
            add(f"{link.name} k [N/m]", link.k_N_per_m)
            add(f"{link.name} c [N s/m]", link.c_Ns_per_m)
            add(f"{link.name} k_psi [N m/rad]", link.k_psi_Nm_per_rad)
            add(f"{link.name} c_psi [N m s/rad]", link.c_psi_Nms_per_rad)
        for m in t.motors:
            add(f"{m.name} R [ohm]", m.resistance_ohm)
            add(f"{m.name} L [H]", m.inductance_H)
            add(f"{m.name} Ke [V s/rad]", m.back_emf_V_per_rad_per_s)
            add(f"{m.name} Kt [N m/A]", m.torque_Nm_per_A)
            add(f"{m.name} gear ratio [-]", m.gear_ratio)
            add(f"{m.name} wheel diameter [m]", m.wheel_diameter_m)
        for v in t.vehicles:
            add(f"{v.name} Davis a [N]", v.davis_a_N)
            add(f"{v.name} Davis b [N s/m]", v.davis_b_Ns_per_m)
            add(f"{v.name} Davis c [N s2/m2]", v.davis_c_Ns2_per_m2)
        add("gravity [m/s2]", t.gravity_mps2)
        add("sign speed [m/s]", t.sign_speed_mps)
        add("curving coefficient [m]", t.curving_coefficient_m)
        self.parameter_names: list[str] = names
        self.p0 = np.array(values)
        self.p = ca.SX.sym("p", len(names))
        self._pindex = {n: i for i, n in enumerate(names)}

    def par(self, name: str) -> ca.SX:
        """The symbol of the parameter called ``name``."""
        return self.p[self._pindex[name]]

    def parameter_vector(self, **overrides: float) -> np.ndarray:
        """Default parameter values, with entries replaced by name (see ``parameter_names``)."""
        p = self.p0.copy()
        for name, value in overrides.items():
            p[self._pindex[name]] = value
        return p

    # ------------------------------------------------------------------ states
    @cached_property
    def state_names(self) -> list[str]:
        """Name of every state, with its unit."""
        bodies = [b.name for b in self.train.bodies]
        names = [f"{bodies[self.ref]} position [m]"]
        names += [f"{n} deflection [m]" for j, n in enumerate(bodies) if j != self.ref]
        names += [f"{n} speed [m/s]" for n in bodies]
        names += [f"{m.name} current [A]" for m in self.train.motors]
        if self.options.yaw:
            names += [f"{n} yaw [rad]" for n in bodies]
            names += [f"{n} yaw rate [rad/s]" for n in bodies]
        return names

    @cached_property
    def ode_for_cvodes(self) -> ca.Function:
        """:attr:`ode_with_brake` for CVODES, with its Jacobian given.

        CasADi's AD of :attr:`ode_with_brake` differentiates each body's table call once per
        colour of the Jacobian; here the Jacobian is built from
        :meth:`RouteGeometry.profiles_taylor` instead (one table call per body) and handed
        over as the function's ``custom_jacobian``, which an MX graph around the call uses
        (``jac_penalty`` 0). Values and state, voltage and brake derivatives are those of
        :attr:`ode_with_brake`; the parameters are not differentiable. On a route without
        tables it is :attr:`ode_with_brake` itself.
        """
        x, u, brake, p = self.x, self.u, self.brake, self.p
        rhs = self.ode_with_brake(x, u, brake, p)
        profile, symbols, values = self.geometry.profiles_taylor(self.body_positions_expr(x))
        if symbols.numel() == 0:
            return self.ode_with_brake
        rhs_taylor = self.ode_given_profile(x, u, brake, p, profile)
        ins = [x, u, brake, p]
        jac = ca.substitute([ca.jacobian(rhs_taylor, v) for v in ins[:3]], [symbols], [values])
        # The parameters are not differentiated (is_diff_in): CVODES needs d/dx only, and a
        # Jacobian in the thousands of parameters of a multibody train would be paid at
        # every Jacobian evaluation.
        jac.append(ca.SX(rhs.numel(), p.numel()))
        out = ca.SX.sym("out_xdot", rhs.sparsity())
        names = ["x", "voltage_V", "brake_N", "p"]
        jac_fn = ca.Function(
            "jac_ode_for_cvodes", [*ins, out], jac, [*names, "out_xdot"], [f"jac_xdot_{n}" for n in names]
        )
        opts = {"custom_jacobian": jac_fn, "jac_penalty": 0, "is_diff_in": [True, True, True, False]}
        return ca.Function("ode_for_cvodes", ins, [rhs], names, ["xdot"], opts)

    @cached_property
    def ode_for_cvodes_compiled(self) -> Compiled:
        """:attr:`ode_for_cvodes` and its Jacobian as compiled C code
        (:class:`rail_ocp.model.compiled.Compiled`: ``ode_for_cvodes_compiled.get()`` is the function, or
        ``None`` where it cannot be compiled; built once per model and kept in a cache on
        disk). The same values and Jacobian to rounding. :attr:`outputs` is compiled
        into the same library (``ode_for_cvodes_compiled.extra("outputs")``)."""
        # a check point away from rest, so that every term of the model is exercised
        x = self.initial_state()
        x[self.slices()["v"]] = 10.0
        x[1 : self.nb] += 1e-3 * np.linspace(-1.0, 1.0, self.nb - 1)
        for name in ("i", "psi", "r"):
            if name in self.slices():
                x[self.slices()[name]] += 0.01
        u = 0.5 * (self.train.voltage_min_V + self.train.voltage_max_V)
        brake = 0.1 * self.train.brake_max_force_N
        return Compiled(self.ode_for_cvodes, [x, np.array(u), np.array(brake), self.p0], extra=[self.outputs])

    @cached_property
    def coupler_names(self) -> list[str]:
        """Name of every coupler, in the order of :attr:`coupler_forces`' output."""
        return [link.name for link in self.train.links if link.kind == "coupler"]

    @property
    def nx(self) -> int:
        """Number of states."""
        return len(self.state_names)

    @property
    def n_longitudinal(self) -> int:
        """Number of states before the yaw block (positions, speeds, currents)."""
        return 2 * self.nb + self.nm

    def slices(self) -> dict[str, slice]:
        """Where each block of states sits in the state vector."""
        nb, nm = self.nb, self.nm
        out = {
            "s": slice(0, 1),
            "e": slice(1, nb),
            "v": slice(nb, 2 * nb),
            "i": slice(2 * nb, 2 * nb + nm),
        }
        if self.options.yaw:
            out["psi"] = slice(2 * nb + nm, 3 * nb + nm)
            out["r"] = slice(3 * nb + nm, 4 * nb + nm)
        return out

    def body_positions_expr(self, x: ca.SX) -> ca.SX:
        """Chainage of every body from the state."""
        offsets = np.array([b.offset_m for b in self.train.bodies])
        return x[0] + (offsets[self.ref] - offsets) + self._deflections(x)

    def _deflections(self, x: ca.SX) -> ca.SX:
        return ca.vertcat(x[1 : 1 + self.ref], 0, x[1 + self.ref : self.nb])

    # ------------------------------------------------------------------ equations
    def _build(self) -> None:
        """Assemble the surge, current and yaw rows of the ODE from the force terms and
        build the CasADi functions of the right-hand side and the outputs."""
        t, p = self.train, self.par
        nb = self.nb
        x = ca.SX.sym("x", self.nx)
        u = ca.SX.sym("u")  # track voltage delivered by the controller [V]
        brake = ca.SX.sym("brake")  # total brake force demanded [N], >= 0
        sl = self.slices()
        v = x[sl["v"]]
        cur = x[sl["i"]]
        e = self._deflections(x)
        s_body = self.body_positions_expr(x)
        mass = ca.vertcat(*[p(f"{b.name} mass [kg]") for b in t.bodies])
        # The track profile at each body (gradients, then curvatures) enters as a symbol of
        # its own (``ode_given_profile``) and is substituted by the route's lookup below:
        # derivatives of the lookup can then be taken once per body
        # (``RouteGeometry.profiles_taylor``), not once per AD direction.
        profile = ca.SX.sym("profile", 2 * nb)
        grad, kappa = profile[:nb], profile[nb:]

        # Each body's force, summed term by term in a fixed order: links, traction, Davis,
        # gravity and curving, friction brakes.
        force = [ca.SX(0) for _ in range(nb)]
        link_force = self._link_tensions(e, v)
        for link, tension in zip(t.links, link_force, strict=True):
            a, b = self._index[link.leading], self._index[link.trailing]
            force[a] -= tension  # Eq. (2)
            force[b] += tension  # Eq. (3): F_s,t = -F_s,l
        didt = [self._current_rate(motor, u, cur[m_i], v) for m_i, motor in enumerate(t.motors)]
        traction_total = ca.SX(0)
        axle_force, axle_limit = self._driven_axles(v, cur)
        if self.adhesion_factor is not None:
            axle_force = [
                saturate(f, self.adhesion_factor * lim) for f, lim in zip(axle_force, axle_limit, strict=True)
            ]
        axle = iter(axle_force)
        for motor in t.motors:
            for w in self._wheelsets(motor):
                f_w = next(axle)
                force[w] += f_w
                traction_total += f_w
        resistance_total = ca.SX(0)
        for j, r_j in self._davis_resistances(v, mass):
            force[j] -= r_j
            resistance_total += r_j
        gravity = self._gravity_forces(mass, grad)
        curving = self._curving_resistances(mass, kappa, v)
        for j in range(nb):
            force[j] -= gravity[j] + curving[j]
        gravity_total = _running_sum(gravity)
        curving_total = _running_sum(curving)
        for j, f_brake in enumerate(self._friction_brake_forces(brake, mass, v)):
            force[j] -= f_brake

        coupler_force = [f for link, f in zip(t.links, link_force, strict=True) if link.kind == "coupler"]
        #: ``(x, p) -> coupler_forces_N``: the spring-damper force (tension positive) of every
        #: ``kind == "coupler"`` link, Eqs. (2)-(3), in the order of ``train.links``
        self.coupler_forces = ca.Function(
            "coupler_forces", [x, self.p], [ca.vertcat(*coupler_force)], ["x", "p"], ["coupler_forces_N"]
        )
        #: ``(x, p) -> (force_N, dry_limit_N)``: every driven wheelset's motor force, Eq. (7),
        #: before adhesion, and its dry-rail adhesion limit ``mu(v) m_axle g``, motor by motor
        self.driven_axles = ca.Function(
            "driven_axles",
            [x, self.p],
            [ca.vertcat(*self._driven_axles(v, cur)[0]), ca.vertcat(*axle_limit)],
            ["x", "p"],
            ["force_N", "dry_limit_N"],
        )

        accel = ca.vertcat(*force) / mass  # surge row of Eq. (1) in track coordinates
        e_dot = v - v[self.ref]
        xdot = [v[self.ref], *[e_dot[j] for j in range(nb) if j != self.ref], accel, *didt]
        yaw_moment = []
        if self.options.yaw:
            yaw_moment = self._yaw_moments(x[sl["psi"]], x[sl["r"]], s_body, v, accel, kappa)
            r_dot = [
                n_j / p(f"{b.name} yaw inertia [kg m2]") for b, n_j in zip(t.bodies, yaw_moment, strict=True)
            ]
            xdot += [x[sl["r"]], ca.vertcat(*r_dot)]  # yaw rows of Eq. (1): J psi_ddot = N

        self.x, self.u, self.brake = x, u, brake
        profile_at_bodies = ca.vertcat(*self.geometry.profiles_expr(s_body))
        self._build_rhs_functions(ca.vertcat(*xdot), profile, profile_at_bodies)
        outputs = {
            "tractive_force_N": traction_total,
            "resistance_N": resistance_total,
            "gravity_force_N": gravity_total,
            "curving_resistance_N": curving_total,
            "link_forces_N": ca.vertcat(*link_force),
            "currents_A": cur,
            "body_positions_m": s_body,
            "power_W": u * ca.dot(ca.DM([m.count for m in t.motors]), cur),
        }
        if yaw_moment:
            outputs["yaw_moments_Nm"] = ca.vertcat(*yaw_moment)
        self._build_output_function(outputs, profile, profile_at_bodies)

    @cached_property
    def _index(self) -> dict[str, int]:
        """Index of every body by name."""
        return {b.name: j for j, b in enumerate(self.train.bodies)}

    def _link_tensions(self, e: ca.SX, v: ca.SX) -> list[ca.SX]:
        """Tension of every link, Eqs. (2)-(3).

        With s0 the rigid-train spacing, s_L - (s_T + s0) = e_L - e_T. Eq. (2)'s force acts
        on the leading body with a minus sign (a stretched link pulls it back), Eq. (3)'s on
        the trailing one.
        """
        p = self.par
        tensions = []
        for link in self.train.links:
            a, b = self._index[link.leading], self._index[link.trailing]
            tensions.append(
                p(f"{link.name} k [N/m]") * (e[a] - e[b]) + p(f"{link.name} c [N s/m]") * (v[a] - v[b])
            )
        return tensions

    def _wheelsets(self, motor: Motor) -> list[int]:
        """Indices of the wheelsets a motor drives."""
        return [self._index[w] for w in motor.wheelsets]

    def _wheel_radius(self, motor: Motor) -> ca.SX:
        return 0.5 * self.par(f"{motor.name} wheel diameter [m]")

    def _current_rate(self, motor: Motor, voltage: ca.SX, current: ca.SX, v: ca.SX) -> ca.SX:
        """Motor electrics: the armature current's rate di/dt, Eqs. (4)-(6)."""
        p, pre = self.par, motor.name
        wheels = self._wheelsets(motor)
        omega_w = sum(v[w] for w in wheels) / len(wheels) / self._wheel_radius(motor)  # Eq. (5)
        omega_m = omega_w * p(f"{pre} gear ratio [-]")  # Eq. (4)
        return (voltage - p(f"{pre} R [ohm]") * current - p(f"{pre} Ke [V s/rad]") * omega_m) / p(
            f"{pre} L [H]"
        )  # Eq. (6)

    def _wheelset_traction(self, motor: Motor, current: ca.SX) -> ca.SX:
        """Traction of one motor on each of its wheelsets, Eq. (7) (no gear ratio)."""
        return 2.0 * self.par(f"{motor.name} Kt [N m/A]") * current / self._wheel_radius(motor)  # Eq. (7)

    def _driven_axles(self, v: ca.SX, cur: ca.SX) -> tuple[list[ca.SX], list[ca.SX]]:
        """Every driven wheelset's force, motor by motor: Eq. (7) times the motor's count
        (before adhesion), and the dry-rail adhesion limit ``mu(v) m_axle g`` at the
        wheelset's speed (zero for a motor without an axle load)."""
        g = self.par("gravity [m/s2]")
        forces, limits = [], []
        for m_i, motor in enumerate(self.train.motors):
            x_w = motor.count * self._wheelset_traction(motor, cur[m_i])
            load_N = (motor.axle_load_kg or 0.0) * g
            for w in self._wheelsets(motor):
                forces.append(x_w)
                limits.append(curtius_kniffler(v[w]) * load_N)
        return forces, limits

    def _davis_resistances(self, v: ca.SX, mass: ca.SX) -> list[tuple[int, ca.SX]]:
        """Davis resistance of every body, Eqs. (8)-(9), as (body index, force) pairs.

        Each vehicle's resistance is shared among its bodies by mass, each body's share
        evaluated at its own speed. The constant term is multiplied by tanh(v / vs) so that it
        opposes motion and vanishes at rest.
        """
        p = self.par
        vs = p("sign speed [m/s]")
        out = []
        for veh in self.train.vehicles:
            members = [self._index[n] for n in veh.bodies]
            m_v = sum(mass[j] for j in members)
            a_, b_, c_ = (p(f"{veh.name} Davis {k}") for k in ("a [N]", "b [N s/m]", "c [N s2/m2]"))
            for j in members:
                share = mass[j] / m_v
                out.append((j, share * (a_ * ca.tanh(v[j] / vs) + b_ * v[j] + c_ * v[j] * ca.fabs(v[j]))))
        return out

    def _gravity_forces(self, mass: ca.SX, grad: ca.SX) -> list[ca.SX]:
        """Gravity along the track on each body at its own chainage, m g sin(theta) with the
        gradient tan(theta) (``docs/model.md``, "Gravity")."""
        g = self.par("gravity [m/s2]")
        return [mass[j] * g * grad[j] / ca.sqrt(1.0 + grad[j] ** 2) for j in range(self.nb)]

    def _curving_resistances(self, mass: ca.SX, kappa: ca.SX, v: ca.SX) -> list[ca.SX]:
        """Curving resistance m g C |kappa| of each body on a curve, with ``|kappa|`` smoothed
        (``docs/model.md``, "Curving resistance")."""
        p = self.par
        g, vs, c_curv = p("gravity [m/s2]"), p("sign speed [m/s]"), p("curving coefficient [m]")
        eps = self.options.curvature_abs_eps_per_m
        kappa_abs = ca.sqrt(kappa**2 + eps**2) - eps
        return [mass[j] * g * c_curv * kappa_abs[j] * ca.tanh(v[j] / vs) for j in range(self.nb)]

    def _friction_brake_forces(self, brake: ca.SX, mass: ca.SX, v: ca.SX) -> list[ca.SX]:
        """The demanded friction-brake force shared by mass (braked weight), opposing motion;
        under an adhesion limit each body's share is at most ``mu(v) m g`` (every axle
        braked, the body's weight on them)."""
        vs = self.par("sign speed [m/s]")
        m_total = sum(mass[j] for j in range(self.nb))
        shares = [brake * mass[j] / m_total for j in range(self.nb)]
        if self.adhesion_factor is not None:
            g = self.par("gravity [m/s2]")
            shares = [
                saturate(f, self.adhesion_factor * curtius_kniffler(v[j]) * mass[j] * g)
                for j, f in enumerate(shares)
            ]
        return [f * ca.tanh(v[j] / vs) for j, f in enumerate(shares)]

    def _yaw_moments(
        self, psi: ca.SX, r: ca.SX, s_body: ca.SX, v: ca.SX, accel: ca.SX, kappa: ca.SX
    ) -> list[ca.SX]:
        """Yaw moment N_j of every body, Eqs. (10)-(15)."""
        s_sym = ca.SX.sym("s")
        dkappa_ds = ca.Function("dkappa", [s_sym], [ca.jacobian(self.geometry.curvature_expr(s_sym), s_sym)])
        moments = []
        for j, b in enumerate(self.train.bodies):
            inertia = self.par(f"{b.name} yaw inertia [kg m2]")
            if b.guided:
                # Eq. (10): N_w = J_w s_dot chi_dot, with chi_dot = kappa'(s) s_dot, completed
                # by J_w kappa s_ddot so that the yaw rate equals kappa(s) s_dot exactly and
                # the yaw angle follows the track heading even when the speed changes.
                moments.append(inertia * (dkappa_ds(s_body[j]) * v[j] ** 2 + kappa[j] * accel[j]))
            else:
                moments.append(self._suspension_yaw_moment(j, psi, r) * inertia)  # Eq. (15)
        return moments

    def _suspension_yaw_moment(self, j: int, psi: ca.SX, r: ca.SX) -> ca.SX:
        """Eqs. (11)-(15) without the factor J: the moment on unguided body ``j`` from the
        bodies below it (wheelsets below bogies, bogies below carbodies),
        -k_psi sum dpsi - c_psi sum dpsi_dot."""
        t, p = self.train, self.par
        n_j = ca.SX(0)
        for link in t.links:
            ends = (self._index[link.leading], self._index[link.trailing])
            if j not in ends:
                continue
            other = ends[1] if ends[0] == j else ends[0]
            if _RANK[t.bodies[other].kind] >= _RANK[t.bodies[j].kind]:
                continue
            d_psi = psi[j] - psi[other]  # Eqs. (11), (13)
            d_r = r[j] - r[other]  # Eqs. (12), (14)
            n_j -= p(f"{link.name} k_psi [N m/rad]") * d_psi + p(f"{link.name} c_psi [N m s/rad]") * d_r
        return n_j

    def _build_rhs_functions(
        self, rhs_given_profile: ca.SX, profile: ca.SX, profile_at_bodies: ca.SX
    ) -> None:
        """:attr:`ode_given_profile`, :attr:`ode_with_brake` and :attr:`ode_without_brake`."""
        x, u, brake = self.x, self.u, self.brake
        self.ode_given_profile = ca.Function(
            "ode_given_profile",
            [x, u, brake, self.p, profile],
            [rhs_given_profile],
            ["x", "voltage_V", "brake_N", "p", "profile"],
            ["xdot"],
        )
        rhs = ca.substitute(rhs_given_profile, profile, profile_at_bodies)
        self.ode_with_brake = ca.Function(
            "ode_with_brake", [x, u, brake, self.p], [rhs], ["x", "voltage_V", "brake_N", "p"], ["xdot"]
        )
        self.ode_without_brake = ca.Function(
            "ode_without_brake",
            [x, u, self.p],
            [ca.substitute(rhs, brake, 0)],
            ["x", "voltage_V", "p"],
            ["xdot"],
        )

    def _build_output_function(
        self, outputs: dict[str, ca.SX], profile: ca.SX, profile_at_bodies: ca.SX
    ) -> None:
        """:attr:`outputs`, the forces, currents and positions along a trajectory."""
        self.output_names = list(outputs)
        self.outputs = ca.Function(
            "outputs",
            [self.x, self.u, self.brake, self.p],
            ca.substitute(list(outputs.values()), [profile], [profile_at_bodies]),
            ["x", "voltage_V", "brake_N", "p"],
            self.output_names,
        )

    # ------------------------------------------------------------------ helpers
    def initial_state(self, rear_position_m: float | None = None) -> np.ndarray:
        """The train at rest, springs relaxed, its rear at ``rear_position_m``."""
        rear = self.route.start_rear_position_m if rear_position_m is None else rear_position_m
        offsets = [b.offset_m for b in self.train.bodies]
        x0 = np.zeros(self.nx)
        x0[0] = rear + (max(offsets) - offsets[self.ref])
        if self.options.yaw:
            headings = self.geometry.heading_at(x0[0] + offsets[self.ref] - np.array(offsets))
            x0[self.slices()["psi"]] = headings
        return x0

    def evaluate_outputs(
        self, x: np.ndarray, u: np.ndarray, p: np.ndarray, brake: np.ndarray | None = None
    ) -> dict[str, np.ndarray]:
        """Evaluate every output along a trajectory (``x``: nx-by-N, ``u``, ``brake``: N)."""
        n = x.shape[1]
        brake = np.zeros(n) if brake is None else np.asarray(brake)
        fmap = self.outputs.map(n)
        res = fmap(
            x, np.asarray(u).reshape(1, -1), brake.reshape(1, -1), np.repeat(p.reshape(-1, 1), n, axis=1)
        )
        return {name: np.array(val) for name, val in zip(self.output_names, res, strict=True)}


def _running_sum(terms: list[ca.SX]) -> ca.SX:
    """``0 + terms[0] + terms[1] + ...``, summed left to right."""
    total = ca.SX(0)
    for term in terms:
        total += term
    return total
