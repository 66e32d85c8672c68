"""One transcription of every declared problem: Radau collocation, solved with Ipopt.

* ``N`` intervals of nominal length ``h``; in each, ``d`` Radau points (the last is the
  interval's end, so continuity is built in: the state matrix has ``N d + 1`` columns).
* One SX function holds the residuals, the path inequalities and the stage cost of one
  interval; it is mapped over the intervals (``Function.map``), so the NLP graph has a
  handful of nodes, not one per interval. Its Jacobian and the Hessian of the Lagrangian
  are mapped the same way and summed into the global sparse matrices by constant 0/1
  matrices (:func:`_assemble`, :func:`_scatter`; docs/performance.md: 53 s to 3 s).
* The grid is cut into segments at the problem's events; each segment's intervals are
  ``h`` times its time factor, a variable (fixed at 1 for a fixed final time). The time of
  a collocation point is the window's start plus ``factor * (k h + tau_j h)``, with the
  factor of its own interval: exact with one segment, and where the stage cost does not
  depend on time (references by position).
* States are scaled by the declaration's state scales, the voltage by the width of its
  bounds, the brake by its limit.
* With a drive voltage (:meth:`~rail_ocp.ocp.problem.TrainOcp.drive_voltage`) the
  variable is ``u`` and the voltage ``u + offset(x)`` at every collocation point; the
  voltage's bounds are path inequalities there.
* A problem posed along the track (``TrainOcp(model, independent="distance")``) has the
  same grid in the pseudo-distance sigma (metres; :mod:`rail_ocp.ocp.problem`): the
  intervals' nominal length ``h`` is in metres, the segments' factors are length factors,
  every residual and stage cost is divided by ``w(v) = sqrt(v^2 + v_eps^2)``, and time is
  one more row of the state matrix (the last, scaled by the declaration's time scale),
  with ``dt/dsigma = 1 / w``, starting at 0 at the window's start. An event's time window
  constrains that row at its node, and a stage function's ``t_s`` is the window's start
  plus it (exact, with any number of segments).

This module is the package's one caller of ``nlpsol``. A :class:`Transcription` is built
once for a horizon of ``N`` intervals and solved many times (the windows): its bounds are a
template that is never mutated; :meth:`Transcription.bounds` gives each solve its own copy.
"""

from __future__ import annotations

import functools
import logging
import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from rail_ocp.interrupt import interruptible
from rail_ocp.ocp.problem import TrainOcp
from rail_ocp.ocp.settings import InverseError, IpoptSettings, ipopt_options
from rail_ocp.simulate.integrate import finish_point

__all__ = ["Bounds", "NlpResult", "Transcription", "collocation_coefficients", "transcribe"]

log = logging.getLogger(__name__)


@functools.cache
def collocation_coefficients(degree: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Radau points (with 0 first), derivative matrix C (d+1 x d) and quadrature weights B (d),
    read-only: computed once per degree (an eco run asks for them about a dozen times, 2 ms
    each)."""
    tau = np.append(0.0, ca.collocation_points(degree, "radau"))
    c_mat = np.zeros((degree + 1, degree))
    b_vec = np.zeros(degree)
    for r in range(degree + 1):
        basis = np.poly1d([1.0])
        for q in range(degree + 1):
            if q != r:
                basis *= np.poly1d([1.0, -tau[q]]) / (tau[r] - tau[q])
        deriv = np.polyder(basis)
        for j in range(1, degree + 1):
            c_mat[r, j - 1] = deriv(tau[j])
        if r > 0:
            b_vec[r - 1] = np.polyint(basis)(1.0)
    for a in (tau, c_mat, b_vec):
        a.setflags(write=False)
    return tau, c_mat, b_vec


@dataclass(frozen=True)
class Bounds:
    """One solve's bounds on the variables and the constraints (its own arrays)."""

    lbw: np.ndarray
    ubw: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray


@dataclass(frozen=True)
class NlpResult:
    """One solve's optimum, unscaled.

    ``states`` at every collocation point and at the end (the model's nx by ``N d + 1``),
    the interval ends' times from the horizon's start (``N + 1``), the voltage per
    interval (``N``, or ``N + 1`` interval ends if continuous), the brake per interval (or
    ``None``), the time (or, in distance mode, length) factors of the segments, the time
    of every state column from the horizon's start (``N d + 1``) and, with pointwise
    controls, the track voltage at every column (the first column: the first point's
    control). With a drive voltage (:meth:`TrainOcp.drive_voltage`), ``voltage_V`` holds
    the drive voltage ``u``. ``aux``: the auxiliary controls (:meth:`TrainOcp.control`),
    one row each, per point or per interval as the brake. ``w``, ``lam_w``, ``lam_g``: the
    NLP's own (scaled) variables and Ipopt's multipliers of their bounds and of the
    constraints, to start another solve from (:meth:`Transcription.start_from`).
    """

    states: np.ndarray
    time_s: np.ndarray
    voltage_V: np.ndarray
    brake_N: np.ndarray | None
    time_factors: np.ndarray
    objective: float
    iterations: int
    status: str
    column_time_s: np.ndarray | None = None
    column_voltage_V: np.ndarray | None = None
    aux: np.ndarray | None = None
    w: np.ndarray | None = None
    lam_w: np.ndarray | None = None
    lam_g: np.ndarray | None = None


class _Progress(ca.Callback):
    """Logs Ipopt's iterations (number, objective, constraint violation)."""

    def __init__(self, nx: int, ng: int, every: int = 1) -> None:
        ca.Callback.__init__(self)
        self.nx, self.ng, self.every, self.iteration = nx, ng, every, 0
        self.construct("progress", {})

    def get_n_in(self) -> int:
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ca.nlpsol_out(i)

    def get_name_out(self, i: int) -> str:
        return "ret"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        n = ca.nlpsol_out(i)
        if n in ("f",):
            return ca.Sparsity.scalar()
        if n in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx)
        if n in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng)
        return ca.Sparsity(0, 0)

    def eval(self, arg: list) -> list:
        if self.iteration % self.every == 0:
            g = np.abs(np.array(arg[ca.nlpsol_out().index("g")])).max() if self.ng else 0.0
            log.info("ipopt iter %3d  objective %.6e  max|g| %.2e", self.iteration, float(arg[1]), g)
        self.iteration += 1
        return [0]


@dataclass(frozen=True)
class _Layout:
    """Where each interval's local variables sit in the global vector
    ``w = [vec(Z); V; B; time factors]``."""

    nx: int
    degree: int
    n_int: int
    continuous: bool
    braked: bool
    segment_ends: tuple[int, ...]  # the intervals after which each segment ends (the last: n_int)
    pointwise: bool = False  # a voltage and a brake force at every collocation point
    n_aux: int = 0  # auxiliary controls (TrainOcp.control), per point or per interval as the brake

    @property
    def nvk(self) -> int:
        """Voltages per interval."""
        return self.degree if self.pointwise else (2 if self.continuous else 1)

    @property
    def nbk(self) -> int:
        """Brake forces per interval."""
        return (self.degree if self.pointwise else 1) if self.braked else 0

    @property
    def nak(self) -> int:
        """Auxiliary controls per interval."""
        return self.n_aux * (self.degree if self.pointwise else 1)

    @property
    def na(self) -> int:
        return self.n_int * self.nak

    @property
    def factor_start(self) -> int:
        """The first time (length) factor's index."""
        return self.nz + self.nv + self.nb + self.na

    @property
    def nz(self) -> int:
        return self.nx * (self.n_int * self.degree + 1)

    @property
    def nv(self) -> int:
        if self.pointwise:
            return self.n_int * self.degree
        return self.n_int + 1 if self.continuous else self.n_int

    @property
    def nb(self) -> int:
        return self.n_int * self.nbk

    @property
    def n_segments(self) -> int:
        return len(self.segment_ends)

    @property
    def nw(self) -> int:
        return self.factor_start + self.n_segments

    @property
    def nloc(self) -> int:
        return self.nx * (self.degree + 1) + self.nvk + self.nbk + self.nak + 1

    def segment_of(self) -> np.ndarray:
        """Each interval's segment."""
        return np.searchsorted(np.asarray(self.segment_ends), np.arange(self.n_int), side="right")

    def local(self) -> np.ndarray:
        """``local[:, k]``: the global indices of interval k's local variables."""
        nx, d, nz, nv = self.nx, self.degree, self.nz, self.nv
        nzk, nvk, nbk, nak = nx * (d + 1), self.nvk, self.nbk, self.nak
        v_step = d if self.pointwise else 1
        k = np.arange(self.n_int)[None, :]
        return np.vstack(
            [
                nx * d * k + np.arange(nzk)[:, None],
                nz + v_step * k + np.arange(nvk)[:, None],
                nz + nv + nbk * k + np.arange(nbk)[:, None],
                nz + nv + self.nb + nak * k + np.arange(nak)[:, None],
                self.factor_start + self.segment_of()[None, :],
            ]
        ).astype(np.int64)


class Transcription:
    """A declared problem transcribed for a horizon of ``n_intervals`` intervals.

    Parameters
    ----------
    problem
        The declaration (copied: later changes to it do not reach the NLP).
    n_intervals, interval_s, degree
        The grid: intervals, their nominal length ``h``, Radau points per interval.
    voltage_profile
        ``"piecewise_constant"``, ``"continuous"`` (piecewise linear between the ends) or
        ``"pointwise"``: a voltage and a brake force at every collocation point (a
        control per point, as the states; for controls whose effect must follow the
        state within an interval, such as a voltage that holds a motor's force while its
        back-emf rises).
    ipopt
        Resolved Ipopt settings (:func:`rail_ocp.ocp.defaults.resolve_ipopt`).
    p
        The model's parameter vector.
    name
        The solver's name.
    interval_lengths
        Every interval's nominal length (``N`` values), if not all ``h`` (a grid finer
        where the solution bends, such as at the stops).
    """

    def __init__(
        self,
        problem: TrainOcp,
        n_intervals: int,
        interval_s: float,
        degree: int,
        voltage_profile: str,
        ipopt: IpoptSettings,
        p: np.ndarray,
        name: str = "ocp",
        interval_lengths: np.ndarray | None = None,
    ) -> None:
        self.problem = problem = problem.copy()
        self.p = np.asarray(p, dtype=float)
        model = problem.model
        #: in distance mode, the last row of the state matrix is the time
        self.distance = problem.in_distance
        self.nx_model = model.nx
        self.nx = model.nx + (1 if self.distance else 0)
        self.d, self.h, self.n_int = degree, float(interval_s), int(n_intervals)
        if voltage_profile not in ("piecewise_constant", "continuous", "pointwise"):
            raise InverseError(f"unknown voltage profile {voltage_profile!r}")
        self.voltage_profile = voltage_profile
        self.continuous = voltage_profile == "continuous"
        self.pointwise = voltage_profile == "pointwise"
        self.braked = problem.braked
        self.scale = (
            np.append(problem.state_scale, problem.time_scale_s) if self.distance else problem.state_scale
        )
        self.v_scale, self.b_scale = problem.voltage_scale_V, problem.brake_scale_N
        # events at the end first, then those that cut the grid, in the order of their nodes
        self.events = sorted(
            problem.events, key=lambda e: -1 if e.after_intervals is None else e.after_intervals
        )
        cuts = sorted({e.after_intervals for e in self.events if e.after_intervals is not None})
        if cuts and cuts[-1] >= self.n_int:
            raise InverseError(f"an event after {cuts[-1]} intervals lies beyond the horizon of {self.n_int}")
        self.layout = _Layout(
            self.nx,
            degree,
            self.n_int,
            self.continuous,
            self.braked,
            (*cuts, self.n_int),
            self.pointwise,
            len(problem.aux_controls),
        )
        self.tau, c_mat, b_vec = collocation_coefficients(degree)
        if interval_lengths is None:
            #: every interval's nominal length
            self.h_k = np.full(self.n_int, self.h)
            self.t_grid = self.h * np.arange(self.n_int)
        else:
            self.h_k = np.asarray(interval_lengths, dtype=float)
            if self.h_k.shape != (self.n_int,) or not np.all(self.h_k > 0):
                raise InverseError(f"interval lengths must be {self.n_int} positive numbers")
            self.t_grid = np.concatenate([[0.0], np.cumsum(self.h_k[:-1])])
        #: the horizon's nominal length
        self.total = float(self.h_k.sum()) if interval_lengths is not None else self.n_int * self.h
        t_col = (self.t_grid[:, None] + self.h_k[:, None] * self.tau[None, 1:]).ravel()
        #: every state column's local time (distance mode: sigma) at factor 1
        self.t_points = np.concatenate([[0.0], t_col])
        #: every voltage's local time (sigma) at factor 1 (interval ends, or midpoints)
        if self.pointwise:
            self.t_voltage = t_col
        elif self.continuous:
            self.t_voltage = np.append(self.t_grid, self.total)
        else:
            self.t_voltage = self.t_grid + 0.5 * self.h_k
        finish_body, _ = finish_point(model)
        self.finish_body = finish_body
        t0 = time.perf_counter()
        nlp, custom, n_res, n_eq = self._build(c_mat, b_vec)
        self._template = self._bounds_template(n_res, n_eq)
        opts = ipopt_options(ipopt) | custom
        if log.isEnabledFor(logging.DEBUG):
            opts["iteration_callback"] = _Progress(self.layout.nw, int(nlp["g"].numel()))
        try:
            self.solver = ca.nlpsol(name, "ipopt", nlp, opts)
        except RuntimeError as exc:
            raise InverseError(f"cannot set up Ipopt: {str(exc).splitlines()[-1]}") from None
        self.build_time_s = time.perf_counter() - t0
        self.n_variables = self.layout.nw
        self.n_constraints = int(nlp["g"].numel())

    # ------------------------------------------------------------------ building
    def _stage_function(self) -> tuple[ca.Function, int, int]:
        """The declaration's stage costs and path expressions as one SX function of
        ``(x, voltage, brake, auxiliary controls, t, p)``."""
        pr = self.problem
        costs = [c.integrand for c in pr.costs] or [ca.SX(0)]
        paths = []
        for c in pr.constraints:
            if np.isfinite(c.upper):
                paths.append(c.expression / c.scale - c.upper / c.scale)
            if np.isfinite(c.lower):
                paths.append(c.lower / c.scale - c.expression / c.scale)
        fn = ca.Function(
            "stage",
            [pr.x, pr.voltage_V, pr.brake_N, pr.aux_vector, pr.t_s, pr.p],
            [ca.vertcat(*costs), ca.vertcat(*paths) if paths else ca.SX(0, 1)],
        )
        return fn, len(costs), len(paths)

    def _build(
        self, c_mat: np.ndarray, b_vec: np.ndarray
    ) -> tuple[dict[str, ca.MX], dict[str, Any], int, int]:
        pr, lay = self.problem, self.layout
        model = pr.model
        nx, d, n_int = self.nx, self.d, self.n_int
        scale, tau = self.scale, self.tau
        stage, n_costs, _ = self._stage_function()
        cost_scales = [c.scale for c in pr.costs] or [1.0]
        nvk, nbk, nak, n_aux = lay.nvk, lay.nbk, lay.nak, lay.n_aux
        nzk = nx * (d + 1)
        aux_scale = ca.DM([a.scale for a in pr.aux_controls]) if n_aux else ca.DM(0, 1)
        offset = (
            None
            if pr.voltage_offset_V is None
            else ca.Function("voltage_offset", [pr.x], [pr.voltage_offset_V])
        )
        # [scaled start state; scaled Radau states; voltage(s); brake; time factor]
        wk = ca.SX.sym("wk", lay.nloc)
        k_h = ca.SX.sym("k_h")  # start of the interval at time factor 1, from the window's start
        h_nom = ca.SX.sym("h_nom")  # the interval's nominal length
        t_w = ca.SX.sym("t_w")  # start time of the window
        ps = ca.SX.sym("p", model.p.numel())
        zk = ca.reshape(wk[:nzk], nx, d + 1)
        vk = wk[nzk : nzk + nvk]
        brake_k = self.b_scale * wk[nzk + nvk : nzk + nvk + nbk] if self.braked else ca.SX.zeros(1)
        aux_k = wk[nzk + nvk + nbk : nzk + nvk + nbk + nak]
        hk = h_nom * wk[-1]  # the interval's length
        cols = [zk[:, j] * scale for j in range(d + 1)]
        nxm = self.nx_model
        residuals, inequalities = [], []
        taylor_residuals, taylor_syms, taylor_values = [], [], []
        cost = [ca.SX(0)] * n_costs
        for j in range(1, d + 1):
            x_j = cols[j][:nxm]
            if self.distance:
                t_j = t_w + cols[j][nxm]
                # dt/dsigma = 1 / w(v): every rate along sigma is the rate in time over w
                per_w = 1.0 / ca.sqrt(x_j[pr.speed_index] ** 2 + pr.rest_speed_mps**2)
            else:
                t_j = t_w + wk[-1] * k_h + tau[j] * hk
                per_w = ca.SX(1.0)
            if self.pointwise:
                volt, brake_j = self.v_scale * vk[j - 1], brake_k[j - 1 if self.braked else 0]
            else:
                volt = self.v_scale * (vk[0] + tau[j] * (vk[1] - vk[0]) if self.continuous else vk[0])
                brake_j = brake_k[0]
            if offset is not None:
                volt = volt + offset(x_j)
                v_lo, v_hi = pr.bounds["voltage_V"]
                width = max(v_hi - v_lo, 1.0)
                inequalities.append(ca.vertcat((volt - v_hi) / width, (v_lo - volt) / width))
            slope = sum(c_mat[r, j - 1] * cols[r] for r in range(d + 1))
            f_j = model.ode_with_brake(x_j, volt, brake_j, ps)
            # the same rates for the derivatives, one table call per body (see profiles_taylor)
            prof_j, syms_j, values_j = model.geometry.profiles_taylor(model.body_positions_expr(x_j))
            f_j_taylor = model.ode_given_profile(x_j, volt, brake_j, ps, prof_j)
            if self.distance:
                f_j, f_j_taylor = ca.vertcat(f_j, 1.0), ca.vertcat(f_j_taylor, 1.0)
            residuals.append((slope - hk * per_w * f_j) / scale)
            taylor_residuals.append((slope - hk * per_w * f_j_taylor) / scale)
            taylor_syms.append(syms_j)
            taylor_values.append(values_j)
            first = (j - 1) * n_aux if self.pointwise else 0
            aux_j = aux_scale * aux_k[first : first + n_aux] if n_aux else ca.SX(0, 1)
            integrands, paths = stage(x_j, volt, brake_j, aux_j, t_j, ps)
            for c in range(n_costs):
                cost[c] = cost[c] + b_vec[j - 1] * hk * per_w * integrands[c]
            if paths.numel():
                inequalities.append(paths)
        n_eq = nx * d
        res_k = ca.vertcat(*residuals, *inequalities)
        nres = res_k.numel()
        cost_k = sum(cost[c] / cost_scales[c] for c in range(n_costs))
        lam_f, lam_k = ca.SX.sym("lam_f"), ca.SX.sym("lam_k", nres)
        res_taylor = ca.vertcat(*taylor_residuals, *inequalities)
        jac_k, hess_k = ca.substitute(
            [
                ca.jacobian(res_taylor, wk),
                ca.triu(ca.hessian(lam_f * cost_k + ca.dot(lam_k, res_taylor), wk)[0]),
            ],
            [ca.vertcat(*taylor_syms)],
            [ca.vertcat(*taylor_values)],
        )
        ins = [wk, k_h, h_nom, t_w, ps]
        interval = ca.Function("interval", ins, [res_k, cost_k]).map(n_int, "serial")
        jac_fn = ca.Function("interval_jac", ins, [jac_k]).map(n_int, "serial")
        grad_fn = ca.Function("interval_grad", ins, [cost_k, ca.gradient(cost_k, wk)]).map(n_int, "serial")
        hess_fn = ca.Function("interval_hess", [*ins, lam_f, lam_k], [hess_k]).map(n_int, "serial")

        nz, nv, nw = lay.nz, lay.nv, lay.nw
        local = lay.local()
        self._local = local
        w = ca.MX.sym("w", nw)
        pm = ca.MX.sym("p", model.p.numel())
        t_off = ca.MX.sym("t0")  # start time of the window
        targets = ca.MX.sym("targets", len(self.events))  # the events' chainages
        g_term = self._event_rows(w, t_off, targets)
        n_term = g_term.numel()
        lam_f_mx = ca.MX.sym("lam_f")
        lam_g_mx = ca.MX.sym("lam_g", nres * n_int + n_term)
        w_loc = ca.reshape(w[local.ravel(order="F").tolist()], lay.nloc, n_int)
        args = [
            w_loc,
            ca.DM(self.t_grid.reshape(1, -1)),
            ca.DM(self.h_k.reshape(1, -1)),
            ca.repmat(t_off, 1, n_int),
            ca.repmat(pm, 1, n_int),
        ]
        res, cost_blocks = interval(*args)
        vv = w[nz : nz + nv]
        weight = pr.control_change_weight
        diff = _difference_matrix(nv)
        reg_hess = 2.0 * weight * ca.mtimes(diff.T, diff)  # constant, sparse
        g = ca.vertcat(ca.vec(res), g_term)

        # Jacobian: interval k owns rows k*nres..; each block entry lands on one global entry.
        jac_blocks = jac_fn(*args)
        cost_only, grad_blocks = grad_fn(*args)
        objective_f = ca.sum2(cost_only) + weight * ca.sumsqr(ca.mtimes(diff, vv))
        jr, jc = (np.array(a) for a in ca.Sparsity(jac_fn.sparsity_out(0)).get_triplet())
        k_of = jc // lay.nloc
        jac_sp, jac_sel = _assemble(jr + nres * k_of, local[jc % lay.nloc, k_of], nres * n_int, nw)
        jac_g = ca.MX(jac_sp, ca.mtimes(jac_sel, jac_blocks.nz[:]) if jac_blocks.nnz() else 0)
        if n_term:  # the events are linear in w: no Hessian term
            jac_g = ca.vertcat(jac_g, ca.jacobian(g_term, w))
        grad_f = ca.mtimes(_scatter(local.ravel(order="F"), nw), ca.vec(grad_blocks))
        grad_f[nz : nz + nv] += ca.mtimes(reg_hess, vv)
        objective = ca.sum2(cost_blocks) + weight * ca.sumsqr(ca.mtimes(diff, vv))

        # Hessian of the Lagrangian, upper triangle: blocks overlap at shared states (and a
        # segment's intervals share its time factor), so sum.
        hess_blocks = hess_fn(*args, lam_f_mx, ca.reshape(lam_g_mx[: nres * n_int], nres, n_int))
        hr, hc = (np.array(a) for a in ca.Sparsity(hess_fn.sparsity_out(0)).get_triplet())
        k_of = hc // lay.nloc
        gr, gc = local[hr, k_of], local[hc % lay.nloc, k_of]
        reg_upper = ca.triu(reg_hess)
        reg_r, reg_c = (np.array(a, dtype=np.int64) for a in reg_upper.sparsity().get_triplet())
        all_r = np.concatenate([np.minimum(gr, gc), nz + reg_r])
        all_c = np.concatenate([np.maximum(gr, gc), nz + reg_c])
        hess_sp, hess_sel = _assemble(all_r, all_c, nw, nw)
        entries = ca.vertcat(hess_blocks.nz[:], lam_f_mx * ca.DM(reg_upper.nonzeros()))
        hess_l = ca.MX(hess_sp, ca.mtimes(hess_sel, entries))

        fun_opts = {"always_inline": False}
        pn = ca.vertcat(pm, t_off, targets)
        custom = {
            "grad_f": ca.Function(
                "nlp_grad_f", [w, pn], [objective_f, grad_f], ["x", "p"], ["f", "grad_f_x"], fun_opts
            ),
            "jac_g": ca.Function("nlp_jac_g", [w, pn], [g, jac_g], ["x", "p"], ["g", "jac_g_x"], fun_opts),
            "hess_lag": ca.Function(
                "nlp_hess_l",
                [w, pn, lam_f_mx, lam_g_mx],
                [hess_l],
                ["x", "p", "lam_f", "lam_g"],
                ["hess_gamma_x_x"],
            ),
        }
        self._n_res = nres
        return {"x": w, "p": pn, "f": objective, "g": g}, custom, nres, n_eq

    def _node_column(self, after_intervals: int | None) -> int:
        """The state matrix's column of an event's node."""
        k = self.n_int if after_intervals is None else after_intervals
        return k * self.d

    def _event_rows(self, w: ca.MX, t_off: ca.MX, targets: ca.MX) -> ca.MX:
        """The events' constraints: every event's chainage, then the time windows and the
        speed bounds, in the events' order."""
        pr, lay, nx = self.problem, self.layout, self.nx
        scale = self.scale
        positions = ca.Function("positions", [pr.x], [pr.positions_m])
        factors = w[lay.factor_start :]
        seg_lengths = np.add.reduceat(self.h_k, np.array([0, *lay.segment_ends[:-1]], dtype=np.int64))
        rows, times, speeds = [], [], []
        for n, event in enumerate(self.events):
            col = self._node_column(event.after_intervals)
            x_node = w[nx * col : nx * (col + 1)] * scale
            body = self.finish_body if event.body is None else event.body
            rows.append((positions(x_node[: self.nx_model])[body] - targets[n]) / scale[0])
            if event.time_s is not None and self.distance:
                times.append((t_off + x_node[-1]) / scale[-1])
            elif event.time_s is not None:
                k = self.n_int if event.after_intervals is None else event.after_intervals
                n_seg = int(np.searchsorted(lay.segment_ends, k)) + 1
                times.append((t_off + ca.dot(ca.DM(seg_lengths[:n_seg]), factors[:n_seg])) / self.total)
            if event.speed_mps is not None:
                speeds.append(x_node[pr.speed_index] / scale[pr.speed_index])
        return ca.vertcat(*rows, *times, *speeds) if rows else ca.MX(0, 1)

    def _bounds_template(self, n_res: int, n_eq: int) -> Bounds:
        """The bounds every solve starts from (read-only)."""
        pr, lay = self.problem, self.layout
        nz, nv, nb = lay.nz, lay.nv, lay.nb
        lbw = np.full(lay.nw, -np.inf)
        ubw = np.full(lay.nw, np.inf)
        v_lo, v_hi = pr.bounds["voltage_V"]
        if pr.voltage_offset_V is not None:  # the voltage's bounds are path inequalities
            v_lo, v_hi = v_lo - v_hi, v_hi - v_lo
        lbw[nz : nz + nv], ubw[nz : nz + nv] = v_lo / self.v_scale, v_hi / self.v_scale
        if self.braked:
            b_lo, b_hi = pr.bounds["brake_N"]
            lbw[nz + nv : nz + nv + nb], ubw[nz + nv : nz + nv + nb] = (
                b_lo / self.b_scale,
                b_hi / self.b_scale,
            )
        first = nz + nv + nb
        for n, a in enumerate(pr.aux_controls):
            lbw[first + n : lay.factor_start : lay.n_aux] = a.lower / a.scale
            ubw[first + n : lay.factor_start : lay.n_aux] = a.upper / a.scale
        lbw[lay.factor_start :], ubw[lay.factor_start :] = pr.final_time_factor
        z_lb = lbw[:nz].reshape(self.nx, -1, order="F")  # views: writing them writes lbw
        z_ub = ubw[:nz].reshape(self.nx, -1, order="F")
        rows = pr.current_rows
        if pr.model.train.rectifier:
            z_lb[rows, 1:] = 0.0  # a rectified generator drives no current back
        if pr.model.train.current_max_A is not None:
            z_ub[rows, 1:] = pr.model.train.current_max_A / self.scale[rows, None]
        if "current_A" in pr.bounds:
            lo, hi = pr.bounds["current_A"]
            z_lb[rows, 1:] = np.maximum(z_lb[rows, 1:], lo / self.scale[rows, None])
            z_ub[rows, 1:] = np.minimum(z_ub[rows, 1:], hi / self.scale[rows, None])
        lbw[: self.nx] = ubw[: self.nx] = self._initial_column(pr.initial_state)
        lbg = [np.tile(np.concatenate([np.zeros(n_eq), np.full(n_res - n_eq, -np.inf)]), self.n_int)]
        ubg = [np.zeros(n_res * self.n_int)]
        lbg.append(np.zeros(len(self.events)))
        ubg.append(np.array([np.inf if e.passed else 0.0 for e in self.events]))
        duration = self.scale[-1] if self.distance else self.total
        windows = [e.time_s for e in self.events if e.time_s is not None]
        lbg.append(np.array([lo / duration for lo, _ in windows]))
        ubg.append(np.array([hi / duration for _, hi in windows]))
        speeds = [e.speed_mps for e in self.events if e.speed_mps is not None]
        v_unit = self.scale[pr.speed_index]
        lbg.append(np.array([lo / v_unit for lo, _ in speeds]))
        ubg.append(np.array([hi / v_unit for _, hi in speeds]))
        out = Bounds(lbw, ubw, np.concatenate(lbg), np.concatenate(ubg))
        for a in (out.lbw, out.ubw, out.lbg, out.ubg):
            a.setflags(write=False)
        return out

    def _initial_column(self, state: np.ndarray) -> np.ndarray:
        """The scaled first column of the state matrix for a model state (distance mode:
        with the time 0 of the window's start)."""
        state = np.asarray(state, dtype=float)
        if self.distance and state.shape == (self.nx_model,):
            state = np.append(state, 0.0)
        return state / self.scale

    # ------------------------------------------------------------------ solving
    @property
    def n_segments(self) -> int:
        """Number of segments (each with its own time factor)."""
        return self.layout.n_segments

    @property
    def interval_factor_index(self) -> np.ndarray:
        """Each interval's time factor, as an index into :attr:`NlpResult.time_factors`."""
        return self.layout.segment_of()

    def bounds(
        self,
        initial_state: np.ndarray | None = None,
        time_factors: list[tuple[float, float]] | None = None,
        free_events: tuple[int, ...] = (),
    ) -> Bounds:
        """A solve's own bounds: the template's, with the horizon's initial state, the
        segments' time-factor bounds and the events (by their index in :attr:`events`)
        whose chainage is left free."""
        lbw, ubw = self._template.lbw.copy(), self._template.ubw.copy()
        lbg, ubg = self._template.lbg.copy(), self._template.ubg.copy()
        if initial_state is not None:
            lbw[: self.nx] = ubw[: self.nx] = self._initial_column(initial_state)
        if time_factors is not None:
            first = self.layout.factor_start
            for n, (lo, hi) in enumerate(time_factors):
                lbw[first + n], ubw[first + n] = lo, hi
        row0 = self._n_res * self.n_int
        for n in free_events:
            lbg[row0 + n], ubg[row0 + n] = -np.inf, np.inf
        return Bounds(lbw, ubw, lbg, ubg)

    def path_rows(self, index: int) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The constraint rows of the declaration's path constraint number ``index`` (in
        ``problem.constraints``) at every collocation point, ``(N, d)`` arrays: its upper
        side's rows, ``expression / scale - upper / scale <= 0``, and its lower side's,
        ``lower / scale - expression / scale <= 0`` (``None`` for a side without a bound).
        Raising a row's upper bound in :meth:`bounds`' ``ubg`` above 0 widens that side at
        that point, lowering it below 0 tightens it."""
        constraints = self.problem.constraints
        sides = [int(np.isfinite(c.upper)) + int(np.isfinite(c.lower)) for c in constraints]
        offset = 0 if self.problem.voltage_offset_V is None else 2  # the drive voltage's rows first
        per_point = offset + sum(sides)
        n_eq = self.nx * self.d
        if per_point * self.d != self._n_res - n_eq:
            raise InverseError("the path rows do not match the transcription's layout")
        first = offset + sum(sides[:index])
        base = (
            np.arange(self.n_int)[:, None] * self._n_res
            + n_eq
            + per_point * np.arange(self.d)[None, :]
            + first
        )
        has_upper = bool(np.isfinite(constraints[index].upper))
        upper = base if has_upper else None
        lower = base + int(has_upper) if np.isfinite(constraints[index].lower) else None
        return upper, lower

    def guess(
        self,
        states: np.ndarray,
        voltage_V: np.ndarray,
        brake_N: np.ndarray | None,
        time_factors: np.ndarray,
        time_s: np.ndarray | None = None,
        aux: np.ndarray | None = None,
    ) -> np.ndarray:
        """The NLP's variables of a guess (the model's unscaled states at every column,
        the voltages, the brake per interval, the segments' time or length factors; in
        distance mode also ``time_s``, the time of every column from the horizon's start)."""
        states = np.asarray(states, dtype=float)
        if self.distance:
            if time_s is None:
                raise InverseError("a guess in distance mode needs the time of every state column")
            states = np.vstack([states[: self.nx_model], np.asarray(time_s, dtype=float)[None, :]])
        parts = [(states / self.scale[:, None]).ravel(order="F"), np.asarray(voltage_V) / self.v_scale]
        if self.braked:
            parts.append(np.zeros(self.layout.nb) if brake_N is None else np.asarray(brake_N) / self.b_scale)
        if self.layout.n_aux:
            scales = np.array([a.scale for a in self.problem.aux_controls])
            if aux is None:  # inside the bounds, nearest 0
                aux = np.array([np.clip(0.0, a.lower, a.upper) for a in self.problem.aux_controls])
                aux = np.repeat(aux[:, None], self.layout.na // self.layout.n_aux, axis=1)
            parts.append((np.asarray(aux, dtype=float) / scales[:, None]).ravel(order="F"))
        parts.append(np.asarray(time_factors, dtype=float))
        return np.concatenate(parts)

    def _point_sigma(self, time_factors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Every state column's coordinate (time, or sigma) at the given factors, and every
        column's quadrature weight (a Radau point's ``b_j h_k``; the first column: the
        last point's weight of the first interval)."""
        h_k = self.h_k * np.asarray(time_factors)[self.interval_factor_index]
        starts = np.concatenate([[0.0], np.cumsum(h_k[:-1])])
        _, _, b_vec = collocation_coefficients(self.d)
        at = (starts[:, None] + h_k[:, None] * self.tau[None, 1:]).ravel()
        weight = (h_k[:, None] * b_vec[None, :]).ravel()
        return np.concatenate([[0.0], at]), np.concatenate([[weight[self.d - 1]], weight])

    def _polynomial_at(self, z: np.ndarray, time_factors: np.ndarray, at: np.ndarray) -> np.ndarray:
        """The collocation polynomials of the state columns ``z`` (rows: states) at the
        coordinates ``at`` (each in the interval that holds it)."""
        h_k = self.h_k * np.asarray(time_factors)[self.interval_factor_index]
        starts = np.concatenate([[0.0], np.cumsum(h_k[:-1])])
        k = np.clip(np.searchsorted(starts, at, side="right") - 1, 0, self.n_int - 1)
        tau = (at - starts[k]) / h_k[k]
        basis = np.ones((self.d + 1, at.size))
        for r in range(self.d + 1):
            for q in range(self.d + 1):
                if q != r:
                    basis[r] *= (tau - self.tau[q]) / (self.tau[r] - self.tau[q])
        cols = self.d * k[None, :] + np.arange(self.d + 1)[:, None]  # (d + 1, points)
        return np.einsum("rp,irp->ip", basis, z[:, cols])

    def start_from(
        self, other: Transcription, result: NlpResult
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The primal-dual point ``(w, lam_w, lam_g)`` of ``result``, an optimum of
        ``other`` (the same declaration, pointwise controls, on a grid this one refines:
        the same segments, this grid's nominal lengths ``other``'s actual ones), carried
        onto this grid for a warm start.

        The states are the old collocation polynomials at the new columns; every other
        quantity is interpolated linearly along the coordinate (time or sigma), channel by
        channel (a control, a residual's state, a path constraint), as a density: the
        collocation residuals' multipliers over their point's Radau weight ``b_j`` (they
        estimate the costate), the path constraints' and the bounds'
        multipliers over ``b_j h_k`` (they scale with the quadrature weight, as the
        integrand they balance). Where the grids agree the values are copied. The state
        scales may differ: the variables and multipliers are carried unscaled. The
        segments' factors start at 1 (this grid's lengths are the optimum's), the events'
        multipliers are copied."""
        if not (self.pointwise and other.pointwise) or self.n_segments != other.n_segments:
            raise InverseError("a warm start between grids needs pointwise controls and the same segments")
        if result.w is None or result.lam_w is None or result.lam_g is None:
            raise InverseError("a warm start between grids needs the optimum's multipliers")
        old_lay, new_lay = other.layout, self.layout
        nx, d = self.nx, self.d
        old_at, old_weight = other._point_sigma(result.time_factors)
        new_at, new_weight = self._point_sigma(np.ones(self.n_segments))
        _, _, b_vec = collocation_coefficients(d)

        def carry(
            values: np.ndarray, old_w: np.ndarray, new_w: np.ndarray, at_old: np.ndarray, at_new: np.ndarray
        ) -> np.ndarray:
            """Rows of ``values`` (one channel each) at ``at_old``, as densities per weight."""
            return np.vstack([np.interp(at_new, at_old, row / old_w) * new_w for row in values])

        w = np.zeros(new_lay.nw)
        lam_w = np.zeros(new_lay.nw)
        # states at every column, unscaled (the multipliers of scaled variables scale with them)
        ratio = self.scale / other.scale
        z_old = result.w[: old_lay.nz].reshape(nx, -1, order="F")
        lz_old = result.lam_w[: old_lay.nz].reshape(nx, -1, order="F")
        w[: new_lay.nz] = (other._polynomial_at(z_old, result.time_factors, new_at) / ratio[:, None]).ravel(
            order="F"
        )
        lz = carry(lz_old, old_weight, new_weight, old_at, new_at) * ratio[:, None]
        lam_w[: new_lay.nz] = lz.ravel(order="F")
        # the controls at every Radau point: voltage, brake, then the auxiliary controls
        split = 1 + int(self.braked)
        old_first = old_lay.nz + old_lay.nv + old_lay.nb

        def controls(values: np.ndarray) -> np.ndarray:
            own = values[old_lay.nz : old_first].reshape(split, -1)
            aux = values[old_first : old_lay.factor_start].reshape(old_lay.n_aux, own.shape[1], order="F")
            return np.vstack([own, aux])

        old_ctrl, old_lctrl = controls(result.w), controls(result.lam_w)
        pts_old, pts_new = old_at[1:], new_at[1:]
        ctrl = carry(old_ctrl, np.ones_like(pts_old), np.ones_like(pts_new), pts_old, pts_new)
        lctrl = carry(old_lctrl, old_weight[1:], new_weight[1:], pts_old, pts_new)
        first = new_lay.nz + new_lay.nv + new_lay.nb
        for rows, target in ((ctrl, w), (lctrl, lam_w)):
            target[new_lay.nz : first] = rows[:split].ravel()
            target[first : new_lay.factor_start] = rows[split:].ravel(order="F")
        w[new_lay.factor_start :] = 1.0
        # the constraints: each interval's residuals (state i at point j), then its path
        # inequalities (m per point), then the events
        nres, n_eq = self._n_res, nx * d
        m = (nres - n_eq) // d

        def rows_of(lam: np.ndarray, n_int: int) -> tuple[np.ndarray, np.ndarray]:
            block = lam[: nres * n_int].reshape(n_int, nres)
            res = block[:, :n_eq].reshape(n_int * d, nx).T  # state i at every point, in order
            ineq = block[:, n_eq:].reshape(n_int * d, m).T
            return res, ineq

        res_old, ineq_old = rows_of(result.lam_g, other.n_int)
        b_old, b_new = np.tile(b_vec, other.n_int), np.tile(b_vec, self.n_int)
        res_new = carry(res_old, b_old, b_new, pts_old, pts_new) * ratio[:, None]
        ineq_new = carry(ineq_old, old_weight[1:], new_weight[1:], pts_old, pts_new)
        block = np.hstack([res_new.T.reshape(self.n_int, n_eq), ineq_new.T.reshape(self.n_int, nres - n_eq)])
        lam_g = np.concatenate([block.ravel(), result.lam_g[nres * other.n_int :]])
        return w, lam_w, lam_g

    def solve(
        self,
        w0: np.ndarray,
        bounds: Bounds,
        t0_s: float = 0.0,
        event_positions_m: np.ndarray | None = None,
        where: str = "",
        lam_w0: np.ndarray | None = None,
        lam_g0: np.ndarray | None = None,
    ) -> NlpResult:
        """Solve from the guess ``w0`` (clipped into the bounds), and from the multipliers
        ``lam_w0``, ``lam_g0`` if given (used by Ipopt with ``warm_start_init_point``);
        ``where`` names the horizon in the error message.

        Raises
        ------
        InverseError
            If Ipopt does not report success (the message names its status).
        """
        targets = (
            np.array([e.position_m for e in self.events]) if event_positions_m is None else event_positions_m
        )
        lay = self.layout
        w0 = np.clip(w0, bounds.lbw, bounds.ubw)
        duals = {} if lam_w0 is None else {"lam_x0": lam_w0}
        if lam_g0 is not None:
            duals["lam_g0"] = lam_g0
        with interruptible():  # Ctrl-C in Ipopt is a KeyboardInterrupt, not a failed solve
            sol = self.solver(
                x0=w0,
                p=np.concatenate([self.p, [t0_s], np.asarray(targets, dtype=float)]),
                lbx=bounds.lbw,
                ubx=bounds.ubw,
                lbg=bounds.lbg,
                ubg=bounds.ubg,
                **duals,
            )
        st = self.solver.stats()
        if not st["success"]:
            raise InverseError(
                f"Ipopt did not converge{where}: status {st['return_status']} after {st['iter_count']} iterations"
            )
        wopt = np.array(sol["x"]).ravel()
        z = wopt[: lay.nz].reshape(self.nx, -1, order="F") * self.scale[:, None]
        # Ipopt relaxes bounds by a relative 1e-8 (bound_relax_factor): the controls are put
        # back inside theirs, so that no sample of a brake force is negative.
        wopt[lay.nz :] = np.clip(wopt[lay.nz :], bounds.lbw[lay.nz :], bounds.ubw[lay.nz :])
        v = wopt[lay.nz : lay.nz + lay.nv] * self.v_scale
        b = wopt[lay.nz + lay.nv : lay.nz + lay.nv + lay.nb] * self.b_scale if self.braked else None
        factors = wopt[lay.factor_start :]
        aux = None
        if lay.n_aux:
            scales = np.array([a.scale for a in self.problem.aux_controls])
            aux = wopt[lay.nz + lay.nv + lay.nb : lay.factor_start].reshape(lay.n_aux, -1, order="F")
            aux = aux * scales[:, None]
        column_voltage_V = None  # the first column takes the first point's control
        if self.pointwise:
            column_voltage_V = np.concatenate([v[:1], v])
        elif not self.continuous:
            column_voltage_V = np.concatenate([v[:1], np.repeat(v, self.d)])
        if column_voltage_V is not None and self.problem.voltage_offset_V is not None:
            offset = ca.Function("offset", [self.problem.x], [self.problem.voltage_offset_V])
            column_voltage_V += np.array(offset.map(z.shape[1])(z[: self.nx_model])).ravel()
        if self.distance:
            column_time_s = z[-1] - z[-1, 0]
            z = z[: self.nx_model]
            ends_s = column_time_s[:: self.d]
        else:
            h_k = self.h_k * factors[self.interval_factor_index]
            ends_s = np.concatenate([[0.0], np.cumsum(h_k)])
            inner = ends_s[:-1, None] + h_k[:, None] * self.tau[None, 1:]
            column_time_s = np.concatenate([[0.0], inner.ravel()])
        return NlpResult(
            states=z,
            time_s=ends_s,
            voltage_V=v,
            brake_N=b,
            time_factors=factors,
            objective=float(sol["f"]),
            iterations=int(st["iter_count"]),
            status=st["return_status"],
            column_time_s=column_time_s,
            column_voltage_V=column_voltage_V,
            aux=aux,
            w=wopt,
            lam_w=np.array(sol["lam_x"]).ravel(),
            lam_g=np.array(sol["lam_g"]).ravel(),
        )


def transcribe(
    problem: TrainOcp,
    n_intervals: int,
    interval_s: float,
    degree: int,
    ipopt: IpoptSettings,
    voltage_profile: str = "piecewise_constant",
    p: np.ndarray | None = None,
    interval_lengths: np.ndarray | None = None,
) -> Transcription:
    """The declared problem as one NLP of ``n_intervals`` Radau intervals (see :class:`Transcription`)."""
    return Transcription(
        problem,
        n_intervals,
        interval_s,
        degree,
        voltage_profile,
        ipopt,
        problem.model.p0 if p is None else p,
        interval_lengths=interval_lengths,
    )


def _difference_matrix(n: int) -> ca.DM:
    """Sparse ``D`` with ``(D v)_k = v_{k+1} - v_k``."""
    rows = np.repeat(np.arange(n - 1), 2)
    cols = np.stack([np.arange(n - 1), np.arange(1, n)], axis=1).ravel()
    vals = np.tile([-1.0, 1.0], n - 1)
    return ca.DM.triplet(rows.tolist(), cols.tolist(), ca.DM(vals), n - 1, n)


def _assemble(rows: np.ndarray, cols: np.ndarray, nrow: int, ncol: int) -> tuple[ca.Sparsity, ca.DM]:
    """Sparsity of the global matrix with entries at (rows, cols), and the 0/1 matrix that
    sums the block entries (in the given order) into its nonzeros (column-major)."""
    key = cols.astype(np.int64) * nrow + rows
    uniq, inverse = np.unique(key, return_inverse=True)
    sp = ca.Sparsity.triplet(nrow, ncol, (uniq % nrow).tolist(), (uniq // nrow).tolist())
    sel = ca.DM.triplet(inverse.tolist(), list(range(len(key))), ca.DM.ones(len(key)), len(uniq), len(key))
    return sp, sel


def _scatter(targets: np.ndarray, n: int) -> ca.DM:
    """0/1 matrix adding entries into positions ``targets`` of an ``n``-vector."""
    return ca.DM.triplet(
        targets.tolist(), list(range(len(targets))), ca.DM.ones(len(targets)), n, len(targets)
    )
