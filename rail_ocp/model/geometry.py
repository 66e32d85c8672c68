"""Route geometry: gradient, curvature, heading, altitude and Earth-frame position.

The model needs gradient and curvature as *smooth* functions of chainage, because an NLP
solver differentiates them twice. Every jump in a profile is replaced by the quintic
smoothstep

    H(x) = 10u^3 - 15u^4 + 6u^5,   u = clip(x / w + 1/2, 0, 1),

over a transition of width ``w`` (``Route.smoothing_length_m``) centred on the jump, and
every kink (a clothoid's ends) by its integral. ``H`` is C2, exact outside the transition,
and antisymmetric about the jump, so the smoothed curvature integrates to the same total
heading change as the sharp one: a body that tracks it turns by exactly pi/2 in a quarter
circle. Unlike a tanh, it has compact support, so the Hessian of the NLP is only touched
within ``w/2`` of each breakpoint.

Heading and Earth-frame position are computed from the *exact* (unsmoothed) geometry:
straights, circular arcs and clothoids, by Gauss-Legendre quadrature of
``(cos theta, sin theta)`` per segment, which is exact to rounding for these segments.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from rail_ocp.scenario import Route

__all__ = ["RouteGeometry", "smoothramp", "smoothstep"]

log = logging.getLogger(__name__)

_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(16)


def smoothstep(x: ca.SX, width: float) -> ca.SX:
    """C2 step from 0 to 1 over ``[-width/2, width/2]``."""
    u = ca.fmin(ca.fmax(x / width + 0.5, 0.0), 1.0)
    return u**3 * (10.0 - 15.0 * u + 6.0 * u**2)


def smoothramp(x: ca.SX, width: float) -> ca.SX:
    """Integral of :func:`smoothstep`: 0 before the transition, ``x`` after it."""
    u = ca.fmin(ca.fmax(x / width + 0.5, 0.0), 1.0)
    return width * u**4 * (2.5 - 3.0 * u + u**2) + ca.fmax(x - 0.5 * width, 0.0)


def smoothramp_integral(x: ca.SX, width: float) -> ca.SX:
    """Integral of :func:`smoothramp`: 0 before the transition, ``x**2 / 2 + width**2 / 56``
    after it."""
    u = ca.fmin(ca.fmax(x / width + 0.5, 0.0), 1.0)
    after = ca.fmax(x - 0.5 * width, 0.0)
    return width**2 * u**5 * (0.5 - 0.5 * u + u**2 / 7.0) + 0.5 * after**2 + 0.5 * width * after


@dataclass
class RouteGeometry:
    """Smooth CasADi functions of chainage, and exact plan-view geometry, for a route."""

    route: Route

    # ------------------------------------------------------------------ profiles
    @cached_property
    def _curvature_breaks(self) -> list[tuple[float, float, float]]:
        """(position, jump in kappa, change of dkappa/ds) at every curvature breakpoint."""
        out = []
        segs = self.segments
        # Before the start the track continues with its first curvature (see curvature_expr).
        prev_end, prev_slope = segs[0][2], 0.0
        for pos, length, k0, k1 in segs:
            slope = (k1 - k0) / length
            jump, dslope = k0 - prev_end, slope - prev_slope
            if jump != 0.0 or dslope != 0.0:
                out.append((pos, jump, dslope))
            prev_end, prev_slope = k1, slope
        return out

    @cached_property
    def segments(self) -> list[tuple[float, float, float, float]]:
        """Curvature segments as (start, length, kappa_start, kappa_end)."""
        curv = self.route.curvatures or ((0.0, 0.0, 0.0),)
        out = []
        for j, (pos, k0, k1) in enumerate(curv):
            end = curv[j + 1][0] if j + 1 < len(curv) else self.route.length_m
            out.append((pos, end - pos, k0, k1))
        return out

    #: Profiles with more breakpoints than this are evaluated through a lookup table.
    TABLE_THRESHOLD = 12

    def _gradient_sum(self, s: ca.SX) -> ca.SX:
        w = self.route.smoothing_length_m
        grads = self.route.gradients
        expr = grads[0][1] * ca.SX.ones(s.shape)
        for (pos, value), (_, before) in zip(grads[1:], grads[:-1], strict=True):
            expr += (value - before) * smoothstep(s - pos, w)
        return expr

    def _curvature_sum(self, s: ca.SX) -> ca.SX:
        return self._curvature_series(self.segments[0][2] * ca.SX.ones(s.shape), s, smoothstep, smoothramp)

    def _curvature_series(
        self,
        start: ca.SX,
        s: ca.SX,
        step: Callable[[ca.SX, float], ca.SX],
        ramp: Callable[[ca.SX, float], ca.SX],
    ) -> ca.SX:
        """``start`` plus, at each break of the curvature, its jump times ``step`` and its
        change of slope times ``ramp`` (of ``s`` less the break's chainage, over the
        smoothing length): the smoothed curvature, or with each basis function replaced
        by its integral, the heading."""
        w = self.route.smoothing_length_m
        expr = start
        for pos, jump, dslope in self._curvature_breaks:
            if jump != 0.0:
                expr += jump * step(s - pos, w)
            if dslope != 0.0:
                expr += dslope * ramp(s - pos, w)
        return expr

    def heading_expr(self, s: ca.SX) -> ca.SX:
        """Heading (rad) at chainage ``s`` relative to the start, the integral of the
        smoothed curvature (:meth:`curvature_expr` without tables): its derivative is that
        curvature to rounding, so a body whose yaw rate is ``kappa(s) v`` turns by exactly
        this (Eq. 10 as completed in docs/model.md). Built from the breakpoints; a route
        read through tables (more than :attr:`TABLE_THRESHOLD` of them) has none here."""
        return self._curvature_series(self.segments[0][2] * s, s, smoothramp, smoothramp_integral)

    def gradient_expr(self, s: ca.SX) -> ca.SX:
        """Smoothed gradient (rise over run) at chainage ``s``."""
        return self.profiles_expr(s)[0]

    def curvature_expr(self, s: ca.SX) -> ca.SX:
        """Smoothed curvature (1/m, positive to the left) at chainage ``s``."""
        return self.profiles_expr(s)[1]

    def profiles_expr(self, s: ca.SX) -> tuple[ca.SX, ca.SX]:
        """Smoothed gradient and curvature at chainage ``s``.

        Where a profile has more than :attr:`TABLE_THRESHOLD` breakpoints, both are read
        from one lookup table with both columns (see :attr:`_uses_both_tables`): on a real line the
        two lookups per body and time point are most of the cost of evaluating the model
        (one two-column call costs about what one single-column call does). That table is
        the fitted spline rewritten in Bernstein form (:attr:`_value_table`): the same
        values to rounding, and a call costs 0.75 instead of 1.05 us.
        """
        if self._uses_both_tables:
            table = self._value_table if self._bernstein_works else self._profile_table
            both = [table(s[i]) for i in range(s.numel())]
            grad = ca.vertcat(*[b[0] for b in both]).reshape(s.shape)
            kappa = ca.vertcat(*[b[1] for b in both]).reshape(s.shape)
            return grad, kappa
        return self._gradient_sum(s), self._curvature_sum(s)

    @cached_property
    def _profile_table(self) -> ca.Function:
        """Gradient and curvature in one two-column table (see :meth:`profiles_expr`)."""
        return self._table("profile_table", self._gradient_steps, self._curvature_steps)

    @cached_property
    def _gradient_steps(self) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """The gradient profile as (base, positions, jumps, ramps) of its transitions."""
        grads = self.route.gradients
        pos = np.array([p for p, _ in grads[1:]], dtype=float)
        jumps = np.array([v - b for (_, v), (_, b) in zip(grads[1:], grads[:-1], strict=True)])
        return float(grads[0][1]), pos, jumps, np.zeros_like(jumps)

    @cached_property
    def _curvature_steps(self) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        """The curvature profile as (base, positions, jumps, ramps) of its transitions."""
        br = np.array(self._curvature_breaks, dtype=float).reshape(-1, 3)
        return float(self.segments[0][2]), br[:, 0], br[:, 1], br[:, 2]

    def _table(self, name: str, *profiles: tuple[float, np.ndarray, np.ndarray, np.ndarray]) -> ca.Function:
        """A cubic B-spline through the smoothed profiles (one column each) on
        :meth:`_table_grid`. One evaluation costs a binary search instead of a sum over
        every breakpoint (hundreds on a real line)."""
        grid = self._table_grid(*profiles)
        w = self.route.smoothing_length_m
        values = np.column_stack([_profile_values(grid, *prof, w) for prof in profiles])
        return ca.interpolant(name, "bspline", [grid], values.ravel(), {"linear_solver": "csparse"})

    def _table_grid(self, *profiles: tuple[float, np.ndarray, np.ndarray, np.ndarray]) -> np.ndarray:
        """Sample points of a table: dense (w/22) across each transition of any of the
        profiles and sparse elsewhere, where a profile is constant or linear and the cubic
        spline reproduces it exactly."""
        w = self.route.smoothing_length_m
        length = self.route.length_m
        local = w * np.linspace(-0.75, 0.75, 33)
        pts = [np.array([-max(1000.0, length), 0.0, length, 2.0 * length + 1000.0])]
        for _, pos, _, _ in profiles:
            pts += [pos[:, None] + local[None, :], 0.5 * (pos[1:] + pos[:-1])]
        grid = np.unique(np.concatenate([a.ravel() for a in pts]))
        return grid[np.concatenate([[True], np.diff(grid) > 1e-9 * max(1.0, length)])]

    @cached_property
    def _profile_grid(self) -> np.ndarray:
        """The grid of :attr:`_profile_table`."""
        return self._table_grid(self._gradient_steps, self._curvature_steps)

    def profiles_taylor(self, s: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
        """The profiles of :meth:`profiles_expr` for derivatives: ``(profile, symbols, values)``.

        ``profile`` (gradient then curvature at each entry of ``s``) is the second-order
        Taylor polynomial of the lookup table about points ``sigma``, with the table's
        value, slope and curvature there as coefficients; ``symbols`` are those
        coefficients and ``sigma``, ``values`` what they stand for (one table call per entry
        of ``s``, and ``s`` itself). Differentiate an expression of ``profile`` up to twice,
        then substitute ``values`` for ``symbols``: the result is the exact derivative of
        the same expression of :meth:`profiles_expr`, with the table called once per entry.
        Differentiating through the table itself calls its derivative once per AD
        direction (a real line's interval Jacobian has dozens), which made those calls
        most of the cost of the NLP's Jacobian and Hessian. Without tables (short
        profiles) ``profile`` is :meth:`profiles_expr` and there is nothing to substitute.
        """
        n = s.numel()
        if not (self._uses_both_tables and self._bernstein_works):
            grad, kappa = self.profiles_expr(s)
            return ca.vertcat(ca.vec(grad), ca.vec(kappa)), ca.SX(0, 1), ca.SX(0, 1)
        coef = ca.SX.sym("profile_taylor", 6, n)  # value, slope, curvature of both columns
        sigma = ca.SX.sym("profile_sigma", 1, n)
        ds = ca.vec(s).T - sigma
        ds2 = ds**2
        taylor = [coef[c, :] + coef[2 + c, :] * ds + 0.5 * coef[4 + c, :] * ds2 for c in (0, 1)]
        profile = ca.vertcat(taylor[0].T, taylor[1].T)
        values = ca.horzcat(*[self._taylor_table(s[i]) for i in range(n)])
        return profile, ca.vertcat(ca.vec(coef), sigma.T), ca.vertcat(ca.vec(values), ca.vec(s))

    @cached_property
    def _bernstein_works(self) -> bool:
        """Whether this CasADi evaluates the Bernstein tables right, called from SX and at
        their knots. CasADi 3.8.0 and earlier do not (zeros at knots of multiplicity 3, or
        no SX call of a B-spline at all); there the fitted interpolant is used instead,
        with CasADi's own derivatives: the same answers, more slowly."""
        grid = self._profile_grid
        inside = grid[(grid > 0.0) & (grid < self.route.length_m)]
        pts = np.concatenate([inside[:: max(1, inside.size // 50)], 0.5 * (inside[1:6] + inside[:5])])
        s = ca.SX.sym("s")
        try:
            check = ca.Function("check", [s], [self._value_table(s), self._profile_table(s)])
            got, fitted = (np.array(v) for v in check.map(pts.size)(pts.reshape(1, -1)))
        except RuntimeError:
            return False
        ok = bool(np.max(np.abs(got - fitted)) <= 1e-9 * max(float(np.max(np.abs(fitted))), 1e-300))
        if not ok:
            log.warning(
                "this CasADi evaluates B-splines with repeated knots wrongly; using the slower lookup"
            )
        return ok

    @property
    def _uses_both_tables(self) -> bool:
        """Whether the profiles are read through the one two-column table: where either
        has more than :attr:`TABLE_THRESHOLD` breakpoints. A table for one profile and a
        sum for the other would leave the NLP's derivatives differentiating through the
        table's call node, once per AD direction (:meth:`profiles_taylor` needs both
        columns): on the test route four times over (16 gradient and 8 curvature
        breakpoints) that made the Jacobian and Hessian 5x as costly per interval."""
        return (
            len(self.route.gradients) - 1 > self.TABLE_THRESHOLD
            or len(self._curvature_breaks) > self.TABLE_THRESHOLD
        )

    @cached_property
    def _taylor_table(self) -> ca.Function:
        """The two-column table with its first and second derivatives: ``s -> [g, kappa,
        g', kappa', g'', kappa'']``, one call (see :meth:`_bernstein`)."""
        knots, coef = self._bernstein
        return ca.Function.bspline(
            "profile_taylor_table", [knots.tolist()], coef.ravel().tolist(), [3], 6, {"never_inline": True}
        )

    @cached_property
    def _bernstein(self) -> tuple[np.ndarray, np.ndarray]:
        """Knots and coefficients of :attr:`_profile_table` and its first two derivatives
        as one cubic B-spline of six columns (value, slope and curvature of the gradient
        and of the curvature). The fitted cubic B-spline is exactly a cubic polynomial on
        each grid interval, and its derivatives are quadratics and lines there: all three
        are stored in Bernstein form on knots of multiplicity 3 (they are continuous), so
        the conversion is exact to rounding."""
        table = self._profile_table
        grid = self._profile_grid
        s = ca.MX.sym("s")
        d1 = ca.jacobian(table(s), s)
        d2 = ca.jacobian(d1, s)
        d3 = ca.jacobian(d2, s)
        derivs = ca.Function("derivs", [s], [table(s), d1, d2, d3]).map(grid.size - 1)
        mid = 0.5 * (grid[:-1] + grid[1:])
        y, y1, y2, y3 = (np.array(o).reshape(2, -1) for o in derivs(mid.reshape(1, -1)))
        # power basis in t = s - left end, from the Taylor expansion at the midpoint
        t = grid[:-1] - mid
        c0 = y + y1 * t + y2 / 2 * t**2 + y3 / 6 * t**3
        c1 = y1 + y2 * t + y3 / 2 * t**2
        c2 = y2 / 2 + y3 / 2 * t
        c3 = y3 / 6
        h = np.diff(grid)
        zero = np.zeros_like(c0)
        # in u = t / h on [0, 1]: coefficients of u^0..u^3, then Bernstein coefficients
        pieces = [
            (c0, c1 * h, c2 * h**2, c3 * h**3),
            (c1, 2 * c2 * h, 3 * c3 * h**2, zero),
            (2 * c2, 6 * c3 * h, zero, zero),
        ]
        bern = np.concatenate(
            [
                np.stack([a0, a0 + a1 / 3, a0 + (2 * a1 + a2) / 3, a0 + a1 + a2 + a3])
                for a0, a1, a2, a3 in pieces
            ],
            axis=1,
        )  # (4, 6, intervals)
        coef = np.concatenate([bern[0, :, :1].T, bern[1:].transpose(2, 0, 1).reshape(-1, 6)])
        knots = np.concatenate([np.full(4, grid[0]), np.repeat(grid[1:-1], 3), np.full(4, grid[-1])])
        return knots, coef

    @cached_property
    def _value_table(self) -> ca.Function:
        """:attr:`_profile_table`'s two columns alone, from :meth:`_bernstein`."""
        knots, coef = self._bernstein
        return ca.Function.bspline(
            "profile_value_table",
            [knots.tolist()],
            coef[:, :2].ravel().tolist(),
            [3],
            2,
            {"never_inline": True},
        )

    @cached_property
    def gradient(self) -> ca.Function:
        """CasADi function ``s -> gradient``."""
        s = ca.SX.sym("s")
        return ca.Function("gradient", [s], [self.gradient_expr(s)], ["s_m"], ["gradient"])

    @cached_property
    def curvature(self) -> ca.Function:
        """CasADi function ``s -> curvature``."""
        s = ca.SX.sym("s")
        return ca.Function("curvature", [s], [self.curvature_expr(s)], ["s_m"], ["curvature_per_m"])

    def gradient_at(self, s_m: np.ndarray) -> np.ndarray:
        """Smoothed gradient evaluated at an array of chainages."""
        return _eval(self.gradient, s_m)

    def curvature_at(self, s_m: np.ndarray) -> np.ndarray:
        """Smoothed curvature evaluated at an array of chainages."""
        return _eval(self.curvature, s_m)

    def mean_gradient_at(self, front_m: np.ndarray, length_m: float) -> np.ndarray:
        """Mean of the smoothed gradient over ``[front - length, front]``, under a train.

        The gradient is the one :meth:`gradient_expr` gives the model (its sum form, which
        the lookup table of a long profile interpolates), integrated exactly: the integral
        of each smoothed jump is its :func:`smoothramp`. The mean over the train's length
        is the gradient that a train of evenly spread mass feels as a whole.

        Parameters
        ----------
        front_m
            Chainages of the front (m), a sorted 1-D array.
        length_m
            Length of the train (m), >= 0; 0 gives the gradient at the front itself.

        Returns
        -------
        numpy.ndarray
            The mean gradient (rise over run) at each front position.
        """
        front_m = np.asarray(front_m, dtype=float)
        base, pos, jumps, _ = self._gradient_steps
        w = self.route.smoothing_length_m
        if length_m == 0.0:
            return _profile_values(front_m, base, pos, jumps, np.zeros_like(jumps), w)

        def integral(s: np.ndarray) -> np.ndarray:  # of the gradient, up to a constant
            return base * s + _profile_values(s, 0.0, pos, np.zeros_like(jumps), jumps, w)

        return (integral(front_m) - integral(front_m - length_m)) / length_m

    # ------------------------------------------------------------------ exact geometry
    @cached_property
    def _segment_starts(self) -> np.ndarray:
        """Heading, x and y at the start of every curvature segment (exact)."""
        theta, x, y = 0.0, 0.0, 0.0
        rows = []
        for _, length, k0, k1 in self.segments:
            rows.append((theta, x, y))
            dx, dy = _plan_increment(np.array(length), theta, k0, (k1 - k0) / length)
            x, y = x + float(dx), y + float(dy)
            theta += k0 * length + 0.5 * (k1 - k0) * length
        return np.array(rows)

    def _locate(self, s_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        starts = np.array([seg[0] for seg in self.segments])
        idx = np.clip(np.searchsorted(starts, s_m, side="right") - 1, 0, len(starts) - 1)
        return idx, s_m - starts[idx]

    def heading_at(self, s_m: np.ndarray) -> np.ndarray:
        """Exact track heading (rad, anticlockwise from +x) at chainage ``s_m`` (any shape)."""
        s_m = np.asarray(s_m, dtype=float)
        idx, sigma = self._locate(s_m.ravel())
        segs = np.array(self.segments)
        k0, slope = segs[idx, 2], (segs[idx, 3] - segs[idx, 2]) / segs[idx, 1]
        theta = self._segment_starts[idx, 0] + k0 * sigma + 0.5 * slope * sigma**2
        return theta.reshape(s_m.shape)

    def xy_at(self, s_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Exact Earth-frame plan position (x, y) in metres at chainage ``s_m`` (any shape)."""
        s_m = np.asarray(s_m, dtype=float)
        idx, sigma = self._locate(s_m.ravel())
        segs = np.array(self.segments)
        k0, slope = segs[idx, 2], (segs[idx, 3] - segs[idx, 2]) / segs[idx, 1]
        start = self._segment_starts[idx]
        dx, dy = _plan_increment(sigma, start[:, 0], k0, slope)
        return (start[:, 1] + dx).reshape(s_m.shape), (start[:, 2] + dy).reshape(s_m.shape)

    @cached_property
    def earth_position(self) -> ca.Function:
        """CasADi function ``s -> (x, y)``, the exact plan position, piecewise by segment."""
        s = ca.SX.sym("s")
        x, y = ca.SX(0), ca.SX(0)
        for j, (pos, length, k0, k1) in enumerate(self.segments):
            theta0, x0, y0 = self._segment_starts[j]
            last = j == len(self.segments) - 1
            inside = ca.logic_and(s >= pos, ca.logic_or(s < pos + length, last))
            sigma = s - pos
            dx, dy = _plan_increment(sigma, theta0, k0, (k1 - k0) / length, lib=ca)
            x += ca.if_else(inside, x0 + dx, 0.0)
            y += ca.if_else(inside, y0 + dy, 0.0)
        return ca.Function("earth_position", [s], [x, y], ["s_m"], ["x_m", "y_m"])

    def altitude_at(self, s_m: np.ndarray) -> np.ndarray:
        """Altitude (m) from the exact piecewise-constant gradient profile."""
        s_m = np.asarray(s_m, dtype=float)
        pos = np.array([g[0] for g in self.route.gradients] + [self.route.length_m])
        grad = np.array([g[1] for g in self.route.gradients])
        z_at_breaks = self.route.altitude_m + np.concatenate([[0.0], np.cumsum(grad * np.diff(pos))])
        idx = np.clip(np.searchsorted(pos, s_m, side="right") - 1, 0, len(grad) - 1)
        return z_at_breaks[idx] + grad[idx] * (s_m - pos[idx])


def _plan_increment(sigma, theta0, k0, slope, lib=np):  # noqa: ANN001
    """Plan-view displacement after ``sigma`` metres of a segment with heading
    ``theta0 + k0 t + slope t^2 / 2``, by 16-point Gauss-Legendre quadrature."""
    dx, dy = 0.0, 0.0
    for node, weight in zip(_GL_NODES, _GL_WEIGHTS, strict=True):
        t = 0.5 * sigma * (1.0 + node)
        theta = theta0 + k0 * t + 0.5 * slope * t**2
        dx = dx + weight * lib.cos(theta)
        dy = dy + weight * lib.sin(theta)
    return 0.5 * sigma * dx, 0.5 * sigma * dy


def _profile_values(
    s: np.ndarray, base: float, pos: np.ndarray, jumps: np.ndarray, ramps: np.ndarray, w: float
) -> np.ndarray:
    """The smoothed profile ``base + sum J H(s - p) + sum M R(s - p)`` on sorted ``s``,
    in O(N + M log M): transitions wholly behind a sample by cumulative sums, the few that
    straddle it term by term (the same formulas as :func:`smoothstep`, :func:`smoothramp`)."""
    done = np.searchsorted(pos, s - 0.5 * w, side="left")  # breakpoints with p < s - w/2
    cum_j = np.concatenate([[0.0], np.cumsum(jumps)])
    cum_m = np.concatenate([[0.0], np.cumsum(ramps)])
    cum_mp = np.concatenate([[0.0], np.cumsum(ramps * pos)])
    values = base + cum_j[done] + s * cum_m[done] - cum_mp[done]
    for p, jump, ramp in zip(pos, jumps, ramps, strict=True):
        # [p - w/2, p + w/2] closed: a sample at p + w/2 is not yet counted in `done`
        lo = np.searchsorted(s, p - 0.5 * w, side="left")
        hi = np.searchsorted(s, p + 0.5 * w, side="right")
        if lo == hi:
            continue
        x = s[lo:hi] - p
        u = np.clip(x / w + 0.5, 0.0, 1.0)
        values[lo:hi] += jump * u**3 * (10.0 - 15.0 * u + 6.0 * u**2)
        values[lo:hi] += ramp * (w * u**4 * (2.5 - 3.0 * u + u**2) + np.maximum(x - 0.5 * w, 0.0))
    return values


def _eval(fun: ca.Function, s_m: np.ndarray) -> np.ndarray:
    s_m = np.atleast_1d(np.asarray(s_m, dtype=float))
    return np.array(fun(s_m.reshape(1, -1))).ravel()
