"""Journeys as legs (rail_ocp.ocp.timetable): the shipped TTOBench journey and edge cases."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from rail_ocp.errors import SettingsError
from rail_ocp.ocp.timetable import departure_time_s, plan_legs
from rail_ocp.scenario.journey import load_journey
from rail_ocp.scenario.types import TimingPoint


@pytest.fixture(scope="module")
def journey():
    return load_journey("ttobench:CH_StGallen_Wil_Journey_01")


def test_the_shipped_journey_is_two_independent_legs(journey) -> None:
    legs = plan_legs(journey)
    assert len(legs) == 2
    first, second = legs
    # the file: 0 -> 12500 (480-540 s, >= 10 km/h) -> stop 15000 (arrive 620-680, depart
    # 800-840) -> 20000 (1200-1250 s) -> 29556.1 (1400-1450 s)
    assert first.start_m is None and first.finish_m == 15000.0
    assert first.arrival_window_s == (620.0, 680.0)
    assert [p.position_m for p in first.passing] == [12500.0]
    assert first.passing[0].time_window_s == (480.0, 540.0)
    assert first.passing[0].speed_mps[0] == pytest.approx(10 / 3.6)
    assert math.isinf(first.passing[0].speed_mps[1])
    assert second.start_m == 15000.0 and second.finish_m == pytest.approx(29556.1)
    assert second.departure_window_s == (800.0, 840.0)
    assert [p.position_m for p in second.passing] == [20000.0]
    assert not first.coupled and not second.coupled
    # arriving at its latest, the first leg lets the second depart at its earliest
    assert departure_time_s(second, 680.0) == 800.0


def test_a_minimum_dwell_that_reaches_past_the_departure_window_couples_the_legs(journey) -> None:
    legs = plan_legs(journey, min_dwell_s=150.0)  # 680 + 150 > 800
    assert legs[1].coupled
    assert departure_time_s(legs[1], 670.0) == 820.0
    with pytest.raises(SettingsError, match="cannot depart by 840 s"):
        departure_time_s(legs[1], 700.0)


def test_a_negative_dwell_is_refused(journey) -> None:
    with pytest.raises(SettingsError, match="minimum dwell"):
        plan_legs(journey, min_dwell_s=-1.0)


def test_an_arrival_before_the_departure_is_refused(journey) -> None:
    points = list(journey.timing_points)
    points[2] = TimingPoint(15000.0, 0.0, 0.0, 0.0, 0.0)  # arrive by 0 s
    broken = replace(journey, timing_points=tuple(points))
    with pytest.raises(SettingsError, match="leaves no time"):
        plan_legs(broken)
