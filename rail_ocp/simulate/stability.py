"""Stability of the feedback IS loop, tested rather than assumed.

The paper says that "instability due to the use of feedback is not an issue for this
application". Here the closed loop, model plus ``V = K (v_ref - v)`` (Eq. 17), is
linearised at the steady state of a route section, and its eigenvalues and critical gain
are computed, with and without the motor-current dynamics (Eq. 6). Without them the
current is taken as quasi-steady, ``L -> 0``: the Schur complement of the current block.

In simulation, a loop past its critical gain with the controller's limits applied ends in
a limit cycle: the voltage chatters between its limits, or between one limit and a level
inside them. :func:`detect_limit_cycle` reports that instead of a mean.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import casadi as ca
import numpy as np

from rail_ocp.interrupt import interruptible
from rail_ocp.model.solution import Solution
from rail_ocp.model.steady import feedback_steady
from rail_ocp.model.train_model import TrainModel

__all__ = ["LimitCycle", "LoopAnalysis", "analyse_loop", "critical_gain", "detect_limit_cycle"]


log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LoopAnalysis:
    """Eigenvalues of the linearised closed loop at one operating point."""

    section: str
    gain_V_per_mps: float
    eigenvalues: np.ndarray
    eigenvalues_quasi_steady_current: np.ndarray

    @property
    def stable(self) -> bool:
        """All eigenvalues (but the translation mode) in the open left half-plane."""
        return bool(self.eigenvalues.real.max() < 0)

    @property
    def stable_quasi_steady_current(self) -> bool:
        """Stability when the current is taken as quasi-steady."""
        return bool(self.eigenvalues_quasi_steady_current.real.max() < 0)


class _Linearisation:
    """Jacobians of the yaw-free model at a steady state on a section."""

    def __init__(self, model: TrainModel, p: np.ndarray | None = None) -> None:
        if model.options.yaw:
            from dataclasses import replace

            model = TrainModel(model.train, model.route, replace(model.options, yaw=False))
        self.model = model
        self.p = model.p0 if p is None else p
        x, u = model.x, model.u
        f = model.ode_without_brake(x, u, model.p)
        self.jac = ca.Function("loop_jacobian", [x, u, model.p], [f, ca.jacobian(f, x), ca.jacobian(f, u)])
        # Steady state: everything but the chainage s is unknown; s pins the section.
        y = ca.SX.sym("y", model.nx - 1)
        s = ca.SX.sym("s")
        ps = ca.SX.sym("ps", model.p.numel() + 2)  # model parameters, gain, v_ref
        xs = ca.vertcat(s, y)
        ivel = model.slices()["v"].start + model.ref
        volt = ps[-2] * (ps[-1] - xs[ivel])
        residual = model.ode_without_brake(xs, volt, ps[:-2])[1:]
        # Newton's residual test is absolute (1e-12), but the current rows are
        # di/dt = (V - R i - E) / L: at full scale (hundreds of volts, L of mH, gains up to
        # 1e7) rounding alone leaves more than that. Convergence is judged instead by the
        # size of one more Newton step relative to the state (see steady).
        res_fun = ca.Function("r", [y, ca.vertcat(s, ps)], [residual])
        self.solve = ca.rootfinder("steady", "newton", res_fun, {"error_on_fail": False})
        self.residual = ca.Function("rj", [y, ca.vertcat(s, ps)], [residual, ca.jacobian(residual, y)])
        self.ivel = ivel

    def steady(self, s_m: float, gain: float, v_ref: float, gradient: float) -> tuple[np.ndarray, float]:
        """Steady state of the loop with the train's reference body at ``s_m``."""
        m = self.model
        guess_v = feedback_steady(m.train, gain, v_ref, gradient).speed_mps
        y0 = np.zeros(m.nx - 1)
        sl = m.slices()
        y0[sl["v"].start - 1 : sl["v"].stop - 1] = guess_v
        y0[sl["i"].start - 1 : sl["i"].stop - 1] = feedback_steady(m.train, gain, v_ref, gradient).current_A
        par = np.concatenate([[s_m], self.p, [gain, v_ref]])
        with interruptible():
            y = np.array(self.solve(y0, par)).ravel()
        r, jac = (np.array(a) for a in self.residual(y, par))
        with np.errstate(all="ignore"):
            step = np.linalg.lstsq(jac, r.ravel(), rcond=None)[0]
        if not (np.all(np.isfinite(y)) and np.all(np.abs(step) <= 1e-6 * (np.abs(y) + 1e-9))):
            raise RuntimeError(
                f"no steady state of the loop found at K = {gain:g} V/(m/s), v_ref = {v_ref:g} m/s "
                f"(Newton's last step {np.abs(step).max():.3g})"
            )
        x = np.concatenate([[s_m], y])
        return x, gain * (v_ref - x[self.ivel])

    def closed_loop(self, x: np.ndarray, voltage: float, gain: float) -> tuple[np.ndarray, np.ndarray]:
        """Closed-loop Jacobians, with and without the current dynamics."""
        m = self.model
        _, a, b = (np.array(v) for v in self.jac(x, voltage, self.p))
        a_cl = a - gain * b @ np.eye(m.nx)[[self.ivel]]
        keep = np.arange(1, m.nx)  # drop the chainage: the translation mode
        a_cl = a_cl[np.ix_(keep, keep)]
        cur = np.arange(m.slices()["i"].start, m.slices()["i"].stop) - 1
        rest = np.setdiff1d(np.arange(m.nx - 1), cur)
        a_rr, a_rc = a_cl[np.ix_(rest, rest)], a_cl[np.ix_(rest, cur)]
        a_cr, a_cc = a_cl[np.ix_(cur, rest)], a_cl[np.ix_(cur, cur)]
        reduced = a_rr - a_rc @ np.linalg.solve(a_cc, a_cr)  # L -> 0: di/dt = 0
        return a_cl, reduced

    def eigenvalues(self, x: np.ndarray, voltage: float, gain: float) -> tuple[np.ndarray, np.ndarray]:
        """Closed-loop eigenvalues, with and without the current dynamics."""
        a_cl, reduced = self.closed_loop(x, voltage, gain)
        return np.linalg.eigvals(a_cl), np.linalg.eigvals(reduced)


def _section_point(model: TrainModel, section: str) -> tuple[float, float]:
    for name, a, b in model.route.sections:
        if name == section:
            offsets = [body.offset_m for body in model.train.bodies]
            ref_off = offsets[model.ref]
            # Put the train's middle on the middle of the section.
            middle = 0.5 * (max(offsets) + min(offsets))
            s = 0.5 * (a + b) + (middle - ref_off)
            return s, float(model.geometry.gradient_at([0.5 * (a + b)])[0])
    raise KeyError(section)


def analyse_loop(
    model: TrainModel, gain_V_per_mps: float, v_ref_mps: float, section: str, p: np.ndarray | None = None
) -> LoopAnalysis:
    """Linearise the closed loop at the steady state on ``section``."""
    lin = _Linearisation(model, p)
    s, grad = _section_point(lin.model, section)
    x, volt = lin.steady(s, gain_V_per_mps, v_ref_mps, grad)
    eig, eig_qs = lin.eigenvalues(x, volt, gain_V_per_mps)
    return LoopAnalysis(section, gain_V_per_mps, eig, eig_qs)


def critical_gain(
    model: TrainModel,
    v_ref_mps: float,
    section: str,
    quasi_steady_current: bool = False,
    p: np.ndarray | None = None,
    gain_max: float = 1e7,
) -> float | None:
    """Smallest gain at which the linearised loop loses stability; ``None`` if it stays
    stable up to ``gain_max``, or up to the highest gain of the scan at which a steady state
    can still be computed (at 1e7 V/(m/s) the steady state of a 40-wagon train is lost in
    rounding; logged). Found by a logarithmic scan and bisection."""
    lin = _Linearisation(model, p)
    s, grad = _section_point(lin.model, section)

    def unstable(k: float) -> bool:
        x, volt = lin.steady(s, k, v_ref_mps, grad)
        a_cl, reduced = lin.closed_loop(x, volt, k)
        return bool(np.linalg.eigvals(reduced if quasi_steady_current else a_cl).real.max() >= 0)

    grid = np.logspace(0, np.log10(gain_max), 29)
    prev = None
    for k in grid:
        try:
            lost = unstable(k)
        except RuntimeError as exc:
            if prev is None:
                raise
            log.info("critical gain: scan ends at K = %g V/(m/s), stable up to %g: %s", k, prev, exc)
            return None
        if lost:
            lo, hi = (prev if prev is not None else 0.0), k
            for _ in range(40):
                mid = 0.5 * (lo + hi)
                lo, hi = (lo, mid) if unstable(mid) else (mid, hi)
                if hi - lo < 1e-4 * hi:
                    break
            return float(hi)
        prev = k
    return None


@dataclass(frozen=True)
class LimitCycle:
    """What the voltage did after the start transient.

    Attributes
    ----------
    detected
        The voltage oscillates for good: it switches between its limits, or swings about
        its local mean, at least the detector's number of times.
    saturated_fraction
        Share of the samples at a limit (at it, not beyond it: an unclipped voltage
        beyond a limit is not saturated).
    limit_switches
        Changes from one limit to the other.
    swings
        Crossings of the voltage's local mean by more than the amplitude threshold, with
        hysteresis: a one-sided chatter (between a limit and a level inside) counts here.
    """

    detected: bool
    saturated_fraction: float
    limit_switches: int
    swings: int = 0


def _sign_changes(state: np.ndarray) -> int:
    """Changes of sign of a sequence of -1, 0, +1, the zeros skipped (hysteresis)."""
    held = state[state != 0]
    return int(np.count_nonzero(np.diff(held))) if held.size else 0


def detect_limit_cycle(
    sol: Solution,
    after_s: float = 2.0,
    min_switches: int = 10,
    window_s: float = 2.0,
    amplitude_fraction: float = 0.05,
) -> LimitCycle:
    """Detect a limit cycle of the feedback loop in the voltage.

    Two signs, either one enough: the voltage switches between its two limits at least
    ``min_switches`` times (the saturated cycle of a loop past its critical gain), or it
    swings about its local mean (a moving average over ``window_s``, at least 11 samples)
    by more than ``amplitude_fraction`` of the controller's voltage range, from below to
    above and back, at least ``2 * min_switches`` times. The second catches a cycle that
    reaches one limit only (on the test route at K = 2500 the voltage chatters between 0 V
    and about 13 V) and one that reaches none. A stable loop's transients at a section
    change, or a journey's long stays at a limit, swing a few times at most (test route,
    K = 500: none; CH_StGallen_Wil, 40 wagons at vehicle fidelity, K = 500: none).
    """
    import pandas as pd

    train = sol.model.train
    keep = sol.time_s > after_s
    v = sol.voltage_V[keep]
    span = train.voltage_max_V - train.voltage_min_V
    at_lo = np.abs(v - train.voltage_min_V) <= 1e-6 * span
    at_hi = np.abs(v - train.voltage_max_V) <= 1e-6 * span
    switches = _sign_changes(np.where(at_hi, 1, np.where(at_lo, -1, 0)))
    frac = float(np.mean(at_lo | at_hi)) if v.size else 0.0
    swings = 0
    if v.size > 1:
        dt = float(np.median(np.diff(sol.time_s[keep])))
        width = max(round(window_s / dt), 11) if dt > 0 else 11
        local_mean = pd.Series(v).rolling(width, center=True, min_periods=1).mean().to_numpy()
        deviation = v - local_mean
        threshold = amplitude_fraction * span
        swings = _sign_changes(np.where(deviation > threshold, 1, np.where(deviation < -threshold, -1, 0)))
    detected = switches >= min_switches or swings >= 2 * min_switches
    return LimitCycle(detected, frac, switches, swings)
