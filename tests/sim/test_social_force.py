"""The compiled social-force step agrees with the numpy step it replaced, to rounding.

Both sides take the same inputs (one sub-step from a shared state: tests/README.md's
"discrete choices downstream"). They do the same arithmetic in the same order except for
exp, atan2, tanh and hypot (numpy's SIMD kernels against libm: each within 1 ulp of the
exact value) and the order of a few sums: accelerations of order 10 m/s^2 then agree to
1e-12 m/s^2, and a 50 ms sub-step's positions and velocities to 1e-12 m and m/s.
"""

import actor_reference as ref
import numpy as np
import pytest
from helpers import box_world

from testbed.sim.actor_config import SocialForceSpec
from testbed.sim.actors import WALL_MARGIN_CELLS
from testbed.sim.social_force import (
    ForceConstants,
    crowd_substep,
    desired_force,
    grid_transform,
    group_force,
    social_force,
)
from worlds.grid import OccupancyGrid

pytestmark = pytest.mark.numerics

TOL = {"rtol": 1e-12, "atol": 1e-12}
SF = SocialForceSpec()
C = ForceConstants.of(SF)


def _state(n=40, seed=0):
    """People scattered over the box world's free cells, moving, some in groups, with a
    robot and two forklifts among them."""
    world = box_world()
    grid = OccupancyGrid.from_world(world, 0.05)
    rng = np.random.default_rng(seed)
    free = grid.cell_centers()[grid.free]
    pos = free[rng.choice(len(free), n, replace=False)]
    vel = rng.normal(0.0, 0.8, (n, 2))
    goal = pos + rng.uniform(-3.0, 3.0, (n, 2))
    goal[::7] = np.nan  # nobody to walk to: slowing down
    group = np.where(np.arange(n) < 12, np.arange(n) // 3, -1)
    boxes = np.array([[3.0, 4.0, 0.4, 2.0, 1.0], [7.0, 2.5, -1.2, 2.0, 1.0]])
    extra_pos = np.vstack([[5.0, 4.0], boxes[:, :2]])
    extra_vel = np.vstack([[0.5, 0.0], rng.normal(0.0, 1.0, (2, 2))])
    dist = np.array(grid.distance_field, dtype=float)
    dist[~np.isfinite(dist)] = 1e6
    gy, gx = np.gradient(dist, grid.resolution_m)
    grad = np.stack([gx, gy], axis=-1)
    speed = rng.normal(1.34, 0.26, n).clip(0.3)
    radius = np.full(n, 0.35)
    return {
        "grid": grid,
        "pos": pos,
        "vel": vel,
        "goal": goal,
        "group": group,
        "boxes": boxes,
        "extra_pos": extra_pos,
        "extra_vel": extra_vel,
        "dist": dist,
        "grad": grad,
        "speed": speed,
        "radius": radius,
    }


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_forces_are_the_numpy_forces_within_rounding(seed):
    s = _state(seed=seed)
    pos, vel = s["pos"], s["vel"]
    walking = np.isfinite(s["goal"][:, 0])
    target = np.where(walking[:, None], s["goal"], pos)
    np.testing.assert_allclose(
        desired_force(pos, vel, target, s["speed"], walking, SF.relaxation_time_s),
        ref.desired_force(pos, vel, target, s["speed"], walking, SF.relaxation_time_s),
        **TOL,
    )
    social = social_force(pos, vel, s["extra_pos"], s["extra_vel"], C)
    others_pos = np.vstack([pos, s["extra_pos"]])
    others_vel = np.vstack([vel, s["extra_vel"]])
    np.testing.assert_allclose(
        social, ref.social_force(pos, vel, others_pos, others_vel, SF), **TOL
    )
    assert np.abs(social).max() > 0.1  # people near each other: forces to compare
    np.testing.assert_allclose(
        group_force(pos, s["group"], s["radius"], C),
        ref.group_force(pos, s["group"], s["radius"], SF),
        **TOL,
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_substep_is_the_numpy_substep_within_rounding(seed):
    s = _state(seed=seed)
    grid = s["grid"]
    margin = WALL_MARGIN_CELLS * grid.resolution_m
    robot = (5.0, 4.0, 0.3)
    walls = (s["dist"], s["grad"], grid_transform(grid.origin, grid.resolution_m), margin)
    people = (s["pos"], s["vel"], s["goal"], s["speed"], s["radius"], s["group"])
    pos, vel = crowd_substep(
        0.05, people, s["extra_pos"], s["extra_vel"], s["boxes"], walls, robot, C
    )
    walking = np.isfinite(s["goal"][:, 0])
    target = np.where(walking[:, None], s["goal"], s["pos"])
    want_pos, want_vel = ref.crowd_substep(
        0.05,
        s["pos"],
        s["vel"],
        target,
        walking,
        s["speed"],
        s["radius"],
        s["group"],
        np.vstack([s["pos"], s["extra_pos"]]),
        np.vstack([s["vel"], s["extra_vel"]]),
        s["boxes"],
        s["dist"],
        s["grad"],
        grid,
        margin,
        np.array(robot[:2]),
        robot[2],
        SF,
    )
    np.testing.assert_allclose(pos, want_pos, **TOL)
    np.testing.assert_allclose(vel, want_vel, **TOL)
    assert not np.array_equal(pos, s["pos"])
