"""TTOBench trains (JSON) as point-fidelity :class:`~rail_ocp.scenario.Train` objects.

A TTOBench train (``scenarios/ttobench/trains/README.md``) is one mass with force and
power limits, Davis resistance and brakes. The four trains of TTOBench v1.5 ship with
rail_ocp and are named ``ttobench:<ID>`` (``ttobench:NL_Intercity_VIRM6``); a path to a
``.json`` file of that format works too. Every field of the format is validated
(:class:`~rail_ocp.scenario.ttobench_schema.TrainJsonFile`), converted to SI and kept in
``Train.limits`` (:class:`~rail_ocp.scenario.types.DrivingLimits`), where the
energy-optimal problem reads it.

For :class:`~rail_ocp.model.train_model.TrainModel`, whose control is a track voltage
driving DC motors (Eqs. 4-7), the train becomes one body carrying one *equivalent motor*
whose steady characteristic is the TTOBench traction envelope
``F <= min(F_max, P_max / v)``. With ``c = 1000 V / v_max`` (so the back-EMF is 1000 V at
the top speed, the scale of the class 232's 700 V) the motor has

* wheel diameter 1 m and gear ratio 1, ``Kt = c / 4`` and ``Ke = c / 2``, so that the
  rim force is ``c i`` (Eq. 7) and the back-EMF ``c v`` (Eqs. 4-6): ``E i = F v``, the
  conversion is lossless apart from the resistance;
* resistance ``R = l c^2 v_c / F_max`` with ``v_c = P_max / F_max`` the speed where the
  force and power limits meet and ``l`` = :data:`COPPER_LOSS` (5 %): the copper loss
  ``R i^2`` is 5 % of the power there and falls as ``(v_c / v)^2`` above it (0.9 % at
  2.3 v_c). A smaller ``R`` makes the feedback loop of Eq. (17) stiffer in proportion
  (its gain in newtons per volt is ``c / R``);
* inductance ``L = R`` x :data:`TIME_CONSTANT_S` (1 s; the class 232's ``L / R`` is
  0.5 s). With the CLI's feedback defaults (K = 500, profile ``auto``) on the 16 tracks
  with the 4 trains, CVODES's error test failed on 20 of the 64 pairs at 0.5 % copper
  loss and L / R = critical damping (a few ms), on 1 at 5 % and 0.5 s, on none at 5 %
  and 1 s (nor at 10 % and 0.5 s);
* ``Train.current_max_A = F_max / c`` and ``Train.power_max_W = P_max``: the
  controller's voltage limits (:func:`rail_ocp.simulate.integrate.voltage_limits`) hold
  the force at ``F_max`` and the electrical power at ``P_max``; the top voltage is
  ``c v_max``, so the force falls to 0 at the top speed ``v_max`` (within ``F R / c^2``
  of it, a few cm/s); a rectifier (``Train.rectifier``): the motor does not brake;
* the brake (``Train.brake_max_force_N``) is the regenerative and the pneumatic brake
  together, ``F_reg + F_pn``, at most ``max deceleration`` times the inertial mass.

The rotating-mass factor ``rho`` enters without a change to the model's equations: the
body's mass is the inertial mass ``m (1 + rho)`` and ``Train.gravity_mps2`` is
``9.81 / (1 + rho)``, so that gravity (and curving resistance and the brake shares, which
the model computes from mass times gravity or by mass fraction) acts on ``m g`` while
the acceleration is ``F / (m (1 + rho))``. ``Train.mass_kg`` is therefore the inertial
mass; ``Train.limits.static_mass_kg`` is ``m``.

Not represented in the simulation (kept as data in ``Train.limits``): the regenerative
power limit, the efficiencies, the maximum acceleration (a comfort limit of the driver,
not of the motor), the tunnel resistance and the ETCS braking data. The reference the
feedback follows is built from the route's limits; the train's top speed is held by the
top voltage.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

from rail_ocp.scenario.names import did_you_mean
from rail_ocp.scenario.schema import validate
from rail_ocp.scenario.shipped import scenario_dir
from rail_ocp.scenario.ttobench_schema import TrainJsonFile
from rail_ocp.scenario.types import (
    Body,
    DrivingLimits,
    EtcsTrainData,
    Motor,
    ScenarioError,
    Train,
    Vehicle,
)

__all__ = [
    "COPPER_LOSS",
    "GRAVITY_MPS2",
    "is_ttobench_train",
    "known_ttobench_trains",
    "load_ttobench_train",
    "parse_ttobench_train",
    "read_json",
]

logger = logging.getLogger(__name__)

PREFIX = "ttobench:"

GRAVITY_MPS2 = 9.81
"""Gravitational acceleration of a TTOBench train (the value of the library's utils)."""

COPPER_LOSS = 0.05
"""Copper loss of the equivalent motor, as a fraction of the power, where the force and
power limits meet (see the module docstring)."""

TIME_CONSTANT_S = 1.0
"""Electrical time constant ``L / R`` of the equivalent motor (see the module docstring)."""

BACK_EMF_AT_TOP_SPEED_V = 1000.0
"""Back-EMF of the equivalent motor at the train's top speed."""

SIGN_SPEED_MPS = 0.2
"""tanh regularisation of the constant Davis term (as the class 232's: 0.7 km/h)."""

POINT_BODY = "train"
"""Name of the single body (as :data:`rail_ocp.scenario.consist.POINT_BODY`)."""


def trains_dir() -> Path:
    """Directory of the TTOBench trains shipped with rail_ocp."""
    return scenario_dir() / "ttobench" / "trains"


def known_ttobench_trains() -> list[str]:
    """IDs of the TTOBench trains shipped with the package (use as ``ttobench:<ID>``)."""
    return sorted(p.stem for p in trains_dir().glob("*.json"))


def is_ttobench_train(name_or_path: str | Path) -> bool:
    """Whether ``name_or_path`` names a TTOBench train: ``ttobench:<ID>`` or a ``.json``."""
    text = str(name_or_path)
    return text.startswith(PREFIX) or text.endswith(".json")


def resolve_ttobench(spec: str | Path, folder: Path, known: list[str], kind: str) -> Path:
    """The file of ``ttobench:<ID>`` in ``folder``, or of a path; a did-you-mean if unknown."""
    text = str(spec)
    if text.startswith(PREFIX):
        item = text[len(PREFIX) :]
        if item not in known:
            raise ScenarioError(
                text,
                kind,
                f"unknown TTOBench {kind} {item!r}{did_you_mean(item, known)}; known: {', '.join(known)}",
            )
        return folder / f"{item}.json"
    path = Path(text)
    if not path.is_file():
        raise ScenarioError(path, kind, f"file not found; expected a TTOBench {kind} .json file")
    return path


def read_json(path: Path, kind: str) -> Any:
    """The decoded JSON of ``path``; every failure is a :class:`ScenarioError`."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:  # JSONDecodeError, or an integer of > 4300 digits
        raise ScenarioError(path, kind, f"not valid JSON ({exc})") from None
    except RecursionError:
        raise ScenarioError(path, kind, "not valid JSON (nested too deeply)") from None
    except OSError as exc:
        raise ScenarioError(path, kind, f"cannot read file ({exc.strerror})") from None


def check_id(source: str | Path, found: str, kind: str) -> None:
    """TTOBench's rule: a file's ``metadata.id`` is its file name without ``.json``."""
    stem = Path(str(source)).stem
    if str(source).endswith(".json") and found != stem:
        raise ScenarioError(
            source,
            "metadata.id",
            f"{found!r} differs from the file name {stem!r}; TTOBench requires them equal",
        )


def load_ttobench_train(spec: str | Path) -> Train:
    """Load and validate a TTOBench train as a point-fidelity :class:`Train`.

    Parameters
    ----------
    spec
        ``"ttobench:<ID>"`` for a shipped train (see :func:`known_ttobench_trains`), or the
        path of a TTOBench train ``.json`` file.

    Returns
    -------
    Train
        One body, one equivalent motor, ``limits`` holding every field of the file in SI.

    Raises
    ------
    ScenarioError
        If the train is unknown, the file cannot be read, or a field is missing, unknown
        or invalid; the message names the file and the field.
    """
    path = resolve_ttobench(spec, trains_dir(), known_ttobench_trains(), "train")
    return parse_ttobench_train(read_json(path, "train"), path)


def parse_ttobench_train(data: Any, source: str | Path = "<ttobench train>") -> Train:
    """Build a point-fidelity :class:`Train` from the decoded JSON of a TTOBench train.

    Parameters
    ----------
    data
        The decoded JSON document.
    source
        Where it came from, for messages and ``Train.source``; a ``.json`` path must be
        named after ``metadata.id``.

    Returns
    -------
    Train
        See the module docstring for how the limits become the equivalent motor.

    Raises
    ------
    ScenarioError
        For the first field that breaks the rules of TTOBench's ``validate_trains.py``.
    """
    spec = validate(TrainJsonFile, data, source, "train")
    check_id(source, spec.metadata.id, "train")
    if (spec.efficiency_traction is None) != (spec.efficiency_reg_brake is None):
        missing = "efficiency traction" if spec.efficiency_traction is None else "efficiency reg brake"
        raise ScenarioError(source, missing, "missing; give both efficiencies or neither")
    limits = _limits(spec)
    mass = limits.inertial_mass_kg
    force_max = limits.traction_force_max_N
    power_max = limits.traction_power_max_W
    v_max = limits.speed_max_mps
    per_amp = BACK_EMF_AT_TOP_SPEED_V / v_max  # c [N/A] = [V s/m]
    corner_mps = power_max / force_max
    resistance = COPPER_LOSS * per_amp**2 * corner_mps / force_max
    inductance = resistance * TIME_CONSTANT_S
    current_max = force_max / per_amp
    brake = limits.regen_force_max_N + limits.pneumatic_force_max_N
    if limits.deceleration_max_mps2 is not None:
        brake = min(brake, limits.deceleration_max_mps2 * mass)
    length = limits.length_m or 0.0
    body = Body(
        name=POINT_BODY,
        vehicle=POINT_BODY,
        kind="carbody",
        mass_kg=mass,
        # A guided point body follows the track heading (Eq. 10); its inertia only scales
        # that moment. That of a uniform rod of the train's length (or 1 m).
        yaw_inertia_kgm2=mass * max(length, 1.0) ** 2 / 12.0,
        offset_m=0.0,
        guided=True,
    )
    motor = Motor(
        name="motor",
        wheelsets=(POINT_BODY,),
        resistance_ohm=resistance,
        inductance_H=inductance,
        back_emf_V_per_rad_per_s=per_amp / 2.0,
        torque_Nm_per_A=per_amp / 4.0,
        gear_ratio=1.0,
        wheel_diameter_m=1.0,
    )
    vehicle = Vehicle(
        name=POINT_BODY,
        type=spec.metadata.id,
        bodies=(POINT_BODY,),
        davis_a_N=limits.davis_N,
        davis_b_Ns_per_m=limits.davis_Ns_per_m,
        davis_c_Ns2_per_m2=limits.davis_Ns2_per_m2,
        length_m=length,
    )
    train = Train(
        name=spec.metadata.id,
        bodies=(body,),
        links=(),
        motors=(motor,),
        vehicles=(vehicle,),
        reference_body=POINT_BODY,
        voltage_min_V=0.0,
        voltage_max_V=per_amp * v_max,
        gravity_mps2=GRAVITY_MPS2 / (1.0 + limits.rotating_mass_factor),
        sign_speed_mps=SIGN_SPEED_MPS,
        curving_coefficient_m=0.0,
        rectifier=True,
        current_max_A=current_max,
        power_max_W=power_max,
        brake_max_force_N=brake,
        source=str(source),
        limits=limits,
    )
    logger.debug(
        "TTOBench train %s: %.0f kg (x %.3f), %.0f N, %.0f W, equivalent motor R = %.3g ohm, L = %.3g H",
        train.name,
        limits.static_mass_kg,
        1.0 + limits.rotating_mass_factor,
        force_max,
        power_max,
        resistance,
        inductance,
    )
    return train


def _si(quantity: Any) -> float | None:
    return None if quantity is None else quantity.si()


def _limits(spec: TrainJsonFile) -> DrivingLimits:
    """Every field of the file in SI units."""
    etcs = None
    if spec.etcs_braking_data is not None:
        e = spec.etcs_braking_data
        etcs = EtcsTrainData(
            emergency_brake_mps2=e.A_brake_emergency.rows_si(),
            service_brake_mps2=e.A_brake_service.rows_si(),
            dry_rail_correction=e.K_dry_rst.si(),
            wet_rail_correction=e.K_wet_rst.si(),
            traction_cutoff_delay_s=e.T_traction.si(),
            emergency_brake_build_up_s=e.T_be.si(),
            service_brake_build_up_s=e.T_bs.si(),
            speed_uncertainty=e.v_uncertainty.si(),
        )
    return DrivingLimits(
        static_mass_kg=spec.mass.si(),
        rotating_mass_factor=_si(spec.rho) or 0.0,
        traction_force_max_N=spec.max_traction_force.si(),
        traction_power_max_W=spec.max_traction_power.si(),
        regen_force_max_N=spec.max_reg_braking_force.si(),
        regen_power_max_W=spec.max_reg_braking_power.si(),
        pneumatic_force_max_N=_si(spec.max_pn_braking_force) or 0.0,
        speed_max_mps=spec.max_speed.si(),
        davis_N=spec.rolling_resistance_r0.si(),
        davis_Ns_per_m=spec.rolling_resistance_r1.si(),
        davis_Ns2_per_m2=spec.rolling_resistance_r2.si(),
        traction_efficiency=_si(spec.efficiency_traction),
        regen_efficiency=_si(spec.efficiency_reg_brake),
        acceleration_max_mps2=_si(spec.max_acceleration),
        deceleration_max_mps2=_si(spec.max_deceleration),
        tunnel_resistance_Ns2_per_m2=spec.tunnel_resistance.rows_si() if spec.tunnel_resistance else (),
        etcs=etcs,
        seats=None if spec.num_seats is None else spec.num_seats.value,
        coaches=None if spec.num_coaches is None else spec.num_coaches.value,
        length_m=_si(spec.length),
    )
