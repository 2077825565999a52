"""The PyBullet simulator: determinism, isolation, known ranges, collisions, odometry."""

import math

import numpy as np
import pybullet as p
import pytest
from helpers import (
    box_world,
    building_grid,
    disc_clearance,
    exact_ranges,
    free_poses,
    open_world,
    scattered_world,
)

import testbed.sim.simulator as simulator_module
from testbed.sim.clearance import CLEARANCE_MARGIN_M, box_clearances
from testbed.sim.simulator import (
    OdometryNoise,
    RobotSpec,
    Simulator,
    SimulatorClosedError,
    apply_increment,
    arc_increment,
)
from worlds import InputError, LidarSpec
from worlds.catalog import resolve_world

# Exact lidar with no noise, for known answers.
EXACT_LIDAR = LidarSpec(beams=360, max_range_m=12.0, range_noise_std_m=0.0)
# Range agreement with exact geometry; Bullet's triangle ray test is exact to rounding.
RANGE_TOL_M = 1e-6
# The brief's known-answer bound.
KNOWN_ANSWER_TOL_M = 1e-3


@pytest.fixture
def sim():
    with Simulator(box_world(), lidar=EXACT_LIDAR, seed=0) as s:
        yield s


def _drive(sim: Simulator, commands) -> tuple[list, list, list]:
    scans, odoms, collided = [], [], []
    for v, w in commands:
        r = sim.step(v, w, 0.1)
        scans.append(sim.scan().ranges_m)
        odoms.append(r.odom_pose)
        collided.append(r.collided)
    return scans, odoms, collided


COMMANDS = [(0.5, 0.0)] * 5 + [(0.3, 0.8)] * 5 + [(-0.2, -0.5)] * 5 + [(0.0, 1.0)] * 3


# ------------------------------------------------------------------------ determinism


def test_same_seed_gives_bit_identical_scans_and_odometry():
    # Dropouts (nan) and a short range (inf) put both kinds of invalid beam in the scans.
    lidar = LidarSpec(max_range_m=5.0, range_noise_std_m=0.02, dropout_prob=0.1)
    runs = []
    for seed in (7, 7, 8):
        with Simulator(box_world(), lidar=lidar, seed=seed) as s:
            s.reset(s.world.waypoints["start"].as_array())
            runs.append(_drive(s, COMMANDS))
    (scans_a, odom_a, _), (scans_b, odom_b, _), (scans_c, odom_c, _) = runs
    assert np.isnan(scans_a).any() and np.isinf(scans_a).any()
    np.testing.assert_array_equal(scans_a, scans_b)
    np.testing.assert_array_equal(odom_a, odom_b)
    assert not np.array_equal(np.nan_to_num(scans_a), np.nan_to_num(scans_c))
    assert not np.array_equal(odom_a, odom_c)


def test_reset_with_seed_restarts_the_noise_streams():
    with Simulator(box_world(), seed=3) as s:
        start = s.world.waypoints["start"].as_array()
        s.reset(start, seed=11)
        first = _drive(s, COMMANDS[:4])
        s.reset(start, seed=11)
        again = _drive(s, COMMANDS[:4])
    np.testing.assert_array_equal(first[0], again[0])
    np.testing.assert_array_equal(first[1], again[1])


def test_thread_count_does_not_change_ranges(sim):
    poses = free_poses(sim.world, 50, 0.3, np.random.default_rng(0))
    np.testing.assert_array_equal(
        sim.expected_ranges(poses, num_threads=1), sim.expected_ranges(poses, num_threads=0)
    )


# ------------------------------------------------------------------- isolation, life


def test_two_simulators_do_not_interfere():
    with (
        Simulator(box_world(), lidar=EXACT_LIDAR) as a,
        Simulator(open_world(), lidar=EXACT_LIDAR) as b,
    ):
        assert a.client_id != b.client_id
        a.reset([5.0, 4.0, 0.0])
        b.reset([5.0, 4.0, 0.0])
        scan_a, scan_b = a.scan().ranges_m, b.scan().ranges_m
        assert np.isfinite(scan_a).all() and np.isinf(scan_b).all()
        for _ in range(5):
            a.step(0.5, 0.3, 0.2)
        np.testing.assert_array_equal(b.scan().ranges_m, scan_b)
        np.testing.assert_array_equal(b.pose, [5.0, 4.0, 0.0])


def test_close_releases_the_client_and_is_idempotent():
    world = box_world()
    ids = []
    for _ in range(50):
        s = Simulator(world)
        ids.append(s.client_id)
        s.close()
        s.close()
        assert s.closed
    assert not any(p.isConnected(physicsClientId=cid) for cid in ids)


def test_a_closed_simulator_raises():
    with Simulator(box_world()) as s:
        s.reset([1.0, 4.0, 0.0])
    with pytest.raises(SimulatorClosedError):
        s.scan()
    with pytest.raises(SimulatorClosedError):
        s.step(0.1, 0.0, 0.1)
    with pytest.raises(SimulatorClosedError):
        s.expected_ranges([[1.0, 4.0, 0.0]])


def test_step_before_reset_raises():
    with Simulator(box_world()) as s, pytest.raises(RuntimeError, match="reset"):
        s.step(0.1, 0.0, 0.1)


# ------------------------------------------------------------------------ known ranges


def test_range_straight_ahead_to_a_wall_is_the_geometric_distance(sim):
    # Beam 180 of a 360-beam full circle points along the heading.
    assert sim.lidar.angles()[180] == 0.0
    ranges = sim.expected_ranges([[2.0, 4.0, 0.0], [6.5, 4.0, np.pi], [5.0, 4.0, -np.pi / 2]])
    assert ranges[0, 180] == pytest.approx(9.8 - 2.0, abs=KNOWN_ANSWER_TOL_M)
    assert ranges[1, 180] == pytest.approx(6.5 - 0.2, abs=KNOWN_ANSWER_TOL_M)
    assert ranges[2, 180] == pytest.approx(4.0 - 0.2, abs=KNOWN_ANSWER_TOL_M)


def test_range_to_a_rotated_box_corner(sim):
    # The pallet at (7, 2) is a diamond; its top vertex is at y = 2 + sqrt(0.5).
    ranges = sim.expected_ranges([[7.0, 4.0, -np.pi / 2]])
    assert ranges[0, 180] == pytest.approx(2.0 - math.sqrt(0.5), abs=KNOWN_ANSWER_TOL_M)


def test_beam_without_an_obstacle_in_range_is_inf():
    short = LidarSpec(beams=4, max_range_m=3.0, range_noise_std_m=0.0)
    with Simulator(box_world(), lidar=short) as s:
        # From (8, 4) facing east: west wall 7.8 m, south and north walls 3.8 m, east 1.8 m.
        s.reset([8.0, 4.0, 0.0])
        ranges = s.scan().ranges_m  # beams: behind, right, ahead, left
    assert np.isinf(ranges[[0, 1, 3]]).all()
    assert ranges[2] == pytest.approx(1.8, abs=KNOWN_ANSWER_TOL_M)


def test_ranges_match_exact_geometry_over_many_poses(sim):
    poses = free_poses(sim.world, 100, sim.robot.radius_m, np.random.default_rng(1))
    got = sim.expected_ranges(poses)
    ref = exact_ranges(sim.world, poses, sim.lidar.angles(), sim.lidar.max_range_m)
    assert got.shape == (100, 360)
    same = (np.isinf(got) & np.isinf(ref)) | (np.abs(got - ref) <= RANGE_TOL_M)
    # Beams that graze a corner within Bullet's edge tolerance (~0.3 mm) may disagree.
    assert same.mean() > 0.999


def test_rays_ignore_the_robot_body(sim):
    sim.reset([5.0, 4.0, 0.0])
    # A pose 1 m west of the robot, looking east through it at the east wall.
    ranges = sim.expected_ranges([[4.0, 4.0, 0.0]])
    assert ranges[0, 180] == pytest.approx(9.8 - 4.0, abs=KNOWN_ANSWER_TOL_M)


def test_scan_is_noisy_expected_ranges_at_the_true_pose():
    lidar = LidarSpec(range_noise_std_m=0.01)
    with Simulator(box_world(), lidar=lidar, seed=2) as s:
        s.reset([2.0, 4.0, 0.3])
        scan = s.scan(stamp_s=1.5)
        expected = s.expected_ranges(s.pose)[0]
    assert scan.stamp_s == 1.5
    np.testing.assert_array_equal(scan.pose_world, [2.0, 4.0, 0.3])
    np.testing.assert_array_equal(scan.angles_rad, lidar.angles())
    err = scan.ranges_m - expected
    assert np.abs(err).max() < 6 * 0.01
    assert 0.005 < np.std(err) < 0.015


def test_a_pose_inside_an_obstacle_sees_zero_everywhere(sim):
    ranges = sim.expected_ranges([[3.0, 2.0, 0.0], [2.0, 4.0, 0.0]])
    np.testing.assert_array_equal(ranges[0], 0.0)
    assert (ranges[1] > 0.0).all()


def test_lidar_above_the_walls_is_rejected():
    with pytest.raises(InputError, match="lidar_height_m"):
        Simulator(box_world(), robot=RobotSpec(lidar_height_m=2.5))


# -------------------------------------------------------------------------- collisions


def test_driving_into_a_wall_stops_the_robot(sim):
    start = np.array([9.0, 4.0, 0.0])  # 0.8 m from the east wall, radius 0.25
    sim.reset(start)
    result = sim.step(1.0, 0.0, 1.0)
    assert result.collided
    np.testing.assert_array_equal(result.pose_true, start)
    np.testing.assert_array_equal(sim.pose, start)
    np.testing.assert_array_equal(result.odom_pose, start)
    ok = sim.step(0.5, 0.0, 1.0)  # ends 0.05 m short of the wall
    assert not ok.collided
    np.testing.assert_allclose(ok.pose_true, [9.5, 4.0, 0.0], atol=1e-12)
    position, _ = p.getBasePositionAndOrientation(sim._robot_id, physicsClientId=sim.client_id)
    assert position[:2] == pytest.approx((9.5, 4.0))


def test_a_long_step_cannot_jump_over_an_obstacle(sim):
    sim.reset([3.0, 1.0, np.pi / 2])  # south of the 0.6 m deep shelf at (3, 2)
    result = sim.step(2.0, 0.0, 1.0)  # would end at (3, 3), beyond the shelf
    assert result.collided
    np.testing.assert_array_equal(sim.pose, [3.0, 1.0, np.pi / 2])


def test_reset_into_an_obstacle_or_with_nan_raises(sim):
    with pytest.raises(InputError, match="overlaps"):
        sim.reset([3.0, 2.0, 0.0])  # inside the shelf
    with pytest.raises(InputError, match="overlaps"):
        sim.reset([3.0, 2.5, 0.0])  # disc reaches 0.05 m into the shelf's face at y=2.3
    with pytest.raises(InputError, match="NaN"):
        sim.reset([np.nan, 4.0, 0.0])
    with pytest.raises(InputError, match="outside the bounds"):
        sim.reset([12.0, 4.0, 0.0])
    sim.reset([3.0, 2.6, 0.0])  # 0.05 m of clearance


def test_teleport_moves_the_robot_but_not_its_odometry(sim):
    sim.reset([1.0, 4.0, 0.0])
    sim.step(0.5, 0.0, 0.2)
    odom = sim.odom_pose
    np.testing.assert_array_equal(sim.teleport([7.0, 5.0, 2.5]), [7.0, 5.0, 2.5])
    np.testing.assert_array_equal(sim.odom_pose, odom)
    assert sim.scan().pose_world.tolist() == [7.0, 5.0, 2.5]
    with pytest.raises(InputError, match="overlaps"):
        sim.teleport([3.0, 2.0, 0.0])
    np.testing.assert_array_equal(sim.pose, [7.0, 5.0, 2.5])  # a refused kidnap moves nothing


def test_in_collision_matches_exact_disc_box_distance(sim):
    rng = np.random.default_rng(4)
    xy = rng.uniform([0.0, 0.0], [10.0, 8.0], (3000, 2))
    poses = np.column_stack([xy, rng.uniform(-np.pi, np.pi, len(xy))])
    clearance = disc_clearance(sim.world, xy, sim.robot.radius_m)
    got = sim.in_collision(poses)
    decided = np.abs(clearance) > 1e-6
    np.testing.assert_array_equal(got[decided], clearance[decided] < 0.0)
    assert 0.1 < got.mean() < 0.9


def test_touching_at_a_box_corner_is_exact(sim):
    # Bullet's default margin would round the column's corner (2.2, 6.2) by ~1.7 cm.
    corner = np.array([2.2, 6.2])
    diagonal = np.array([1.0, 1.0]) / math.sqrt(2.0)
    r = sim.robot.radius_m
    gaps = np.array([-1e-4, 1e-4])
    poses = np.column_stack([corner + (r + gaps)[:, None] * diagonal, np.zeros(2)])
    np.testing.assert_array_equal(sim.in_collision(poses), [True, False])


def test_box_clearance_is_the_exact_distance_to_the_nearest_box():
    world = scattered_world(n_boxes=30, seed=3)
    rng = np.random.default_rng(0)
    xy = rng.uniform([0.0, 0.0], [40.0, 30.0], (5000, 2))
    with Simulator(world, lidar=EXACT_LIDAR) as s:
        clearance = box_clearances(xy, s._frames)
    exact = disc_clearance(world, xy, 0.0)
    np.testing.assert_allclose(clearance, np.maximum(exact, 0.0), rtol=0.0, atol=1e-12)


def test_bullet_finds_no_contact_wherever_the_clearance_skips_it():
    # The skip is only sound if Bullet says "clear" for every disc the exact distance proves
    # clear by the margin: ask Bullet about discs just beyond it, around rotated boxes.
    world = scattered_world(n_boxes=30, seed=3)
    rng = np.random.default_rng(1)
    with Simulator(world, lidar=EXACT_LIDAR) as s:
        r = s.robot.radius_m
        xy = rng.uniform([0.0, 0.0], [40.0, 30.0], (40000, 2))
        gap = disc_clearance(world, xy, r)
        skipped = xy[(gap > CLEARANCE_MARGIN_M) & (gap < CLEARANCE_MARGIN_M + 0.02)]
        assert len(skipped) > 200
        z = s.robot.height_m / 2.0
        for x, y in skipped:
            for body in s._solid_ids:
                points = p.getClosestPoints(
                    bodyA=-1,
                    bodyB=int(body),
                    distance=0.0,
                    collisionShapeA=s._robot_shape,
                    collisionShapePositionA=[float(x), float(y), z],
                    physicsClientId=s._cid,
                )
                assert all(pt[8] >= 0.0 for pt in points), (x, y)


def test_skipping_bullet_where_clear_changes_no_step_scan_or_collision(monkeypatch):
    # The same drive with Bullet asked about every broadphase pair (the clearance made 0).
    def drive(world):
        with Simulator(world, lidar=LidarSpec(beams=30, max_range_m=12.0), seed=6) as s:
            s.reset([5.0, 4.0, 0.3])
            g = np.random.default_rng(2)
            out = []
            for _ in range(400):
                step = s.step(g.uniform(-1.5, 2.5), g.uniform(-2.0, 2.0), 0.2)
                out.append(np.concatenate([step.pose_true, step.odom_pose, [step.collided]]))
                out.append(s.scan().ranges_m)
            xy = g.uniform([0.0, 0.0], [10.0, 8.0], (3000, 2))
            out.append(s.in_collision(np.column_stack([xy, np.zeros(len(xy))])))
            return out

    world = box_world()
    fast = drive(world)
    assert sum(row[-1] for row in fast[:-1:2]) > 20  # the drive collides, often
    monkeypatch.setattr(simulator_module, "box_clearance", lambda x, y, frames: 0.0)
    monkeypatch.setattr(simulator_module, "box_clearances", lambda xy, frames: np.zeros(len(xy)))
    for a, b in zip(fast, drive(world), strict=True):
        np.testing.assert_array_equal(a, b)


# ---------------------------------------------------------------------------- odometry


def test_arc_increment_is_the_exact_unicycle():
    v, w, dt = 0.7, 0.9, 1.3
    x, y, yaw = apply_increment((1.0, 2.0, 0.4), *arc_increment(v, w, dt))
    assert x == pytest.approx(1.0 + v / w * (math.sin(0.4 + w * dt) - math.sin(0.4)))
    assert y == pytest.approx(2.0 - v / w * (math.cos(0.4 + w * dt) - math.cos(0.4)))
    assert yaw == pytest.approx(0.4 + w * dt)
    # Straight, reversing and turning on the spot.
    assert apply_increment((0.0, 0.0, 0.0), *arc_increment(1.0, 0.0, 2.0)) == (2.0, 0.0, 0.0)
    x, y, yaw = apply_increment((0.0, 0.0, 0.0), *arc_increment(-1.0, 0.0, 2.0))
    assert (x, y, yaw) == pytest.approx((-2.0, 0.0, 0.0), abs=1e-12)
    assert apply_increment((0.0, 0.0, 0.0), *arc_increment(0.0, 1.0, 1.0)) == (0.0, 0.0, 1.0)


def test_zero_noise_odometry_equals_ground_truth():
    with Simulator(box_world(), odometry=OdometryNoise.zero()) as s:
        s.reset(s.world.waypoints["start"].as_array())
        for v, w in COMMANDS * 3:
            r = s.step(v, w, 0.1)
            np.testing.assert_array_equal(r.odom_pose, r.pose_true)


def test_odometry_noise_matches_the_model_for_a_straight_step():
    noise = OdometryNoise(alpha1=0.05, alpha2=0.01, alpha3=0.05, alpha4=0.01)
    d, trials = 0.5, 2000
    along, heading = np.empty(trials), np.empty(trials)
    with Simulator(open_world(), odometry=noise, seed=5) as s:
        for i in range(trials):
            s.reset([5.0, 5.0, 0.0])
            r = s.step(d, 0.0, 1.0)
            along[i] = r.odom_pose[0] - r.pose_true[0]
            heading[i] = r.odom_pose[2] - r.pose_true[2]
    # Straight: rot1 = rot2 = 0, so var(trans) = alpha3 d^2, var(rot1) = var(rot2) =
    # alpha2 d^2 and the heading error rot1 + rot2 has twice that.
    assert np.std(along) == pytest.approx(math.sqrt(noise.alpha3) * d, rel=0.3)
    assert np.std(heading) == pytest.approx(math.sqrt(2.0 * noise.alpha2) * d, rel=0.3)
    assert abs(np.mean(along)) < 3 * math.sqrt(noise.alpha3) * d / math.sqrt(trials)


def test_odometry_drift_grows_with_distance():
    trials, steps = 100, 40  # 0.1 m steps: errors after 1 m and after 4 m
    err = np.empty((trials, 2))
    with Simulator(open_world(), seed=6) as s:
        for i in range(trials):
            s.reset([1.0, 5.0, 0.0])
            for k in range(steps):
                r = s.step(1.0, 0.0, 0.1)
                if k + 1 in (10, 40):
                    err[i, (k + 1) // 40] = np.hypot(*(r.odom_pose[:2] - r.pose_true[:2]))
    assert np.mean(err[:, 1]) > 1.5 * np.mean(err[:, 0])


def test_a_blocked_or_standing_robot_does_not_drift(sim):
    sim.reset([9.0, 4.0, 0.0])
    for v, w in [(0.0, 0.0), (5.0, 0.0), (0.0, 0.0)]:
        r = sim.step(v, w, 1.0)
        np.testing.assert_array_equal(r.odom_pose, [9.0, 4.0, 0.0])


def test_bad_commands_and_configs_raise(sim):
    sim.reset([5.0, 4.0, 0.0])
    with pytest.raises(InputError, match="dt_s"):
        sim.step(0.1, 0.0, 0.0)
    with pytest.raises(InputError, match="command"):
        sim.step(np.nan, 0.0, 0.1)
    with pytest.raises(InputError, match="alpha3"):
        OdometryNoise(alpha3=-0.1)
    with pytest.raises(InputError, match="radius_m"):
        RobotSpec(radius_m=0.0)
    with pytest.raises(InputError, match="poses"):
        sim.expected_ranges(np.zeros((4, 2)))


def test_the_simulated_robot_cannot_enter_unknown_space_but_the_lidar_sees_through_it(tmp_path):
    world = resolve_world(building_grid().save(tmp_path / "building.yaml"))
    with Simulator(world) as sim:
        # Room B's top is a frontier to unknown space at y = 6 m: no wall there.
        assert sim.in_collision(np.array([[11.5, 6.1, 0.0]]))[0]
        assert not sim.in_collision(np.array([[11.5, 5.0, 0.0]]))[0]
        ranges = sim.expected_ranges(np.array([11.5, 5.0, np.pi / 2]))[0]
        ahead = int(np.argmin(np.abs(sim.lidar.angles())))
    assert np.isinf(ranges[ahead])  # up through the frontier: nothing the map knows
