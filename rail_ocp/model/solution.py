"""A trajectory of the train, from any method, and the figures read off it."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from rail_ocp.model.numeric import call_along
from rail_ocp.model.train_model import TrainModel

__all__ = ["SectionSteady", "Solution"]


@dataclass(frozen=True)
class SectionSteady:
    """Steady values while the whole train is on one route section."""

    section: str
    speed_mps: float
    voltage_V: float
    tractive_force_N: float
    start_s: float
    end_s: float


@dataclass
class Solution:
    """States and voltage on a time grid.

    Attributes
    ----------
    model
        The model that produced the trajectory.
    method
        ``"forward"``, ``"feedback"`` or ``"inverse"``.
    time_s
        Output times (N).
    states
        States, nx by N (yaw rows absent if the model has none).
    voltage_V
        Track voltage (N).
    p
        Parameter vector used.
    reference_speed_mps
        Reference speed (N), for inverse methods.
    finish_time_s
        Time at which the finish condition was met, interpolated between samples.
    info
        Method-specific facts (solver status, gain, ...).
    brake_N
        Friction brake force (N), where the train has brakes.
    """

    model: TrainModel
    method: str
    time_s: np.ndarray
    states: np.ndarray
    voltage_V: np.ndarray
    p: np.ndarray
    reference_speed_mps: np.ndarray | None = None
    finish_time_s: float | None = None
    info: dict[str, Any] = field(default_factory=dict)
    brake_N: np.ndarray | None = None

    @cached_property
    def outputs(self) -> dict[str, np.ndarray]:
        """Every output of the model along the trajectory (each with one column per sample).

        The values of :meth:`TrainModel.evaluate_outputs`, computed without CasADi's ``DM``
        conversions (:func:`rail_ocp.model.numeric.call_along`), by the compiled code of
        the model where this process has loaded it (a simulation of the model loads it):
        5 ms instead of 0.2 s for the 6,038 samples of the feedback IS on the test route."""
        n = self.time_s.size
        brake = np.zeros(n) if self.brake_N is None else np.asarray(self.brake_N, dtype=float)
        along = [self.states, np.asarray(self.voltage_V, dtype=float).reshape(1, -1), brake.reshape(1, -1)]
        fun = self.model.ode_for_cvodes_compiled.extra("outputs") or self.model.outputs
        values = call_along(fun, along, [self.p])
        return {name: np.atleast_2d(v) for name, v in zip(self.model.output_names, values, strict=True)}

    @property
    def ref(self) -> int:
        return self.model.ref

    @property
    def speeds_mps(self) -> np.ndarray:
        """Speed of every body, nb by N."""
        return self.states[self.model.slices()["v"]]

    @property
    def speed_mps(self) -> np.ndarray:
        """Speed of the reference body (the locomotive carbody)."""
        return self.speeds_mps[self.ref]

    @property
    def positions_m(self) -> np.ndarray:
        """Chainage of every body, nb by N."""
        return self.outputs["body_positions_m"]

    @property
    def position_m(self) -> np.ndarray:
        """Chainage of the reference body."""
        return self.states[0]

    @property
    def tractive_force_N(self) -> np.ndarray:
        """Traction of all powered wheelsets together."""
        return self.outputs["tractive_force_N"].ravel()

    @property
    def currents_A(self) -> np.ndarray:
        """Armature current of every motor, nm by N."""
        return self.outputs["currents_A"]

    @property
    def energy_J(self) -> float:
        """Electrical energy drawn from the track, the integral of V * sum(i) dt."""
        power = self.outputs["power_W"].ravel()
        t_end = self.journey_time_s
        keep = self.time_s <= t_end
        t, pw = self.time_s[keep], power[keep]
        if t[-1] < t_end < self.time_s[-1]:  # close the last partial interval
            t = np.append(t, t_end)
            pw = np.append(pw, np.interp(t_end, self.time_s, power))
        return float(np.trapezoid(pw, t))

    @property
    def journey_time_s(self) -> float:
        """Time from the start to the finish condition."""
        return float(self.finish_time_s if self.finish_time_s is not None else self.time_s[-1])

    def section_steady(
        self, window_s: float = 1.0, min_duration_s: float = 2.0
    ) -> list[SectionSteady | None]:
        """Mean speed, voltage and traction over the last ``window_s`` seconds during which
        the whole train was on each section; ``None`` where it was so for less than
        ``min_duration_s``."""
        rear, front = self.positions_m.min(axis=0), self.positions_m.max(axis=0)
        out: list[SectionSteady | None] = []
        for name, a, b in self.model.route.sections:
            on = np.nonzero((rear >= a) & (front <= b))[0]
            t_on = self.time_s[on]
            if on.size < 2 or t_on[-1] - t_on[0] < min_duration_s:
                out.append(None)
                continue
            last = on[t_on >= t_on[-1] - window_s]
            out.append(
                SectionSteady(
                    name,
                    float(self.speed_mps[last].mean()),
                    float(self.voltage_V[last].mean()),
                    float(self.tractive_force_N[last].mean()),
                    float(t_on[0]),
                    float(t_on[-1]),
                )
            )
        return out
