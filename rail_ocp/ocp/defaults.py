"""The settings that depend on the scale of the line and the train, decided in one place.

A G-scale test track (shorter than 1 km, :func:`~rail_ocp.simulate.integrate.full_scale`)
and a full-scale line need different transcriptions, Ipopt options, integrator grids and
warm starts; so do a train of many states and a multibody train on a line.
:func:`resolve_defaults` decides every one of them from the model, once, and returns them
frozen; :meth:`ScaleDefaults.summary` is what the inverse's summary records as
``settings``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any

from rail_ocp.model.train_model import TrainModel
from rail_ocp.ocp.settings import CollocationSettings, IpoptSettings
from rail_ocp.simulate.integrate import FeedbackSettings, IntegratorSettings, full_scale, resolved

__all__ = ["ScaleDefaults", "resolve_collocation", "resolve_defaults", "resolve_ipopt"]

WARM_START_GAIN_FULL_SCALE_V_PER_MPS = 2000.0  # CVODES fails on some lines at 5000
# Above this many states per time point, full-scale windows are 12 s long: an iteration's
# cost (MUMPS) grows faster than the window's length, and the more so the more states.
# CH_StGallen_Wil, 40 wagons (88 states), one process: 53.6 / 73.4 s against 137.6 s with
# 50 s windows, tracking rms 4.529 against 4.450 m/s, largest coupler force 707 against
# 469 kN (the short look-ahead pulls away harder); 10 wagons (28 states) gain less and
# track worse (rms 1.602 against 1.484 m/s), so they keep 50 s windows.
MANY_STATES = 50


@dataclass(frozen=True)
class ScaleDefaults:
    """Every scale-dependent setting of one inverse run, resolved.

    Attributes
    ----------
    full_scale
        The route is a full-scale line (1 km or more), not a G-scale test track.
    multibody_on_line
        Some vehicle is several bodies and the route is a full-scale line.
    many_states
        A full-scale line, a train of more than :data:`MANY_STATES` longitudinal states,
        and not multibody: 12 s windows.
    collocation, ipopt
        The transcription's and Ipopt's settings with every ``None`` filled.
    integrator
        The round trip's integrator settings, resolved for the model.
    warm_start_integrator
        The warm start's: the same, on a grid finer than the collocation points, so that
        interpolating it into them does not itself violate the collocation equations.
    warm_start_gains_V_per_mps
        The feedback gains to try for the warm start, in order (the first that CVODES
        integrates is used).
    """

    full_scale: bool
    multibody_on_line: bool
    many_states: bool
    collocation: CollocationSettings
    ipopt: IpoptSettings
    integrator: IntegratorSettings
    warm_start_integrator: IntegratorSettings
    warm_start_gains_V_per_mps: tuple[float, ...]

    def summary(self) -> dict[str, Any]:
        """What was chosen, as plain values (for the summary's ``settings`` entry)."""
        return {
            "full_scale": self.full_scale,
            "multibody_on_line": self.multibody_on_line,
            "many_states": self.many_states,
            "collocation": asdict(self.collocation),
            "ipopt": asdict(self.ipopt),
            "integrator": asdict(self.integrator),
            "warm_start_dt_s": self.warm_start_integrator.dt_s,
            "warm_start_gains_V_per_mps": list(self.warm_start_gains_V_per_mps),
        }


def _multibody_on_line(model: TrainModel) -> bool:
    """Whether some vehicle of the train is several bodies (wheelsets, bogies, carbody)
    and it runs on a full-scale line (where its windows and Ipopt defaults differ)."""
    bodies = model.train.bodies
    return full_scale(model) and len(bodies) > len({body.vehicle for body in bodies})


def _many_states(model: TrainModel) -> bool:
    """A full-scale line and more than :data:`MANY_STATES` longitudinal states (not multibody)."""
    return model.n_longitudinal > MANY_STATES and full_scale(model) and not _multibody_on_line(model)


def resolve_collocation(col: CollocationSettings, model: TrainModel) -> CollocationSettings:
    """Fill the route-dependent defaults: on the G-scale routes (shorter than 1 km) one NLP
    of 0.05 s intervals of degree 3; on full-scale lines 1 s intervals of degree 2 in 50 s
    windows overlapping by 15 s, 12 s by 3 s for a train of more than 50 longitudinal
    states, 20 s by 5 s for a multibody train (these two in two processes)."""
    short = not full_scale(model)
    multibody = _multibody_on_line(model)
    many = _many_states(model)
    interval = col.interval_s if col.interval_s is not None else (0.05 if short else 1.0)
    degree = col.degree if col.degree is not None else (3 if short else 2)
    window_auto, overlap_auto = (20.0, 5.0) if multibody else ((12.0, 3.0) if many else (50.0, 15.0))
    window = col.window_s if col.window_s != "auto" else (None if short else window_auto)
    overlap = (
        col.overlap_s if col.overlap_s is not None else (overlap_auto if col.window_s == "auto" else 15.0)
    )
    fraction = col.horizon_margin_fraction
    if fraction is None:
        fraction = 0.0 if short else 0.05
    parallel = col.parallel if col.parallel is not None else (many or multibody)
    return replace(
        col,
        interval_s=interval,
        degree=degree,
        window_s=window,
        overlap_s=overlap,
        parallel=parallel,
        horizon_margin_fraction=fraction,
    )


def resolve_ipopt(ipopt: IpoptSettings, model: TrainModel) -> IpoptSettings:
    """Fill the route-dependent Ipopt defaults (see :class:`IpoptSettings`)."""
    short = not full_scale(model)
    return replace(
        ipopt,
        tol=ipopt.tol if ipopt.tol is not None else (1e-8 if short else 1e-5),
        mu_init=ipopt.mu_init if ipopt.mu_init is not None else (1e-9 if short else 1e-6),
        max_iter=ipopt.max_iter if ipopt.max_iter is not None else (100 if short else 500),
        warm_start_init_point=(
            ipopt.warm_start_init_point if ipopt.warm_start_init_point is not None else short
        ),
        acceptable_tol=(
            ipopt.acceptable_tol
            if ipopt.acceptable_tol is not None
            else (1e-4 if _multibody_on_line(model) else None)
        ),
    )


def resolve_defaults(
    model: TrainModel,
    collocation: CollocationSettings | None = None,
    ipopt: IpoptSettings | None = None,
    integrator: IntegratorSettings | None = None,
) -> ScaleDefaults:
    """Decide every scale-dependent setting of an inverse run from the model.

    Parameters
    ----------
    model
        The train on its route.
    collocation, ipopt, integrator
        The caller's settings; their ``None`` fields are filled, the others kept.
    """
    col = resolve_collocation(collocation or CollocationSettings(), model)
    integrator_resolved = resolved(integrator or IntegratorSettings(), model)
    step_s = float(col.interval_s or 0.0) / (int(col.degree or 0) + 1)
    fine = replace(integrator_resolved, dt_s=min(float(integrator_resolved.dt_s or step_s), step_s))
    # on a full-scale line the stiffer loop starts closer to the optimum (with 10 wagons
    # on CH_StGallen_Wil, 380 Ipopt iterations instead of 811 at K = 500)
    gains = (FeedbackSettings().gain_V_per_mps,)
    if full_scale(model):
        gains = (WARM_START_GAIN_FULL_SCALE_V_PER_MPS, *gains)
    return ScaleDefaults(
        full_scale=full_scale(model),
        multibody_on_line=_multibody_on_line(model),
        many_states=_many_states(model),
        collocation=col,
        ipopt=resolve_ipopt(ipopt or IpoptSettings(), model),
        integrator=integrator_resolved,
        warm_start_integrator=fine,
        warm_start_gains_V_per_mps=gains,
    )
