"""The environment and the shared vocabulary: poses, worlds, grids, lidar, robot, rays."""

from worlds.errors import InputError
from worlds.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from worlds.lidar import LidarSpec, Scan
from worlds.robot import RobotSpec
from worlds.se2 import Pose2, compose, inverse, relative, transform_points, wrap_angle
from worlds.world import Box, World, load_world

__all__ = [
    "FREE",
    "OCCUPIED",
    "UNKNOWN",
    "Box",
    "InputError",
    "LidarSpec",
    "OccupancyGrid",
    "Pose2",
    "RobotSpec",
    "Scan",
    "World",
    "compose",
    "inverse",
    "load_world",
    "relative",
    "transform_points",
    "wrap_angle",
]
