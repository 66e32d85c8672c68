"""Adhesion and coupler-force limits as path constraints of a train's optimal control.

Pipeline position: model (``TrainModel``) -> problem (``TrainOcp``) -> **limits** ->
transcription. Each function adds inequalities to a declaration, in its symbols
(``ocp.x``, ``ocp.brake_N``, ``ocp.p``), through the model's symbolic helpers
(``TrainModel.driven_axles``, ``TrainModel.coupler_forces``)::

    ocp = TrainOcp(model)
    adhesion_limit(ocp, factor=1.0)          # dry rail (Curtius-Kniffler)
    coupler_limit(ocp)                       # the train file's [coupler] max_force_N
    train_limits(ocp)                        # both, as far as the train and model have them

The adhesion constraint keeps every force at or below ``ADHESION_KNEE`` of the limit, where
the simulation's saturation (:func:`rail_ocp.model.train_model.saturate`) is the identity:
an optimum replayed by the integrator transmits the forces the NLP assumed.
"""

from __future__ import annotations

import logging

import casadi as ca
import numpy as np

from rail_ocp.errors import SettingsError
from rail_ocp.model.train_model import ADHESION_KNEE, curtius_kniffler
from rail_ocp.ocp.problem import TrainOcp
from rail_ocp.scenario.types import Train

__all__ = [
    "COUPLER_CONSTRAINT",
    "adhesion_limit",
    "coupler_constraints",
    "coupler_limit",
    "max_coupler_force_N",
    "train_limits",
]

log = logging.getLogger(__name__)

COUPLER_CONSTRAINT = "coupler force"
"""The name of every coupler's path constraint (followed by ``": "`` and the coupler's name)."""


def adhesion_limit(ocp: TrainOcp, factor: float = 1.0) -> None:
    """Every driven axle's force, and every body's share of the friction brake, within
    ``factor`` times the Curtius-Kniffler adhesion ``mu(v) N``.

    Per driven wheelset (one per entry of each motor's ``wheelsets``), the traction or
    electric braking force of Eq. (7), ``-k mu(v) N <= F <= k mu(v) N`` with
    ``k = ADHESION_KNEE * factor`` and ``N`` the axle's static weight. Where the train has
    friction brakes, the brake force (shared by mass) within ``k mu(v) M g`` at the
    reference body's speed, ``M`` the train's mass: each body's share within its weight's
    adhesion.

    Parameters
    ----------
    ocp
        The declaration to constrain.
    factor
        Multiple of the dry-rail law: 1 on dry rail, the train's ``wet_rail_factor`` on
        wet rail (see :func:`rail_ocp.model.train_model.adhesion_factor`).

    Raises
    ------
    SettingsError
        ``factor`` not in (0, 1], or a motor without an axle load (a TTOBench train).
    """
    if not 0.0 < factor <= 1.0:
        raise SettingsError(f"the adhesion factor must lie in (0, 1], got {factor}")
    model = ocp.model
    missing = [m.name for m in model.train.motors if m.axle_load_kg is None]
    if missing:
        raise SettingsError(
            f"train {model.train.name!r}: no axle load for motor(s) {', '.join(missing)}; "
            "the adhesion limit needs one"
        )
    bound = ADHESION_KNEE
    force_N, dry_N = model.driven_axles(ocp.x, ocp.p)
    for k in range(force_N.numel()):
        ocp.subject_to(force_N[k] / (factor * dry_N[k]), -bound, bound)
    if ocp.braked:
        mass = ca.sum1(ca.vertcat(*[model.par(f"{b.name} mass [kg]") for b in model.train.bodies]))
        weight = ca.Function("adhesive_weight", [model.x, model.p], [mass * model.par("gravity [m/s2]")])
        limit_N = factor * curtius_kniffler(ocp.speed_mps) * weight(ocp.x, ocp.p)
        ocp.subject_to(ocp.brake_N / limit_N, upper=bound)


def max_coupler_force_N(train: Train, override_N: float | None = None) -> float:
    """The coupler-force limit in force: ``override_N`` (``--max-coupler-force``), else the
    train file's ``[coupler] max_force_N``.

    Raises
    ------
    SettingsError
        Neither is given, or the value is not a positive number.
    """
    value = train.max_coupler_force_N if override_N is None else override_N
    if value is None:
        raise SettingsError(
            f"train {train.name!r} gives no coupler limit: give --max-coupler-force or [coupler] max_force_N"
        )
    if not (value > 0 and np.isfinite(value)):
        raise SettingsError(f"the coupler limit must be a positive number of newtons, got {value}")
    return float(value)


def coupler_limit(ocp: TrainOcp, max_force_N: float | None = None) -> int:
    """Every coupler's force (the spring-damper force of each ``kind == "coupler"`` link,
    Eqs. 2-3), tension or compression, within ``max_force_N``.

    Parameters
    ----------
    ocp
        The declaration to constrain.
    max_force_N
        The limit; ``None``: the train file's (see :func:`max_coupler_force_N`).

    Returns
    -------
    int
        The number of couplers constrained (0 at point fidelity, where there are none).
    """
    limit_N = max_coupler_force_N(ocp.model.train, max_force_N)
    forces_N = ocp.model.coupler_forces(ocp.x, ocp.p)
    for k in range(forces_N.numel()):
        name = f"{COUPLER_CONSTRAINT}: {ocp.model.coupler_names[k]}"
        ocp.subject_to(forces_N[k], -limit_N, limit_N, scale=limit_N, name=name)
    if forces_N.numel() == 0:
        log.info("no couplers in train %r: the coupler limit has nothing to constrain", ocp.model.train.name)
    return int(forces_N.numel())


def coupler_constraints(ocp: TrainOcp) -> list[int]:
    """The indices in ``ocp.constraints`` of the couplers' limits (:func:`coupler_limit`), in
    the order of ``ocp.model.coupler_names``; empty without a coupler limit."""
    return [k for k, c in enumerate(ocp.constraints) if c.name.startswith(f"{COUPLER_CONSTRAINT}: ")]


def train_limits(ocp: TrainOcp, max_force_N: float | None = None) -> dict[str, float | int | None]:
    """The limits the declaration's train has: the adhesion limit where its model has one
    (``model.adhesion_factor``, from ``ModelOptions.adhesion`` and the file's ``[adhesion]``),
    and the coupler limit where the train has couplers and a limit (``max_force_N``, else
    the file's).

    Returns
    -------
    dict
        ``adhesion_factor`` (``None``: no adhesion limit), ``max_coupler_force_N``
        (``None``: none applied) and ``couplers`` (how many are constrained), for a summary.
    """
    model = ocp.model
    factor = model.adhesion_factor
    if factor is not None:
        adhesion_limit(ocp, factor)
    couplers = sum(1 for link in model.train.links if link.kind == "coupler")
    limit_N = None
    if couplers and (max_force_N is not None or model.train.max_coupler_force_N is not None):
        limit_N = max_coupler_force_N(model.train, max_force_N)
        coupler_limit(ocp, limit_N)
    return {
        "adhesion_factor": factor,
        "max_coupler_force_N": limit_N,
        "couplers": couplers if limit_N is not None else 0,
    }
