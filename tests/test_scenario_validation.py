"""Bad scenario files end in one ScenarioError naming the file and the field (issue #16).

Each test edits a shipped file in one place and checks the error's field and message;
every case here loaded silently, or raised a Python error, before the files were
validated by the pydantic models of ``rail_ocp.scenario.schema``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from rail_ocp.errors import RailOcpError
from rail_ocp.scenario import ScenarioError, check_journey, load_route, load_train, scenario_dir
from rail_ocp.scenario.consist import load_consist
from rail_ocp.scenario.names import safe_name
from rail_ocp.scenario.ttobench import load_ttobench


def shipped(kind: str, name: str) -> str:
    suffix = "json" if kind == "ttobench" else "toml"
    folder = kind if kind == "ttobench" else f"{kind}s"
    return (scenario_dir() / folder / f"{name}.{suffix}").read_text(encoding="utf-8")


def edited(tmp_path: Path, kind: str, name: str, old: str, new: str, count: int = 1) -> Path:
    """The shipped file with ``old`` replaced by ``new`` (``old`` must occur ``count`` times)."""
    text = shipped(kind, name)
    assert text.count(old) == count, (old, text.count(old))
    path = tmp_path / f"{name}.toml"
    path.write_text(text.replace(old, new), encoding="utf-8")
    return path


def raises_on(loader, path: Path, field: str, *words: str) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        loader(path)
    err = info.value
    assert err.field == field, str(err)
    assert str(path) in str(err)
    for word in words:
        assert word in str(err), (word, str(err))
    assert "\n" not in str(err)
    return err


GONDOLA = "br232_gondola"
GUIDED = "guided = true                     #"
TWO_RADII = "radius_m = 0.92154\nradius_start_m = 0.92154"
FREIGHT = "class232_freight"


# ----------------------------------------------------------------- the message format


def test_message_format_names_file_and_dotted_field(tmp_path):
    path = edited(
        tmp_path, "route", "test", 'name = "incline"\nlength_m = 5.0', 'name = "incline"\nlength_m = -5.0'
    )
    err = raises_on(load_route, path, "sections[1].length_m")
    assert str(err) == f"{path}: field 'sections[1].length_m': expected a positive number, got -5.0"


# ----------------------------------------------------------------- Python errors before


def test_non_utf8_toml(tmp_path):
    path = tmp_path / "latin1.toml"
    path.write_bytes(shipped("route", "test").replace("Paper §2.4", "Paper \xa72.4").encode("latin-1"))
    raises_on(load_route, path, "route", "UTF-8")


def test_integer_beyond_float_range(tmp_path):
    path = edited(tmp_path, "train", GONDOLA, "mass_kg = 2.8 ", "mass_kg = 1" + "0" * 400 + " ")
    raises_on(load_train, path, "vehicles.br232.bodies[3].mass_kg", "expected a number")


def test_integer_of_more_digits_than_python_parses(tmp_path):
    path = edited(tmp_path, "train", GONDOLA, "mass_kg = 2.8 ", "mass_kg = 1" + "0" * 5000 + " ")
    raises_on(load_train, path, "train", "not valid TOML")


def test_section_of_1e308_m(tmp_path):
    path = edited(
        tmp_path, "route", "test", 'name = "incline"\nlength_m = 5.0', 'name = "incline"\nlength_m = 1e308'
    )
    raises_on(load_route, path, "sections[1].length_m", "<= 1e+07")


def test_ttobench_unit_given_as_an_object(tmp_path):
    doc = json.loads(shipped("ttobench", "00_reference"))
    doc["speed limits"]["units"]["velocity"] = {"unit": "km/h"}
    path = tmp_path / "unit.json"
    path.write_text(json.dumps(doc))
    raises_on(load_ttobench, path, "speed limits.units.velocity", "expected one of")


@pytest.mark.parametrize("suffix", ["toml", "json"])
def test_deeply_nested_file(tmp_path, suffix):
    path = tmp_path / f"deep.{suffix}"
    depth = 100_000
    path.write_text(("x = " if suffix == "toml" else "") + "[" * depth + "]" * depth + "\n")
    raises_on(load_route, path, "route", "nested too deeply")


def test_start_at_the_finish(tmp_path):
    path = edited(tmp_path, "route", "test", "rear_position_m = 0.0", "rear_position_m = 26.5")
    raises_on(load_route, path, "start.rear_position_m", "26.5", "finish")


def test_micrometre_ttobench_track(tmp_path):
    doc = json.loads(shipped("ttobench", "00_reference"))
    doc["stops"]["values"] = [0.0, 1e-6]
    doc["speed limits"]["values"] = [[0.0, 100.0]]
    doc["gradients"]["values"] = [[0.0, 0.0]]
    path = tmp_path / "short.json"
    path.write_text(json.dumps(doc))
    raises_on(load_ttobench, path, "stops.values[1]", "smoothing length")


def test_route_shorter_than_the_train_names_the_length_it_needs(tmp_path):
    doc = json.loads(shipped("ttobench", "00_reference"))
    doc["stops"]["values"] = [0.0, 200.0]
    doc["speed limits"]["values"] = [[0.0, 100.0]]
    doc["gradients"]["values"] = [[0.0, 0.0]]
    path = tmp_path / "short.json"
    path.write_text(json.dumps(doc))
    route = load_ttobench(path)
    long_train = load_consist(FREIGHT, wagons=20)
    with pytest.raises(ScenarioError, match=f"needs a route longer than {long_train.length_m:.6g} m") as info:
        check_journey(long_train, route)
    assert str(path) in str(info.value)
    short_train = load_consist(FREIGHT, wagons=1)
    assert check_journey(short_train, route) == pytest.approx(200.0 - short_train.length_m)


def test_journey_of_the_test_route():
    train = load_train(GONDOLA)
    route = load_route("test")
    assert check_journey(train, route) == pytest.approx(route.sections[-2][2])


# ----------------------------------------------------------------- size limits


def test_too_many_wagons_is_refused_quickly():
    t0 = time.perf_counter()
    with pytest.raises(ScenarioError, match=r"300009 bodies \(about 1200042 states\); at most 2000") as info:
        load_consist(FREIGHT, wagons=100_000)
    assert info.value.field == "consist[1].count"
    assert time.perf_counter() - t0 < 5.0


def test_count_beyond_a_billion(tmp_path):
    path = edited(tmp_path, "train", FREIGHT, "count = 40 ", "count = 1" + "0" * 400 + " ")
    raises_on(load_train, path, "consist[1].count", "<= 1e+09")


def test_count_of_ten_million(tmp_path):
    path = edited(tmp_path, "train", FREIGHT, "count = 40 ", "count = 10000000 ")
    raises_on(load_train, path, "consist[1].count", "30000009 bodies")


# ----------------------------------------------------------------- unknown keys


def test_typo_of_a_key_suggests_the_known_one(tmp_path):
    path = edited(tmp_path, "train", FREIGHT, "current_max_A = 2790.0", "curent_max_A = 2790.0")
    raises_on(
        load_train,
        path,
        "controller.curent_max_A",
        "unknown key 'curent_max_A'",
        "did you mean 'current_max_A'",
    )


def test_key_nothing_reads_is_refused(tmp_path):
    path = edited(
        tmp_path,
        "train",
        FREIGHT,
        "max_speed_mps = 33.3333",
        'adhesion = "curtius_kniffler"\nmax_speed_mps = 33.3333',
    )
    raises_on(load_train, path, "traction_limits.adhesion", "unknown key 'adhesion'")


def test_typo_in_a_vehicle_type_table(tmp_path):
    path = edited(tmp_path, "train", GONDOLA, "mass_kg = 2.8 ", "mas_kg = 2.8 ")
    err = raises_on(load_train, path, "vehicles.br232.bodies[3].mas_kg", "did you mean 'mass_kg'")
    assert "more error" in str(err)  # mass_kg is missing too


def test_typo_in_a_route_section(tmp_path):
    path = edited(tmp_path, "route", "test", 'gradient = "1/60"', 'gradiant = "1/60"')
    raises_on(load_route, path, "sections[1].gradiant", "did you mean 'gradient'")


def test_typo_in_a_ttobench_track(tmp_path):
    doc = json.loads(shipped("ttobench", "00_reference"))
    doc["gradient"] = doc.pop("gradients")
    path = tmp_path / "typo.json"
    path.write_text(json.dumps(doc))
    raises_on(load_ttobench, path, "gradient", "did you mean 'gradients'")


@pytest.mark.parametrize("name", [GONDOLA, FREIGHT])
def test_shipped_trains_carry_no_unread_keys(name):
    text = shipped("train", name)
    assert "adhesion =" not in text and "max_tractive_effort_N" not in text
    assert load_train(name).name == name


# ----------------------------------------------------------------- strict types


@pytest.mark.parametrize(
    ("old", "new", "field", "word"),
    [
        ("mass_kg = 2.8 ", 'mass_kg = "2.8" ', "vehicles.br232.bodies[3].mass_kg", "expected a number"),
        ("mass_kg = 2.8 ", "mass_kg = true ", "vehicles.br232.bodies[3].mass_kg", "expected a number"),
        ("mass_kg = 2.8 ", "mass_kg = nan ", "vehicles.br232.bodies[3].mass_kg", "finite"),
        ("mass_kg = 2.8 ", "mass_kg = inf ", "vehicles.br232.bodies[3].mass_kg", "finite"),
        (GUIDED, "guided = 1 #", "vehicles.gondola.bodies[0].guided", "true or false"),
        ("count = 1", "count = 2.7", "consist[1].count", "expected an integer, got 2.7"),
        ("count = 1", "count = 0.5", "consist[1].count", "expected an integer, got 0.5"),
        ("count = 1", "count = 0", "consist[1].count", ">= 1"),
        ("gravity_mps2 = 9.81", "gravity_mps2 = 1e6", "train.gravity_mps2", "<= 30"),
    ],
)
def test_train_values_that_meant_nothing(tmp_path, old, new, field, word):
    path = edited(tmp_path, "train", GONDOLA, old, new)
    raises_on(load_train, path, field, word)


def test_motor_on_a_carbody(tmp_path):
    path = edited(
        tmp_path, "train", GONDOLA, 'wheelsets = ["wheelset3", "wheelset4"]', 'wheelsets = ["carbody"]'
    )
    raises_on(load_train, path, "vehicles.br232.motors[1].wheelsets", "'carbody' is a carbody")


def test_wheelset_in_two_motors(tmp_path):
    path = edited(
        tmp_path,
        "train",
        GONDOLA,
        'wheelsets = ["wheelset3", "wheelset4"]',
        'wheelsets = ["wheelset2", "wheelset4"]',
    )
    raises_on(load_train, path, "vehicles.br232.motors[1].wheelsets", "'wheelset2' is driven by 'motor1'")


def test_two_vehicles_of_one_name(tmp_path):
    path = edited(tmp_path, "train", GONDOLA, 'name = "wagon"', 'name = "loco"')
    raises_on(load_train, path, "consist", "two bodies are called 'loco.bogie1'")


# ----------------------------------------------------------------- routes


LIMIT = "[[speed_limits]]\nposition_m = 0.0\nspeed_mps = 0.5\n"


@pytest.mark.parametrize(
    ("old", "new", "field", "word"),
    [
        (
            LIMIT,
            LIMIT + "[[speed_limits]]\nposition_m = 40.0\nspeed_mps = 0.3\n",
            "speed_limits[1].position_m",
            "past the route end",
        ),
        (
            LIMIT,
            LIMIT + "[[speed_limits]]\nposition_m = 0.0\nspeed_mps = 0.3\n",
            "speed_limits[1].position_m",
            "a second speed limit",
        ),
        (
            "smoothing_length_m = 0.05",
            "smoothing_length_m = 2.0",
            "route.smoothing_length_m",
            "longer than section 'curve'",
        ),
        ("radius_m = 0.92154", "radius_m = 0.001", "sections[5].radius_m", "at least 0.5 m"),
        ("radius_m = 0.92154", TWO_RADII, "sections[5].radius_start_m", "not both"),
        ("angle_deg = 90.0 ", "angle_deg = 90.0\nlength_m = 1.0 ", "sections[5].angle_deg", "not both"),
        ('section = "curve"', 'section = "curve"\nposition_m = 20.0', "finish.position_m", "not both"),
        ('section = "curve"', 'section = "curv"', "finish.section", "did you mean 'curve'"),
        ('gradient = "1/60"', 'gradient = "1/4"', "sections[1].gradient", "steeper than 1 in 5"),
        ('name = "test"', 'name = "../../../tmp/x"', "route.name", "not a safe name"),
        ('direction = "left"', 'direction = "up"', "sections[5].direction", "'left' or 'right'"),
    ],
)
def test_route_values_that_meant_nothing(tmp_path, old, new, field, word):
    path = edited(tmp_path, "route", "test", old, new)
    raises_on(load_route, path, field, word)


def test_speed_limits_in_any_order_are_sorted(tmp_path):
    later = "[[speed_limits]]\nposition_m = 20.0\nspeed_mps = 0.3\n"
    path = edited(tmp_path, "route", "test", LIMIT, later + LIMIT)
    assert load_route(path).speed_limits_mps == ((0.0, 0.5), (20.0, 0.3))


def test_straight_radius_may_be_written_inf(tmp_path):
    path = edited(
        tmp_path,
        "route",
        "test",
        'name = "flat4"\nlength_m = 5.0',
        'name = "flat4"\nlength_m = 5.0\nradius_m = "inf"',
    )
    assert load_route(path).curvatures[-1] == (pytest.approx(26.44755164699457), 0.0, 0.0)


def test_ttobench_id_must_be_a_safe_name(tmp_path):
    doc = json.loads(shipped("ttobench", "00_reference"))
    doc["metadata"]["id"] = "../x"
    path = tmp_path / "id.json"
    path.write_text(json.dumps(doc))
    raises_on(load_ttobench, path, "metadata.id", "not a safe name")


@pytest.mark.parametrize("name", ["../../../tmp/x", "a/b", "", ".hidden", "x" * 65, "a b"])
def test_file_names_refuse_unsafe_names(name):
    with pytest.raises(ScenarioError, match="not a safe name"):
        safe_name(name, "<route>", "route.name")


def test_safe_names_pass():
    assert safe_name("CH_StGallen_Wil") == "CH_StGallen_Wil"


# ----------------------------------------------------------------- did you mean


@pytest.mark.parametrize(
    ("loader", "spec", "suggestion"),
    [
        (load_route, "tets", "did you mean 'test'"),
        (load_train, "br232", "did you mean 'br232_gondola'"),
        (load_consist, "class232", "did you mean 'class232_freight'"),
        (load_route, "ttobench:CH_StGallen_Wi", "did you mean 'CH_StGallen_Wil'"),
    ],
)
def test_near_miss_names_get_a_suggestion(loader, spec, suggestion):
    with pytest.raises(RailOcpError, match=suggestion):
        loader(spec)


@pytest.mark.parametrize(
    ("args", "suggestion"),
    [
        (["forward", "--route", "tets"], "did you mean 'test'?"),
        (["forward", "--train", "br232"], "did you mean 'br232_gondola'?"),
        (["route", "--route", "ttobench:CH_StGallen_Wi"], "did you mean 'CH_StGallen_Wil'?"),
        # the option is range-checked where it is parsed, before any train is built
        (["forward", "--train", "class232_freight", "--wagons", "100000"], "--wagons 100000"),
    ],
)
def test_command_line_says_it_in_one_line(tmp_path, args, suggestion):
    from typer.testing import CliRunner

    from rail_ocp.cli import app

    result = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "out")])
    assert result.exit_code == 1
    message = " ".join(result.stderr.split())
    assert message.startswith("error:") and suggestion in message, message
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())
