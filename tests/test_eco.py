"""The energy-optimal and minimum-time problems (rail_ocp.ocp.eco), checked against
computations that do not use the NLP: the flat-out run integrated along the track, a
brute-force search over driving strategies with its own integration, mesh refinement, and
the round trip (the NLP's controls replayed by the integrator)."""

from __future__ import annotations

import numpy as np
import pytest

from rail_ocp.errors import SettingsError
from rail_ocp.model.train_model import ModelOptions, TrainModel
from rail_ocp.ocp import eco
from rail_ocp.scenario.consist import load_consist
from rail_ocp.scenario.loader import parse_route

LINE_M = 3000.0
LIMIT_MPS = 25.0
VIRM6 = "ttobench:NL_Intercity_VIRM6"


def _line(limits: list[dict], name: str = "level") -> TrainModel:
    route = parse_route(
        {
            "route": {"name": name},
            "sections": [{"length_m": LINE_M}],
            "speed_limits": limits,
            "finish": {"body": "front"},
        }
    )
    return TrainModel(load_consist(VIRM6, fidelity="point"), route, ModelOptions(yaw=False))


@pytest.fixture(scope="module")
def level_line():
    """A level line of 3 km with one speed limit, the VIRM6 (a point mass with Davis)."""
    return _line([{"position_m": 0.0, "speed_mps": LIMIT_MPS}])


SETTINGS = eco.EcoSettings()  # distance mode: 50 m intervals on 3 km (1/60 of the run)


@pytest.fixture(scope="module")
def minimum(level_line):
    return eco.solve_eco(level_line, SETTINGS, minimum_time=True)


def test_minimum_time_is_the_flat_out_run(level_line, minimum):
    flat = eco.flat_out_run(level_line, SETTINGS.limit_width_m)
    assert minimum.summary["ipopt_status"] == "Solve_Succeeded"
    assert minimum.summary["independent"] == "distance"
    assert minimum.summary["minimum_time_s"] == pytest.approx(flat.time_s[-1], rel=5e-3)


def test_the_time_mode_baseline_still_solves(level_line):
    # the time-mode transcription, kept as the baseline of bench/bench_eco.py
    res = eco.solve_eco(level_line, eco.EcoSettings(independent="time"), minimum_time=True)
    flat = eco.flat_out_run(level_line, SETTINGS.limit_width_m)
    assert res.summary["independent"] == "time"
    assert res.summary["minimum_time_s"] == pytest.approx(flat.time_s[-1], rel=5e-3)


@pytest.fixture(scope="module")
def optimum(level_line, minimum):
    return eco.solve_eco(level_line, SETTINGS, trip_time_s=1.2 * minimum.summary["minimum_time_s"])


def test_the_eco_run_keeps_the_limits_and_the_time(level_line, optimum, minimum):
    s = optimum.summary
    assert s["ipopt_status"] == "Solve_Succeeded"
    assert s["trip_time_s"] <= 1.2 * minimum.summary["minimum_time_s"] * (1 + 1e-8)
    frame = optimum.frame
    assert (frame["speed_mps"] <= LIMIT_MPS + 1e-3).all()
    # less energy than running flat out: the time reserve is spent coasting
    assert s["energy_kWh"] < minimum.summary["energy_kWh"]


def test_a_time_reserve_is_the_trip_time_it_sets(level_line, optimum, minimum):
    """``--time-reserve 20%`` solves the problem ``--trip-time`` would at 1.2 times the
    minimum running time, from the same start (the slowed flat-out run), so the two agree
    exactly, as ``--pareto`` and ``railocp eco-table`` (which pass trip times) do."""
    reserved = eco.solve_eco(level_line, SETTINGS, time_reserve=0.2).summary
    assert reserved["minimum_time_s"] == minimum.summary["minimum_time_s"]
    assert reserved["trip_time_limit_s"] == optimum.summary["trip_time_limit_s"]
    for key in ("energy_kWh", "trip_time_s", "nlp_intervals"):
        assert reserved[key] == optimum.summary[key], key


def test_the_round_trip_agrees_with_the_nlp(optimum, minimum):
    for run in (optimum, minimum):
        rt = run.summary["roundtrip"]
        assert abs(rt["arrival_time_difference"]) <= 1e-3
        assert abs(rt["energy_difference"]) <= 1e-3
        assert rt["final_position_m"] == pytest.approx(LINE_M, abs=2.0)


def test_exactly_one_timetable_option(level_line):
    with pytest.raises(SettingsError, match="exactly one"):
        eco.solve_eco(level_line, SETTINGS, trip_time_s=100.0, minimum_time=True)
    with pytest.raises(SettingsError, match="exactly one"):
        eco.solve_eco(level_line, SETTINGS)


def _limit_over_train(route, length_m: float, front_m: np.ndarray) -> np.ndarray:
    """The lowest piecewise-constant limit anywhere under the train, ``[front - length,
    front]``, from the route's table (not from the smoothed function the NLP uses)."""
    starts = np.array([p for p, _ in route.speed_limits_mps])
    values = np.array([v for _, v in route.speed_limits_mps])
    out = np.empty_like(front_m)
    for n, front in enumerate(front_m):
        first = max(np.searchsorted(starts, front - length_m, side="right") - 1, 0)
        last = max(np.searchsorted(starts, front, side="right") - 1, 0)
        out[n] = values[first : last + 1].min()
    return out


def test_the_round_trip_never_exceeds_a_limit_between_the_nodes():
    # a lower limit in the middle of the line and the minimum time: the run rides both
    # limits; the replay, sampled four times in every control cell (between the NLP's
    # collocation points), keeps under the limit that applies to the whole train
    model = _line(
        [
            {"position_m": 0.0, "speed_mps": LIMIT_MPS},
            {"position_m": 1200.0, "speed_mps": 15.0},
            {"position_m": 1800.0, "speed_mps": LIMIT_MPS},
        ],
        name="dip",
    )
    run = eco.solve_eco(model, SETTINGS, minimum_time=True)
    frame = run.frame
    length_m = float(sum(v.length_m for v in model.train.vehicles))
    limit = _limit_over_train(model.route, length_m, frame["position_m"].to_numpy())
    assert len(frame) > 4 * 3 * run.summary["nlp_intervals"]
    over = frame["speed_mps"].to_numpy() - limit
    # Where the limit rises, the replay's traction starts up to 6 m early (measured 0.06
    # m/s over at 50 m and at 25 m intervals alike): the motor's current lags its voltage
    # by L / R = 1 s, which intervals of 3 s resolve only in part.
    assert over.max() <= 0.1  # m/s
    assert (over > 0.01).mean() < 0.01  # at a few samples only
    # and it rides the lower one (the brake before it, the cruise on it)
    inside = (frame["position_m"] > 1250.0) & (frame["position_m"] < 1750.0)
    assert frame.loc[inside, "speed_mps"].min() > 0.99 * 15.0


def _brute_force(
    model, trip_time_s: float, line_m: float = LINE_M, limit_mps: float = LIMIT_MPS
) -> tuple[float, float, float, float]:
    """The least net energy over the strategies "full traction up to a cruise speed, cruise,
    coast from a point, brake with the regenerative brake at its limit and, below a speed,
    with the whole brake, to rest at the finish", by search over the cruise speed, the
    coasting point and that speed. Each strategy is integrated along the track in the
    motor's steady state (``F = c i``, ``V i = F v + R i^2``), with the efficiencies of the
    file; coasting by the closed-form distance and time to coast between two speeds. The
    energy (kWh), the cruise speed, the coasting point and the braking switch speed."""
    train = model.train
    lim = train.limits
    pt = eco.PointTrain.of(model)
    mass, n = train.mass_kg, 3001
    s = np.linspace(0.0, line_m, n)
    ds = s[1] - s[0]
    copper = pt.resistance_ohm / pt.force_N_per_A**2
    resist = pt.resistance_N

    def drawn_W(force_N, v):  # electrical power for a rim force at a speed
        return (force_N * v + copper * force_N**2) / lim.traction_efficiency

    def full_N(v):
        p = train.power_max_W
        powered = 2.0 * p / (v + np.sqrt(v * v + 4.0 * copper * p))
        top = pt.force_N_per_A * (train.voltage_max_V - pt.emf_V_per_mps * v) / pt.resistance_ohm
        return np.minimum(np.minimum(lim.traction_force_max_N, powered), top)

    def regen_N(v):
        return np.minimum(
            np.minimum(lim.regen_force_max_N, lim.regen_power_max_W / np.maximum(v, 1e-3)),
            train.brake_max_force_N,
        )

    def heun(v2, force):  # one step of ds in v^2 (d v^2 / ds = 2 a(v)), Heun's method
        k1 = 2.0 * force(np.sqrt(max(v2, 0.0))) / mass
        k2 = 2.0 * force(np.sqrt(max(v2 + ds * k1, 0.0))) / mass
        return max(v2 + 0.5 * ds * (k1 + k2), 0.0)

    # coasting, closed form: distance and time to coast from the top of a speed grid down
    vg = np.linspace(0.05, limit_mps + 1.0, 20001)
    decel = resist(vg) / mass
    dist = np.concatenate(
        [np.cumsum((0.5 * (vg[1:] / decel[1:] + vg[:-1] / decel[:-1]) * np.diff(vg))[::-1])[::-1], [0.0]]
    )
    tcoast = np.concatenate(
        [np.cumsum((0.5 * (1 / decel[1:] + 1 / decel[:-1]) * np.diff(vg))[::-1])[::-1], [0.0]]
    )
    # dist decreases with vg: coasting from v0 for x metres ends at D^-1(D(v0) + x)

    def braking(v_switch):
        """Backwards from rest at the finish: speed, regenerated energy and time to rest."""
        v_b, back, t_rest = np.zeros(n), np.zeros(n), np.zeros(n)
        for k in range(n - 1, 0, -1):

            def force(v, full=v_b[k] < v_switch):
                return (train.brake_max_force_N if full else regen_N(v)) + resist(v)

            v_b[k - 1] = np.sqrt(heun(v_b[k] ** 2, force))
            v_mid = 0.5 * (v_b[k - 1] + v_b[k])
            back[k - 1] = back[k] + lim.regen_efficiency * regen_N(v_mid) * ds
            t_rest[k - 1] = t_rest[k] + 2.0 * ds / max(v_b[k - 1] + v_b[k], 1e-9)
        return v_b, back, t_rest

    def traction(v_cruise):
        """Full traction up to v_cruise, then cruise: speed, energy drawn and time."""
        v, e_J, t = np.zeros(n), np.zeros(n), np.zeros(n)
        for k in range(1, n):
            vk = v[k - 1]
            v2 = heun(vk * vk, lambda x: full_N(max(x, 0.1)) - resist(x))
            if v2 >= v_cruise**2:
                v[k] = v_cruise
                f = resist(v_cruise) + mass * (v_cruise**2 - vk * vk) / (2 * ds)
            else:
                v[k] = np.sqrt(v2)
                f = mass * (v2 - vk * vk) / (2 * ds) + resist(0.5 * (vk + v[k]))
            v_mid = max(0.5 * (vk + v[k]), 0.1)
            e_J[k] = e_J[k - 1] + drawn_W(f, v_mid) * ds / v_mid
            t[k] = t[k - 1] + 2.0 * ds / max(vk + v[k], 1e-9)
        return v, e_J, t

    starts = np.arange(1, n - 1, 2)
    curves = {}

    def best_over(cruise_speeds, switch_speeds):
        best = (np.inf, 0.0, 0.0, 0.0)
        for v_cruise in cruise_speeds:
            v, e_J, t = traction(v_cruise)
            v0 = v[starts]
            d0 = np.interp(v0, vg, dist)
            ahead = s[None, :] - s[starts, None]  # metres coasted to each grid point
            vc = np.interp((d0[:, None] + ahead).ravel(), dist[::-1], vg[::-1]).reshape(ahead.shape)
            vc[(d0[:, None] + ahead) >= dist[0]] = -1.0  # coasted to a stop: never meets
            vc[ahead < 0] = np.inf  # before the coasting point
            for v_switch in switch_speeds:
                if v_switch not in curves:
                    curves[v_switch] = braking(v_switch)
                v_b, back, t_rest = curves[v_switch]
                meet = vc >= v_b[None, :]
                meet[ahead < 0] = False
                k = np.argmax(meet, axis=1)
                ok = meet[np.arange(len(starts)), k] & (k > 0)
                # the crossing between grid points k - 1 and k, linearly
                km = np.maximum(k - 1, 0)
                rows = np.arange(len(starts))
                g0 = vc[rows, km] - v_b[km]
                g1 = vc[rows, k] - v_b[k]
                w = np.where(
                    np.isfinite(g0) & (g1 > g0), np.clip(-g0 / np.where(g1 > g0, g1 - g0, 1.0), 0, 1), 1.0
                )
                v_meet = vc[rows, km] + w * (vc[rows, k] - vc[rows, km])
                v_meet = np.where(np.isfinite(v_meet), v_meet, vc[rows, k])
                gain = back[km] + w * (back[k] - back[km])
                rest = t_rest[km] + w * (t_rest[k] - t_rest[km])
                coast_s = np.interp(v_meet, vg, tcoast) - np.interp(v0, vg, tcoast)
                total = t[starts] + coast_s + rest
                net = e_J[starts] - gain
                good = ok & (total <= trip_time_s)
                if good.any():
                    j = int(np.flatnonzero(good)[np.argmin(net[good])])
                    if net[j] < best[0]:
                        best = (float(net[j]), float(v_cruise), float(s[starts[j]]), float(v_switch))
        return best

    with np.errstate(invalid="ignore"):  # inf - inf before the coasting points, masked
        coarse = best_over(np.linspace(15.0, limit_mps - 0.01, 11), np.arange(0.0, 12.1, 2.0))
        fine = best_over(
            [v for v in np.linspace(coarse[1] - 1.0, coarse[1] + 1.0, 9) if 10.0 <= v < limit_mps],
            [x for x in np.arange(coarse[3] - 1.5, coarse[3] + 1.6, 0.5) if x >= 0.0],
        )
    best = min(coarse, fine)
    return best[0] / eco.J_PER_KWH, best[1], best[2], best[3]


@pytest.fixture(scope="module")
def brute_force(level_line, minimum):
    return _brute_force(level_line, 1.2 * minimum.summary["minimum_time_s"])


def test_the_optimum_has_the_known_structure(level_line, optimum, brute_force):
    # full traction from the start, then coasting below the limit, then the regenerative
    # brake at its limit and, at the end, the friction brake with it (the brute force's
    # best strategy switches to the whole brake at a few m/s)
    frame = optimum.frame
    lim = level_line.train.limits
    f_max = lim.traction_force_max_N
    early = (frame["time_s"] > 4.0) & (frame["time_s"] < 8.0)  # after the current's rise (L / R = 1 s)
    assert frame.loc[early, "electric_force_N"].min() > 0.95 * f_max
    middle = (frame["position_m"] > 1000.0) & (frame["position_m"] < 2500.0)
    assert frame.loc[middle, "speed_mps"].max() < LIMIT_MPS - 1.0
    assert frame.loc[middle, "electric_force_N"].abs().max() < 0.01 * f_max  # coasting
    late = (frame["position_m"] > 2800.0) & (frame["speed_mps"] > 6.0)
    assert frame.loc[late, "electric_force_N"].max() < -0.9 * lim.regen_force_max_N
    assert frame.loc[late, "friction_brake_force_N"].max() < 0.01 * lim.regen_force_max_N
    _, _, coast_m, switch_mps = brute_force
    assert 2.0 <= switch_mps <= 8.0
    slow = (frame["position_m"] > 2900.0) & (frame["speed_mps"] < 2.0) & (frame["speed_mps"] > 0.5)
    assert frame.loc[slow, "friction_brake_force_N"].min() > 0.5 * lim.regen_force_max_N
    # coasting begins where the brute force's best strategy coasts, within two intervals
    coasting = frame.index[(frame["electric_force_N"].abs() < 0.01 * f_max) & (frame["position_m"] > 300.0)]
    assert frame.loc[coasting[0], "position_m"] == pytest.approx(coast_m, abs=100.0)


def test_the_optimum_matches_a_brute_force_search(optimum, brute_force):
    assert optimum.summary["energy_kWh"] == pytest.approx(brute_force[0], rel=5e-3)


def test_doubling_the_intervals_changes_the_energy_by_less_than_0_05_percent(level_line, minimum, optimum):
    assert optimum.summary["nlp_intervals"] >= 60
    finer = eco.solve_eco(
        level_line,
        # the first grid too (EcoSettings.refine_from_m), before the refinement by the defect
        eco.EcoSettings(interval_m=0.5 * LINE_M / SETTINGS.min_intervals, refine_from_m=None),
        trip_time_s=1.2 * minimum.summary["minimum_time_s"],
    )
    # the planned grids (before the refinement by the defect) double, the ends graded alike
    planned = [run.summary["refinement"][0]["intervals"] for run in (finer, optimum)]
    assert planned[0] >= 2 * planned[1] - 25
    assert finer.summary["energy_kWh"] == pytest.approx(optimum.summary["energy_kWh"], rel=5e-4)


SHORT_TRACK = "ttobench:CH_Stadelhofen_Altstetten"
TRAINS = ("CH_Stadler_FLIRT_TPF", "CH_Stadler_KISS_SBB", "CN_Beijing_Subway", "NL_Intercity_VIRM6")


def _cli_eco(tmp_path, route: str, train: str, *timing: str):
    from typer.testing import CliRunner

    from rail_ocp.cli import app

    return CliRunner().invoke(
        app, ["eco", "--route", route, "--train", train, *timing, "--quiet", "--out", str(tmp_path)]
    )


def test_the_command_runs_a_short_ttobench_track(tmp_path):
    import json

    result = _cli_eco(tmp_path, SHORT_TRACK, VIRM6, "--time-reserve", "10%")
    assert result.exit_code == 0, result.output
    summary = json.loads((tmp_path / "eco_summary.json").read_text())
    assert summary["trip_time_s"] <= 1.1 * summary["minimum_time_s"] * (1 + 1e-6)
    assert summary["energy_kWh"] > 0


@pytest.mark.parametrize("reserve", ["ten%", "-5%", "1001", "nan%"])
def test_a_bad_time_reserve_ends_in_one_line_naming_the_option(tmp_path, reserve):
    result = _cli_eco(tmp_path, SHORT_TRACK, VIRM6, "--time-reserve", reserve)
    assert result.exit_code == 1
    lines = [ln for ln in result.output.splitlines() if ln.startswith("error")]
    assert len(lines) == 1 and "--time-reserve" in lines[0], result.output
    assert not (tmp_path / "eco_summary.json").exists()


def test_a_trip_time_below_the_minimum_ends_in_one_line(tmp_path):
    result = _cli_eco(tmp_path, SHORT_TRACK, VIRM6, "--trip-time", "30")
    assert result.exit_code == 1
    lines = [ln for ln in result.output.splitlines() if ln.startswith("error")]
    assert len(lines) == 1 and "Ipopt did not converge" in lines[0]
    assert not (tmp_path / "eco_summary.json").exists()


# Every TTOBench track with every TTOBench train, round trip within 0.1 %: the slow test of
# tests/test_eco_tracks.py (the command itself on a short track above).


def test_an_interval_asked_for_is_the_first_grid_too():
    # --interval (the CLI, a sweep's "interval", eco-table) fixes the grid solved on first
    asked = eco.settings_with_interval(400.0)
    assert (asked.interval_m, asked.refine_from_m) == (400.0, None)
    assert eco.settings_with_interval(None) == eco.EcoSettings()
    assert eco.settings_with_interval(None).refine_from_m is not None
