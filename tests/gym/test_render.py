"""Rendering: frames show the robot, goal, particles, beams and a cost tint."""

import numpy as np
from helpers import box_world

from testbed.gym.env import NavigationEnv
from testbed.gym.render import GOAL_RGB, ROBOT_RGB, make_canvas, render_frame
from worlds.grid import OccupancyGrid

# box_world: the line y = 4 is clear from wall to wall (inner faces at x = 0.2 and 9.8).
START = (1.0, 4.0, 0.0)


def small_env(**kwargs) -> NavigationEnv:
    return NavigationEnv(box_world(), **kwargs)


def test_frames_show_the_robot_and_goal_and_leave_the_canvas_alone():
    env = small_env(render_mode="rgb_array", localisation="mcl")
    env.reset(seed=0, options={"start": START, "goal": (8.0, 4.0)})
    first = env.render()
    for _ in range(5):
        env.step(np.array([1.0, 0.0], np.float32))
    frame = env.render()
    canvas = env.unwrapped._canvas
    h, w = canvas.shape
    assert frame.shape == (h, w, 3) and frame.dtype == np.uint8
    assert (w, h) == (160, 128)  # 10 x 8 m at 16 px/m
    col, row = np.floor(canvas.to_pixels(env.unwrapped._sim.pose[:2])[0]).astype(int)
    assert (frame[row, col - 2] == ROBOT_RGB).all()
    gcol, grow = np.floor(canvas.to_pixels([8.0, 4.0])[0]).astype(int)
    assert (frame[grow, gcol] == GOAL_RGB).all()
    assert not np.array_equal(first, frame)
    assert not np.shares_memory(first, frame)
    assert not canvas.background.flags.writeable
    env.close()


def test_render_frame_draws_particles_beams_and_a_cost_tint():
    grid = OccupancyGrid(np.zeros((40, 40), np.int8), 0.1)  # 4 x 4 m, free
    canvas = make_canvas(grid, 10.0, cost=lambda xy: (xy[:, 0] > 2.0).astype(float))
    assert (canvas.background[:, :20] == 255).all() and (canvas.background[:, 25:, 1] < 255).all()
    frame = render_frame(
        canvas,
        [1.0, 1.0, 0.0],
        0.2,
        hits_xy=[[1.0, 3.5]],
        particles_xy=[[3.0, 3.0], [0.5, 3.0], [9.0, 9.0]],  # the last is off the frame
    )
    assert (frame[10, 30] == [255, 150, 0]).all() and (frame[10, 5] == [255, 150, 0]).all()
    assert (frame[20, 10] == [190, 235, 190]).all()  # on the beam from (1, 1) to (1, 3.5)
