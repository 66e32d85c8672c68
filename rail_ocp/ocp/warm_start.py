"""A first guess for trains of many bodies, from a run of the train as one mass.

Issue #17. The flat-out run (:func:`rail_ocp.ocp.eco.flat_out_run`) integrates the train
as one rigid body: every body at the reference speed, every motor at the same current,
the springs relaxed. An NLP started there on a train with couplers starts from
deflections of zero, which is neither a good guess nor a usable scale for the deflection
states (they are scaled by their peak in the guess). :func:`quasi_static` fills them in:
the deflections a rigid train needs to carry its accelerating forces.

At every sample the rigid train moves with one acceleration ``a = sum(f_j) / M``, where
``f_j`` is the external force on body ``j`` (traction on the bodies its motors drive,
Davis resistance shared by mass, gravity and curving at the body's own chainage, the brake
shared by mass: the model's own right-hand side with the links relaxed). Each body's
balance, Eqs. (1)-(3),

    m_j a = f_j + sum(T_l, l trailing at j) - sum(T_l, l leading at j),

fixes the link tensions ``T`` (the links form a tree: one solution), and ``T_l = k_l
(e_lead - e_trail)`` fixes the deflections, that of the reference body zero. The speeds
get the deflections' rates, ``v_j = v_ref + de_j/dt``.
"""

from __future__ import annotations

import numpy as np

from rail_ocp.model.solution import Solution
from rail_ocp.model.train_model import TrainModel

__all__ = ["link_incidence", "quasi_static", "quasi_static_deflections"]


def link_incidence(model: TrainModel) -> np.ndarray:
    """The bodies-by-links matrix ``D`` of Eqs. (2)-(3): ``D @ T`` is the net link force on
    every body (``-1`` at a link's leading body, ``+1`` at its trailing one)."""
    index = {b.name: j for j, b in enumerate(model.train.bodies)}
    d = np.zeros((model.nb, len(model.train.links)))
    for col, link in enumerate(model.train.links):
        d[index[link.leading], col] = -1.0
        d[index[link.trailing], col] = 1.0
    return d


def quasi_static_deflections(
    model: TrainModel, states: np.ndarray, voltage_V: np.ndarray, brake_N: np.ndarray
) -> np.ndarray:
    """The deflections (``model.nb - 1`` by samples, the ``e`` block of the state) that
    carry the accelerating forces of a rigid train at each sample.

    Parameters
    ----------
    model
        The train on its route.
    states
        Rigid states (``model.nx`` by samples): the reference chainage, every body's speed
        and every motor's current; the deflections are ignored.
    voltage_V, brake_N
        The controls at the samples.
    """
    sl = model.slices()
    n = states.shape[1]
    rigid = np.array(states[: model.nx], dtype=float, copy=True)
    rigid[sl["e"]] = 0.0
    rigid[sl["v"]] = rigid[sl["v"]][model.ref]
    xdot = np.array(
        model.ode_with_brake.map(n)(
            rigid, np.reshape(voltage_V, (1, n)), np.reshape(brake_N, (1, n)), model.p0
        )
    )
    mass_kg = np.array([b.mass_kg for b in model.train.bodies])
    force_N = mass_kg[:, None] * xdot[sl["v"]]  # the links are relaxed: external forces only
    accel = force_N.sum(axis=0) / mass_kg.sum()
    residual_N = mass_kg[:, None] * accel[None, :] - force_N  # = D @ T
    d = link_incidence(model)
    tension_N = np.linalg.lstsq(d, residual_N, rcond=None)[0]
    stiffness = np.array([link.k_N_per_m for link in model.train.links])
    # D.T @ e = -T / k with e (every body's deflection) zero at the reference body
    others = [j for j in range(model.nb) if j != model.ref]
    return np.linalg.lstsq(d.T[:, others], -tension_N / stiffness[:, None], rcond=None)[0]


def quasi_static(model: TrainModel, rigid: Solution) -> Solution:
    """``rigid`` (a run of the train as one rigid body, e.g. the flat-out run) with the
    deflections that carry its accelerating forces and their rates in the bodies' speeds.

    A train of one body is returned unchanged.
    """
    if model.nb == 1 or not model.train.links:
        return rigid
    sl = model.slices()
    n = len(rigid.time_s)
    brake = np.zeros(n) if rigid.brake_N is None else np.asarray(rigid.brake_N, dtype=float)
    x = np.array(rigid.states, dtype=float, copy=True)
    x[sl["e"]] = quasi_static_deflections(model, x, np.asarray(rigid.voltage_V, dtype=float), brake)
    rate = np.gradient(x[sl["e"]], rigid.time_s, axis=1)
    v_ref = x[sl["v"]][model.ref].copy()
    others = [j for j in range(model.nb) if j != model.ref]
    v = np.repeat(v_ref[None, :], model.nb, axis=0)
    v[others] += rate
    x[sl["v"]] = v
    return Solution(
        model,
        rigid.method,
        rigid.time_s,
        x,
        rigid.voltage_V,
        rigid.p,
        None,
        None,
        {},
        rigid.brake_N,
    )
