"""Actors in the simulator: both lidars see them, the map does not, the robot hits them."""

import numpy as np
import pytest
from helpers import exact_ranges, random_free_poses, room_walls

from testbed.control.pure_pursuit import PurePursuit
from testbed.loop import ClosedLoop, follow_path
from testbed.sim.actor_config import ActorsSpec
from testbed.sim.actors import Crowd
from testbed.sim.records import ActorFrame
from testbed.sim.simulator import Simulator
from worlds import LidarSpec, OccupancyGrid
from worlds.catalog import resolve_world
from worlds.world import World

EXACT = {"range_noise_std_m": 0.0, "min_range_m": 0.0}
PERSON_R = 0.35


class StandingPeople:
    """Actors that stay where they are told (the :class:`~testbed.sim.actors.Actors`
    protocol, as a replayed track would implement it)."""

    def __init__(self, people_xy):
        xy = np.asarray(people_xy, dtype=float).reshape(-1, 2)
        self.frame = ActorFrame(xy, np.zeros_like(xy), np.full(len(xy), PERSON_R), np.zeros((0, 5)))

    def reset(self, robot_xy, seed=None):
        return self.frame

    def step(self, dt_s, robot_xy, robot_vel):
        return self.frame


def _room():
    return World("room", (0.0, 0.0, 10.0, 10.0), obstacles=room_walls(10.0, 10.0))


@pytest.mark.parametrize("backend", ["grid", "pybullet"])
def test_a_person_between_lidar_and_wall_shortens_exactly_the_beams_it_covers(backend):
    world = _room()
    lidar = LidarSpec(beams=720, backend=backend, **EXACT)
    pose = np.array([2.0, 5.0, 0.0])
    centre_m = 4.0  # the person stands 4 m ahead, the wall 7.8 m
    with Simulator(world, lidar, actors=StandingPeople([[2.0 + centre_m, 5.0]])) as sim:
        sim.reset(pose)
        ranges = sim.scan().ranges_m
        static = sim.expected_ranges(pose)[0]
    a = lidar.angles()
    lateral = centre_m * np.sin(a)
    covered = (np.abs(lateral) < PERSON_R) & (np.cos(a) > 0)
    person = centre_m * np.cos(a) - np.sqrt(np.clip(PERSON_R**2 - lateral**2, 0.0, None))
    tol = 1e-9 if backend == "grid" else 5e-3  # analytic circle; Bullet's convex cast
    near_edge = np.abs(np.abs(lateral) - PERSON_R) < 2e-3  # grazing beams may go either way
    step_deg = 360.0 / lidar.beams
    assert covered.sum() == 1 + 2 * int(np.degrees(np.arcsin(PERSON_R / centre_m)) / step_deg)
    assert np.all(np.abs(ranges[covered & ~near_edge] - person[covered & ~near_edge]) < tol)
    assert np.array_equal(ranges[~covered & ~near_edge], static[~covered & ~near_edge])
    # The wall behind is where the exact reference puts it, on the beams the person leaves.
    wall = exact_ranges(world, pose[None, :], a, lidar.max_range_m)[0]
    assert np.abs(static[~covered] - wall[~covered]).max() < 0.1
    assert np.all(person[covered] < wall[covered] - 3.0)


def test_both_backends_see_a_crowd_alike():
    world = resolve_world("warehouse")
    grid = OccupancyGrid.from_world(world, 0.05)
    poses = random_free_poses(grid, 12, np.random.default_rng(0))
    spec = ActorsSpec(people=40, forklifts=3)
    scans = {}
    for backend in ("pybullet", "grid"):
        lidar = LidarSpec(beams=180, backend=backend, **EXACT)
        crowd = Crowd(spec, world, grid, seed=1)
        rows = []
        with Simulator(world, lidar, actors=crowd) as sim:
            for pose in poses:
                sim.reset(pose)
                rows.append(sim.scan().ranges_m)
        scans[backend] = np.array(rows)
    bullet, grid_ranges = scans["pybullet"], scans["grid"]
    # The existing agreement bounds (tests/sim/test_lidar_agreement.py).
    assert np.mean(np.isfinite(bullet) == np.isfinite(grid_ranges)) > 0.99
    both = np.isfinite(bullet) & np.isfinite(grid_ranges)
    diff = np.abs(bullet[both] - grid_ranges[both])
    assert np.median(diff) <= 0.05
    assert np.percentile(diff, 95) <= 0.15


@pytest.mark.parametrize("backend", ["grid", "pybullet"])
def test_the_map_stays_static(backend):
    world = _room()
    lidar = LidarSpec(beams=90, backend=backend, **EXACT)
    pose = np.array([2.0, 5.0, 0.0])
    with Simulator(world, lidar) as sim:
        sim.reset(pose)
        without = sim.expected_ranges(pose)
    with Simulator(world, lidar, actors=StandingPeople([[4.0, 5.0]])) as sim:
        sim.reset(pose)
        assert np.array_equal(sim.expected_ranges(pose), without)
        assert not sim.in_collision(np.array([[4.0, 5.0, 0.0]]))[0]
        ahead = np.argmin(np.abs(lidar.angles()))
        assert sim.scan().ranges_m[ahead] == pytest.approx(2.0 - PERSON_R)
        assert without[0, ahead] == pytest.approx(7.8, abs=0.05)


def test_the_robot_stops_at_a_person_and_the_run_ends_collided_person():
    world = _room()
    lidar = LidarSpec(beams=90, backend="grid")
    with Simulator(world, lidar, actors=StandingPeople([[5.0, 5.0]])) as sim:
        loop = ClosedLoop(sim, 0.1)
        first = loop.reset([2.0, 5.0, 0.0], np.zeros((3, 3)))
        follower = PurePursuit(np.array([[2.0, 5.0], [8.0, 5.0]]))
        outcome = follow_path(loop, follower, first, max_steps=200)
        step = loop.step(0.5, 0.0)
        assert outcome == "collided_person"
        assert step.collided and step.contact == "person"
        # Stopped at contact: discs within one step of touching, never overlapping.
        gap = 5.0 - sim.pose[0] - PERSON_R - sim.robot.radius_m
        assert 0.0 <= gap <= 0.5 * 0.1 + 1e-9
        assert step.actors is not None and np.array_equal(step.actors.people_xy, [[5.0, 5.0]])


def test_a_forklift_runs_into_a_standing_robot():
    world = World("hall", (0.0, 0.0, 20.0, 10.0), obstacles=room_walls(20.0, 10.0))
    spec = ActorsSpec(forklifts=1, paths=(((2.0, 5.0), (18.0, 5.0)),), start_clearance_m=0.0)
    crowd = Crowd(spec, world, OccupancyGrid.from_world(world, 0.05), seed=0)
    with Simulator(world, LidarSpec(beams=8, backend="grid"), actors=crowd) as sim:
        sim.reset([10.0, 5.0, 0.0])
        hits = [sim.step(0.0, 0.0, 0.1) for _ in range(200)]
    # It drives through where the robot stands, yielding to nobody: a collision each pass.
    assert any(h.collided and h.contact == "forklift" for h in hits)
    assert all(np.array_equal(h.pose_true, [10.0, 5.0, 0.0]) for h in hits)


class WalkingPerson:
    """One person walking west at 1 m/s from ``x0``, heeding nobody (as a replayed one)."""

    def __init__(self, x0, y=5.0):
        self.x0, self.y, self.t = x0, y, 0.0

    def _frame(self):
        xy = np.array([[self.x0 - self.t, self.y]])
        return ActorFrame(xy, np.array([[-1.0, 0.0]]), np.full(1, PERSON_R), np.zeros((0, 5)))

    def reset(self, robot_xy, seed=None):
        self.t = 0.0
        self.frame = self._frame()
        return self.frame

    def step(self, dt_s, robot_xy, robot_vel):
        self.t += dt_s
        self.frame = self._frame()
        return self.frame


def test_a_person_walking_into_a_standing_robot_is_a_person_on_robot_contact():
    world = _room()
    with Simulator(world, LidarSpec(beams=8, backend="grid"), actors=WalkingPerson(8.0)) as sim:
        sim.reset([5.0, 5.0, 0.0])
        steps = [sim.step(0.0, 0.0, 0.1) for _ in range(40)]
        radius = sim.robot.radius_m
    contact = [s.contact for s in steps]
    # Discs apart after step k: 3 - 0.1 (k + 1) - both radii, shrinking until the centres
    # meet at 3 s; a contact where that is below HuNavSim's 0.02 m.
    gap = 3.0 - 0.1 * (np.arange(40) + 1) - PERSON_R - radius
    want = (gap < 0.02) & (np.arange(40) < 30)
    assert np.array_equal(np.array(contact) == "person_on_robot", want) and want.sum() > 3
    assert not any(s.collided for s in steps)  # counted, not the robot's collision
    assert all(np.array_equal(s.pose_true, [5.0, 5.0, 0.0]) for s in steps)


def test_a_robot_a_person_stands_on_may_drive_away_but_not_further_in():
    world = _room()
    lidar = LidarSpec(beams=8, backend="grid")
    with Simulator(world, lidar, actors=StandingPeople([[5.3, 5.0]])) as sim:
        sim.reset([5.0, 5.0, 0.0])  # the person 0.3 m ahead: the discs overlap
        into = sim.step(0.5, 0.0, 0.1)
        away = sim.step(-0.5, 0.0, 0.1)
    assert into.collided and into.contact == "person"
    assert np.array_equal(into.pose_true, [5.0, 5.0, 0.0])
    assert not away.collided and away.pose_true[0] == pytest.approx(4.95, abs=1e-12)
