"""Issue-level acceptance of the localiser in the shipped warehouse (slow: real world size).

Tracking along the default route, global localisation from a uniform cloud and recovery
from a kidnapping, each with the configuration the README recommends for it.
"""

import dataclasses

import numpy as np
import pytest

from testbed.control.pure_pursuit import PurePursuit, PursuitConfig
from testbed.experiments.runner import run_experiment
from testbed.experiments.spec import ExperimentConfig
from testbed.localisation.config import GLOBAL_LOCALISATION
from testbed.localisation.mcl import MonteCarloLocalizer
from testbed.sim.simulator import Simulator
from worlds import LidarSpec, OccupancyGrid
from worlds.catalog import resolve_world

pytestmark = pytest.mark.slow

# The bounds (m).
TRACKING_RMSE_M = 0.10
TRACKING_MAX_M = 0.5
CONVERGED_M = 0.3
GLOBAL_UPDATES = 30


@pytest.fixture(scope="module")
def warehouse():
    world = resolve_world("warehouse")
    return world, OccupancyGrid.from_world(world, 0.05)


@pytest.mark.parametrize("seed", range(5))
def test_tracking_on_the_default_route(seed):
    s = run_experiment(ExperimentConfig(seed=seed)).summary()
    assert s.outcome == "reached"
    assert s.ape_rmse_m <= TRACKING_RMSE_M
    assert s.ape_max_m <= TRACKING_MAX_M


def test_cropped_lidar_errs_in_the_aisles_not_in_the_open():
    config = ExperimentConfig(seed=0)
    config = dataclasses.replace(config, lidar=dataclasses.replace(config.lidar, max_range_m=6.0))
    s = run_experiment(config).summary()
    # Between two solid shelf rows a 6 m lidar cannot see along the aisle. (The median:
    # an error made in an aisle and carried into the end area after it counts outside.)
    assert s.ape_median_in_regions_m > 3.0 * s.ape_median_outside_regions_m


def _errors_along_route(world, grid, config, seed, init, updates, kidnap_after=None):
    """Drive the default route steering on ground truth; position error per filter update.

    ``init`` is ``"pose"`` (a tight cloud at the start) or ``"global"``; with
    ``kidnap_after=k`` the robot is carried to the route's third waypoint after ``k``
    filter updates (the odometry notices nothing) and follows the route on from there.
    """
    lidar = LidarSpec()
    route = world.route_poses()
    mcl = MonteCarloLocalizer(grid, lidar, config, rng=np.random.default_rng(seed))
    follower = PurePursuit(route[:, :2], PursuitConfig())
    errors = []
    with Simulator(world, lidar=lidar, seed=seed) as sim:
        sim.reset(route[0])
        if init == "global":
            mcl.init_global()
        else:
            mcl.init_pose(route[0], np.diag([0.1, 0.1, 0.05]) ** 2)
        mcl.update(sim.odom_pose, sim.scan())
        k = 0
        while len(errors) < updates:
            if kidnap_after is not None and len(errors) == kidnap_after:
                sim.teleport(route[2])
                follower = PurePursuit(route[2:, :2], PursuitConfig())
                kidnap_after = None
            cmd = follower.command(sim.pose, 0.1 * k)
            assert not sim.step(cmd.v_mps, cmd.w_radps, 0.1).collided
            k += 1
            if mcl.update(sim.odom_pose, sim.scan()):
                mean, _ = mcl.estimate()
                errors.append(float(np.hypot(*(mean[:2] - sim.pose[:2]))))
    return np.array(errors)


def test_global_localisation_converges_in_most_seeds(warehouse):
    world, grid = warehouse
    final = [
        _errors_along_route(world, grid, GLOBAL_LOCALISATION, seed, "global", GLOBAL_UPDATES)[-1]
        for seed in range(5)
    ]
    converged = [e < CONVERGED_M for e in final]
    assert sum(converged) >= 4, final


def test_recovery_after_a_kidnapping(warehouse):
    world, grid = warehouse
    errors = _errors_along_route(world, grid, GLOBAL_LOCALISATION, 1, "pose", 80, kidnap_after=20)
    assert errors[:20].max() < CONVERGED_M  # tracking before
    assert errors[20] > 10.0  # carried ~27 m away
    assert errors[-1] < CONVERGED_M  # and found again


def test_without_recovery_a_kidnapped_robot_stays_lost(warehouse):
    world, grid = warehouse
    no_recovery = dataclasses.replace(
        GLOBAL_LOCALISATION, recovery_alpha_slow=0.0, recovery_alpha_fast=0.0
    )
    errors = _errors_along_route(world, grid, no_recovery, 1, "pose", 60, kidnap_after=20)
    assert errors[-1] > CONVERGED_M
