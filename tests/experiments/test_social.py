"""Social metrics: HuNavSim's zones and minimum distance, time not moving, path irregularity."""

import numpy as np
import pytest

from testbed.experiments.social import (
    nearest_person_gap,
    path_irregularity,
    social_metrics,
    time_not_moving,
)


def test_zones_and_minimum_distance_known_answers():
    # The robot (radius 0.3) stands still; a person (radius 0.35) walks toward it and away.
    t = np.arange(6) * 1.0
    robot = np.zeros((6, 2))
    centre = np.array([5.0, 2.0, 1.5, 0.9, 2.0, 10.0])  # gaps 4.35, 1.35, 0.85, 0.25, 1.35, 9.35
    people = np.stack([centre, np.zeros(6)], axis=-1)[:, None, :]
    m = social_metrics(t, robot, people, np.array([0.35]), 0.3)
    assert m.min_person_distance_m == pytest.approx(0.25)
    assert m.intimate_time_s == pytest.approx(1.0)
    assert m.personal_time_s == pytest.approx(1.0)
    assert m.social_time_s == pytest.approx(2.0)  # the last step counts for no time


def test_nobody_no_social_metrics_and_absent_people_are_skipped():
    t = np.arange(3) * 0.1
    robot = np.zeros((3, 2))
    assert (
        social_metrics(t, robot, np.zeros((3, 0, 2)), np.zeros(0), 0.3).min_person_distance_m
        is None
    )
    people = np.array([[[np.nan, np.nan], [2.0, 0.0]]] * 3)
    gap = nearest_person_gap(robot, people, np.array([0.35, 0.35]), 0.3)
    np.testing.assert_allclose(gap, 2.0 - 0.65)


def test_time_not_moving_and_path_irregularity():
    t = np.arange(5) * 0.1
    poses = np.array([[0, 0, 0], [0, 0, 0], [0.1, 0, 0], [0.2, 0, 0], [0.2, 0, 0.001]], float)
    assert time_not_moving(t, poses) == pytest.approx(0.2)  # two still steps (one turns 0.01 rad/s)
    straight = np.column_stack([np.linspace(0, 5, 6), np.zeros(6), np.zeros(6)])
    assert path_irregularity(straight) == 0.0
    facing_away = straight.copy()
    facing_away[:, 2] = np.pi / 2
    assert path_irregularity(facing_away) == pytest.approx(np.pi / 2)
