"""The six settings dataclasses, validated by pydantic through
:func:`rail_ocp.settings_validation.settings_dataclass` (issue #16)."""

from __future__ import annotations

import dataclasses
import math
import pickle

import numpy as np
import pytest

from rail_ocp.errors import SettingsError
from rail_ocp.ocp.settings import CollocationSettings, IpoptSettings
from rail_ocp.reference.profiles import PROFILES, ReferenceSettings
from rail_ocp.reference.speed_limits import SpeedProfileSettings
from rail_ocp.simulate.integrate import FeedbackSettings, IntegratorSettings

CLASSES = [
    IntegratorSettings,
    FeedbackSettings,
    ReferenceSettings,
    SpeedProfileSettings,
    CollocationSettings,
    IpoptSettings,
]

NAN, INF = math.nan, math.inf
POSITIVE = [0.0, -1.0, NAN, INF, -INF, "1.0", True]  # for a finite number > 0
NON_NEGATIVE = [-1e-9, NAN, INF, "0", False]  # for a finite number >= 0
FRACTION = [0.0, 1.5, -0.5, NAN, INF, "0.9"]  # for a fraction in (0, 1]

# (class, field, bad values): every constrained field of every class
BAD = [
    (IntegratorSettings, "dt_s", POSITIVE),
    (IntegratorSettings, "t_max_s", [*POSITIVE, None]),
    (IntegratorSettings, "chunk_s", POSITIVE),
    (IntegratorSettings, "rtol", POSITIVE),
    (IntegratorSettings, "atol", POSITIVE),
    (IntegratorSettings, "method", ["rk4", "BDF", 1]),
    (IntegratorSettings, "compile", [1, "yes"]),
    (FeedbackSettings, "gain_V_per_mps", [*POSITIVE, None]),
    (FeedbackSettings, "clip", [1, "true", None]),
    (FeedbackSettings, "reference", [{}, None, SpeedProfileSettings()]),
    (ReferenceSettings, "profile", ["exp", "Step", None, 1]),
    (ReferenceSettings, "sigma_per_s", [*POSITIVE, None]),
    (ReferenceSettings, "desired_speed_mps", POSITIVE),
    (ReferenceSettings, "limit_fraction", [*FRACTION, None]),
    (ReferenceSettings, "acceleration_mps2", POSITIVE),
    (ReferenceSettings, "tracking", ["position", None]),
    (ReferenceSettings, "position_gain_per_s", NON_NEGATIVE),
    (ReferenceSettings, "braking_mps2", POSITIVE),
    (ReferenceSettings, "line_acceleration_mps2", POSITIVE),
    (SpeedProfileSettings, "limit_fraction", FRACTION),
    (SpeedProfileSettings, "acceleration_mps2", POSITIVE),
    (SpeedProfileSettings, "braking_mps2", POSITIVE),
    (SpeedProfileSettings, "final_speed_mps", NON_NEGATIVE),
    (SpeedProfileSettings, "margin_m", NON_NEGATIVE),
    (SpeedProfileSettings, "grid_m", POSITIVE),
    (SpeedProfileSettings, "train_length_m", [*NON_NEGATIVE, None]),
    (SpeedProfileSettings, "creep_speed_mps", NON_NEGATIVE),
    (SpeedProfileSettings, "brake_deceleration_mps2", POSITIVE),
    (SpeedProfileSettings, "brake_fraction", FRACTION),
    (SpeedProfileSettings, "min_braking_mps2", POSITIVE),
    (SpeedProfileSettings, "gravity_mps2", POSITIVE),
    (CollocationSettings, "interval_s", POSITIVE),
    (CollocationSettings, "degree", [0, 10, -1, 2.0, "3", True]),
    (CollocationSettings, "voltage_profile", ["linear", None]),
    (CollocationSettings, "regularisation", NON_NEGATIVE),
    (CollocationSettings, "brake_weight", NON_NEGATIVE),
    (CollocationSettings, "window_s", [*POSITIVE, "AUTO", "50"]),
    (CollocationSettings, "overlap_s", NON_NEGATIVE),
    (CollocationSettings, "horizon_margin_s", [*NON_NEGATIVE, None]),
    (CollocationSettings, "horizon_margin_fraction", NON_NEGATIVE),
    (CollocationSettings, "parallel", [0, "no"]),
    (IpoptSettings, "linear_solver", ["umfpack", "MUMPS", None]),
    (IpoptSettings, "tol", POSITIVE),
    (IpoptSettings, "max_iter", [0, -5, 100.0, "100", True]),
    (IpoptSettings, "mumps_scaling", [-3, 78, 8.0]),
    (IpoptSettings, "mumps_pivot_order", [-1, 8, None, 0.0]),
    (IpoptSettings, "mu_init", POSITIVE),
    (IpoptSettings, "warm_start_init_point", [1, "yes"]),
    (IpoptSettings, "mu_strategy", ["fast", None]),
    (IpoptSettings, "acceptable_tol", POSITIVE),
    (IpoptSettings, "options", [None, [("max_cpu_time", 10)]]),
]
CASES = [
    pytest.param(cls, name, value, id=f"{cls.__name__}.{name}={value!r}")
    for cls, name, values in BAD
    for value in values
]


@pytest.mark.parametrize(("cls", "name", "value"), CASES)
def test_a_bad_value_is_one_line_naming_class_field_and_value(cls, name, value):
    with pytest.raises(SettingsError) as info:
        cls(**{name: value})
    message = str(info.value)
    assert message.startswith(f"{cls.__name__}.{name}: expected "), message
    assert message.endswith(f", got {value!r}"), message
    assert "\n" not in message


@pytest.mark.parametrize(("cls", "name", "value"), CASES)
def test_replace_validates(cls, name, value):
    with pytest.raises(SettingsError, match=rf"^{cls.__name__}\.{name}: "):
        dataclasses.replace(cls(), **{name: value})


def test_every_constrained_field_has_a_case():
    covered = {(cls, name) for cls, name, _ in BAD}
    assert covered == {(cls, f.name) for cls in CLASSES for f in dataclasses.fields(cls)}


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (
            lambda: FeedbackSettings(gain_V_per_mps=0.0),
            "FeedbackSettings.gain_V_per_mps: expected a finite number > 0, got 0.0",
        ),
        (
            lambda: IntegratorSettings(dt_s=NAN),
            "IntegratorSettings.dt_s: expected a finite number > 0 or None, got nan",
        ),
        (
            lambda: IntegratorSettings(method="rk4"),
            "IntegratorSettings.method: expected 'bdf', 'adams' or None, got 'rk4'",
        ),
        (
            lambda: ReferenceSettings(limit_fraction=1.5),
            "ReferenceSettings.limit_fraction: expected a finite number in (0, 1], got 1.5",
        ),
        (
            lambda: ReferenceSettings(profile="exp"),
            "ReferenceSettings.profile: expected 'auto', 'exponential', 'step', 'ramp' or "
            "'speed_limits', got 'exp'",
        ),
        (
            lambda: SpeedProfileSettings(margin_m=-1.0),
            "SpeedProfileSettings.margin_m: expected a finite number >= 0, got -1.0",
        ),
        (
            lambda: CollocationSettings(degree=10),
            "CollocationSettings.degree: expected an integer in [1, 9] or None, got 10",
        ),
        (
            lambda: CollocationSettings(window_s="50"),
            "CollocationSettings.window_s: expected a finite number > 0, 'auto' or None, got '50'",
        ),
        (
            lambda: IpoptSettings(max_iter=100.0),
            "IpoptSettings.max_iter: expected an integer >= 1 or None, got 100.0",
        ),
        (
            lambda: FeedbackSettings(reference={}),
            "FeedbackSettings.reference: expected a ReferenceSettings, got {}",
        ),
        (
            lambda: FeedbackSettings(clip="true"),
            "FeedbackSettings.clip: expected True or False, got 'true'",
        ),
    ],
)
def test_messages_say_what_was_expected(make, message):
    with pytest.raises(SettingsError) as info:
        make()
    assert str(info.value) == message


def test_every_failing_field_is_named_on_one_line():
    with pytest.raises(SettingsError) as info:
        IpoptSettings(tol=-1.0, mu_strategy="fast")
    assert str(info.value) == (
        "IpoptSettings.tol: expected a finite number > 0 or None, got -1.0; "
        "IpoptSettings.mu_strategy: expected 'monotone' or 'adaptive', got 'fast'"
    )


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (
            lambda: FeedbackSettings(gain=500.0),
            "FeedbackSettings: unknown setting 'gain'; did you mean 'gain_V_per_mps'?",
        ),
        (
            lambda: IntegratorSettings(rtoll=1e-6),
            "IntegratorSettings: unknown setting 'rtoll'; did you mean 'rtol'?",
        ),
        (lambda: IpoptSettings(xyz=1), "IpoptSettings: unknown setting 'xyz'"),
    ],
)
def test_unknown_keywords_are_refused(make, message):
    with pytest.raises(SettingsError) as info:
        make()
    assert str(info.value) == message


def test_too_many_positional_arguments_are_refused():
    with pytest.raises(
        SettingsError, match=r"^FeedbackSettings: unexpected positional argument, got 'extra'$"
    ):
        FeedbackSettings(500.0, True, ReferenceSettings(), "extra")


@pytest.mark.parametrize("cls", CLASSES)
def test_the_defaults_construct_and_keep_their_values(cls):
    made = cls()
    for f in dataclasses.fields(cls):
        default = f.default_factory() if f.default is dataclasses.MISSING else f.default
        assert getattr(made, f.name) == default


@pytest.mark.parametrize("cls", CLASSES)
def test_frozen_and_equal_by_value(cls):
    made = cls()
    assert made == cls()
    name = dataclasses.fields(cls)[0].name
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(made, name, getattr(made, name))


@pytest.mark.parametrize("cls", [c for c in CLASSES if c is not IpoptSettings])  # its options are a dict
def test_hashable(cls):
    assert hash(cls()) == hash(cls())
    assert len({cls(), cls()}) == 1


@pytest.mark.parametrize(
    "made",
    [
        IntegratorSettings(dt_s=0.5, method="adams", compile=False),
        FeedbackSettings(gain_V_per_mps=800.0, clip=False, reference=ReferenceSettings(profile="ramp")),
        ReferenceSettings(profile="speed_limits", desired_speed_mps=3.0, tracking="distance"),
        SpeedProfileSettings(grid_m=2.0, brake_deceleration_mps2=0.5),
        CollocationSettings(interval_s=0.5, degree=2, window_s=30.0, overlap_s=5.0, parallel=True),
        IpoptSettings(tol=1e-6, max_iter=50, options={"print_level": 5}),
    ],
    ids=lambda m: type(m).__name__,
)
def test_pickling_round_trips(made):
    back = pickle.loads(pickle.dumps(made))
    assert back == made and type(back) is type(made)
    assert dataclasses.asdict(back) == dataclasses.asdict(made)


def test_replace_keeps_the_other_fields():
    base = IpoptSettings(tol=1e-6, options={"a": 1})
    changed = dataclasses.replace(base, max_iter=7)
    assert (changed.tol, changed.max_iter, changed.options) == (1e-6, 7, {"a": 1})


def test_none_is_still_resolved_later():
    # every field whose default is None accepts None explicitly
    for cls in CLASSES:
        for f in dataclasses.fields(cls):
            if f.default is None:
                assert getattr(cls(**{f.name: None}), f.name) is None


def test_an_integer_is_a_number_and_numpy_floats_are_accepted():
    assert IntegratorSettings(dt_s=1).dt_s == 1.0
    assert isinstance(IntegratorSettings(dt_s=1).dt_s, float)
    assert FeedbackSettings(gain_V_per_mps=np.float64(300.0)).gain_V_per_mps == 300.0
    assert SpeedProfileSettings(train_length_m=np.float64(12.5)).train_length_m == 12.5


def test_the_choices_are_declared_once():
    assert PROFILES == ("auto", "exponential", "step", "ramp", "speed_limits")
    for profile in PROFILES:
        assert ReferenceSettings(profile=profile).profile == profile


def test_settings_error_is_a_value_error():
    # callers that catch ValueError keep working
    with pytest.raises(ValueError):
        FeedbackSettings(gain_V_per_mps=-1.0)
