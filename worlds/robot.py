"""The robot's body: the one place its radius and the planner's clearance are defined."""

from __future__ import annotations

from worlds.config import NonNegativeFloat, PositiveFloat, stage


@stage("robot")
class RobotSpec:
    """The robot's footprint, sensor mount and the clearance paths are planned with.

    Args:
        radius_m: Radius of the disc footprint (m): what the simulator collides.
        height_m: Height of the cylinder body (m); it only matters for display.
        lidar_height_m: Height of the lidar's scan plane above the floor (m); must be
            below the world's wall height or every beam flies over the obstacles.
        planning_margin_m: Clearance planners keep beyond the radius (m): room for the
            localisation errors the experiments provoke and for the rasterised map.
    """

    radius_m: PositiveFloat = 0.25
    height_m: PositiveFloat = 0.4
    lidar_height_m: PositiveFloat = 0.3
    planning_margin_m: NonNegativeFloat = 0.2

    @property
    def planning_radius_m(self) -> float:
        """The disc planners keep free of obstacles: radius plus margin (m)."""
        return self.radius_m + self.planning_margin_m
