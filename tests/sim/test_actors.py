"""People and forklifts: the social-force crowd's known answers, placement and bad input."""

import numpy as np
import pytest
from helpers import disc_clearance, open_world, room_walls

from testbed.sim.actor_config import ActorsSpec
from testbed.sim.actors import Crowd
from worlds.errors import InputError
from worlds.grid import OccupancyGrid
from worlds.world import Box, World

DT_S = 0.1
FAR = np.array([1e3, 1e3])  # a robot out of everybody's way
STILL = np.zeros(2)


def _crowd(world, seed=0, **spec):
    grid = OccupancyGrid.from_world(world, 0.05)
    return Crowd(ActorsSpec(**spec), world, grid, seed=seed)


def _walk(crowd, seconds, robot_xy=FAR):
    frames = [crowd.reset(robot_xy)]
    for _ in range(round(seconds / DT_S)):
        frames.append(crowd.step(DT_S, robot_xy, STILL))
    return np.array([f.people_xy for f in frames])


def _room(width=20.0, height=10.0):
    return World("room", (0.0, 0.0, width, height), obstacles=room_walls(width, height))


def test_lone_person_reaches_its_goal_at_its_desired_speed():
    world = open_world(30.0, 10.0)
    crowd = _crowd(
        world, people=1, paths=(((2.0, 5.0), (22.0, 5.0)),), speed_std_mps=0.0, start_at="first"
    )
    xy = _walk(crowd, 18.0)[:, 0]
    v0 = 1.34
    gap = np.hypot(*(xy - [22.0, 5.0]).T)
    radius = crowd.spec.social_force.waypoint_radius_m
    arrived = np.flatnonzero(gap < radius)[0] * DT_S
    # From rest, v = v0 (1 - exp(-t / tau)): the walk lags a constant walk at v0 by tau.
    tau = crowd.spec.social_force.relaxation_time_s / crowd.spec.social_force.force_desired
    assert arrived == pytest.approx((20.0 - radius) / v0 + tau, abs=2 * DT_S)
    cruise = np.hypot(*np.diff(xy[30:140], axis=0).T) / DT_S  # 3 s to 14 s: full speed
    assert np.all(np.abs(cruise - v0) < 0.01 * v0)
    assert np.all(np.abs(xy[: int(arrived / DT_S), 1] - 5.0) < 1e-9)  # straight at it


def test_two_people_walking_head_on_pass_without_overlapping():
    world = open_world(30.0, 10.0)
    ways = (((2.0, 5.0), (18.0, 5.0)), ((18.0, 5.1), (2.0, 5.1)))
    crowd = _crowd(world, people=2, paths=ways, speed_std_mps=0.0, start_at="first")
    xy = _walk(crowd, 14.0)
    apart = np.hypot(*(xy[:, 0] - xy[:, 1]).T)
    assert apart.min() >= 2 * crowd.spec.radius_m
    # They passed each other: each ends past the other's start side.
    assert xy[-1, 0, 0] > 15.0 and xy[-1, 1, 0] < 5.0


def test_people_keep_at_least_their_radius_from_the_walls():
    # Ten people walking both ways down a 2.4 m corridor, one way 0.4 m from a wall.
    world = _room(20.0, 2.8)
    ways = (((1.0, 0.6), (19.0, 0.6)), ((19.0, 1.4), (1.0, 1.4)), ((1.0, 2.2), (19.0, 2.2)))
    crowd = _crowd(world, people=10, paths=ways, seed=3)
    xy = _walk(crowd, 30.0)
    clearance = disc_clearance(world, xy.reshape(-1, 2), crowd.spec.radius_m)
    assert clearance.min() >= 0.0
    assert np.ptp(xy[:, :, 0], axis=0).min() > 2.0  # they did walk


def test_same_seed_same_tracks_and_another_seed_others():
    world = _room()
    spec = {"people": 8, "paths": (((1.0, 5.0), (19.0, 5.0)), ((10.0, 1.0), (10.0, 9.0)))}
    a = _walk(_crowd(world, seed=5, **spec), 5.0)
    b = _walk(_crowd(world, seed=5, **spec), 5.0)
    c = _walk(_crowd(world, seed=6, **spec), 5.0)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


def test_density_sets_the_count_from_the_free_area():
    world = _room()
    crowd = _crowd(world, density_per_m2=0.05, paths=(((1.0, 5.0), (19.0, 5.0)),))
    free_m2 = crowd.grid.free.sum() * 0.05**2
    assert crowd.n_people == round(0.05 * free_m2)
    assert len(crowd.reset(FAR).people_xy) == crowd.n_people


def test_people_are_never_placed_in_an_obstacle_or_near_the_robot():
    world = World(
        "shelves",
        (0.0, 0.0, 20.0, 10.0),
        obstacles=(*room_walls(20.0, 10.0), Box(10.0, 5.0, 0.0, 12.0, 1.0, "shelf")),
    )
    crowd = _crowd(world, people=30, paths=(((2.0, 2.0), (4.0, 2.0)),))
    with pytest.raises(InputError, match=r"actors\.people.*could not place 30"):
        crowd.reset(FAR)
    robot = np.array([3.0, 2.0])
    crowd = _crowd(world, people=30, paths=(((1.0, 2.0), (19.0, 2.0)), ((1.0, 8.0), (19.0, 8.0))))
    frame = crowd.reset(robot)
    assert disc_clearance(world, frame.people_xy, 0.35).min() >= 0.0
    assert np.hypot(*(frame.people_xy - robot).T).min() >= crowd.spec.start_clearance_m


def test_a_route_through_a_wall_is_refused_naming_the_field():
    world = World(
        "shelf", (0.0, 0.0, 20.0, 10.0), obstacles=(Box(10.0, 5.0, 0.0, 2.0, 6.0, "shelf"),)
    )
    with pytest.raises(InputError, match=r"actors\.paths\.1.*through an obstacle"):
        _crowd(world, people=1, paths=(((1.0, 1.0), (19.0, 1.0)), ((1.0, 5.0), (19.0, 5.0))))
    with pytest.raises(InputError, match=r"actors\.routes"):
        _crowd(world, people=1, routes=("nowhere",))
    with pytest.raises(InputError, match="outside the world"):
        _crowd(world, people=1, paths=(((1.0, 1.0), (25.0, 1.0)),))


def test_a_group_walks_together():
    world = open_world(40.0, 12.0)
    crowd = _crowd(
        world, people=4, group_size=4, paths=(((2.0, 6.0), (38.0, 6.0)),), start_at="first"
    )
    xy = _walk(crowd, 20.0)
    spread = np.hypot(*(xy - xy.mean(axis=1, keepdims=True)).transpose(2, 0, 1))
    assert spread.max() < 2.0
    assert xy[-1, :, 0].min() > 20.0


def test_forklifts_follow_their_way_at_their_speed_and_turn_at_its_end():
    world = open_world(30.0, 10.0)
    crowd = _crowd(world, forklifts=1, forklift_speed_mps=1.5, paths=(((2.0, 5.0), (22.0, 5.0)),))
    boxes = [crowd.reset(FAR).forklifts[0]]
    for _ in range(200):
        boxes.append(crowd.step(DT_S, FAR, STILL).forklifts[0])
    boxes = np.array(boxes)
    step = np.hypot(*np.diff(boxes[:, :2], axis=0).T)
    straight = np.abs(np.diff(boxes[:, 2])) < 1e-12  # not at a turn
    assert np.allclose(step[straight], 1.5 * DT_S)
    assert np.all(np.abs(boxes[:, 1] - 5.0) < 1e-12)
    assert boxes[:, 0].min() >= 2.0 - 1e-9 and boxes[:, 0].max() <= 22.0 + 1e-9
    assert {round(abs(y), 6) for y in boxes[:, 2]} == {0.0, round(np.pi, 6)}


def test_respawn_sends_a_person_from_the_sink_back_to_the_source():
    world = open_world(30.0, 10.0)
    crowd = _crowd(
        world,
        people=1,
        paths=(((2.0, 5.0), (8.0, 5.0)),),
        at_end="respawn",
        start_at="first",
        start_clearance_m=0.0,
    )
    x = _walk(crowd, 12.0)[:, 0, 0]
    jumps = np.flatnonzero(np.diff(x) < -1.0)
    assert len(jumps) >= 2  # sink to source, twice in 12 s of a 6 m way
    assert np.all(np.abs(x[jumps + 1] - 2.0) < 0.05) and np.all(x[jumps] > 7.4)
    assert x.max() < 8.0


def test_people_who_see_the_robot_give_it_more_room():
    world = open_world(30.0, 10.0)
    robot = np.array([15.0, 5.0])
    gaps = {}
    for sees in (True, False):
        crowd = _crowd(
            world,
            people=1,
            paths=(((2.0, 5.05), (28.0, 5.05)),),
            speed_std_mps=0.0,
            start_at="first",
            see_robot=sees,
            start_clearance_m=0.0,
        )
        xy = _walk(crowd, 20.0, robot_xy=robot)[:, 0]
        gaps[sees] = np.hypot(*(xy - robot).T).min()
    assert gaps[True] > gaps[False] + 0.2
    assert gaps[False] >= crowd.spec.radius_m - 1e-9  # kept off the robot's disc even so
