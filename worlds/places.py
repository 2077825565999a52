"""Places on any map: a places file beside the map, typed points, and sampled start/goal pairs.

A ROS map knows cells, not places. A **places file** beside ``NAME.yaml`` (or beside a bare
image ``NAME.png``), named ``NAME.places.yaml``, gives it the waypoints, routes and pairs
a generated world carries (world frame, metres and radians)::

    waypoints:                  # name: [x, y] or [x, y, yaw]; yaw defaults to 0
      lobby: [12.0, 8.5]
      lab_door: [40.2, 8.1, 1.57]
    routes:                     # name: waypoint names in order; the first is the default
      corridor: [lobby, lab_door]
    pairs:                      # start/goal waypoint names for `testbed compare`
      - [lobby, lab_door]

:func:`load_places` reads it (errors name the file and the field, and every waypoint
must lie on a known free cell of the map). Points typed on a command line,
``x,y[,yaw]``, are read by :func:`parse_point` and checked by :func:`check_point`.
:func:`sample_pairs` draws start/goal pairs (seeded) in the robot's free space
(:func:`robot_region`): the largest 4-connected set of cells where the robot's disc, of
the given clearance, fits without touching occupied or unknown space, the same cells
the planner may use (:meth:`~worlds.grid.OccupancyGrid.traversable`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from worlds.errors import InputError
from worlds.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from worlds.se2 import Pose2, wrap_angle
from worlds.world import World, read_yaml

# Suffix of the places file beside a map: NAME.yaml -> NAME.places.yaml.
PLACES_SUFFIX = ".places.yaml"
# Candidate pairs drawn per requested pair in one vectorised batch; pairs closer than the
# minimum separation are dropped, so a batch this large almost always has enough.
CANDIDATES_PER_PAIR = 64
# Batches tried before giving up on the separation.
SAMPLE_BATCHES = 8


def places_path(map_path: str | Path) -> Path:
    """The places file of a map YAML or image: ``NAME.places.yaml`` beside it."""
    p = Path(map_path)
    return p.with_name(p.stem + PLACES_SUFFIX)


@dataclass(frozen=True)
class Places:
    """Waypoints, routes and pairs of a map (see the module docstring).

    Args:
        waypoints: Named poses, world frame.
        routes: Named sequences of waypoint names; the first is the default.
        pairs: ``(start, goal)`` waypoint names.
    """

    waypoints: dict[str, Pose2] = field(default_factory=dict)
    routes: dict[str, tuple[str, ...]] = field(default_factory=dict)
    pairs: tuple[tuple[str, str], ...] = ()

    def apply(self, world: World) -> World:
        """``world`` with these places (validated by :class:`~worlds.world.World`)."""
        return replace(world, waypoints=self.waypoints, routes=self.routes, pairs=self.pairs)


class _PlacesModel(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    waypoints: dict[str, tuple[float, float] | tuple[float, float, float]] = Field(
        default_factory=dict
    )
    routes: dict[str, list[str]] = Field(default_factory=dict)
    pairs: list[tuple[str, str]] = Field(default_factory=list)


def load_places(path: str | Path, grid: OccupancyGrid) -> Places:
    """Read a places file and check every waypoint against the map.

    Args:
        path: The places YAML.
        grid: The map: every waypoint must lie on a known free cell.

    Raises:
        InputError: Naming the file and the field: bad YAML, an unknown key, a waypoint
            outside the map or in occupied or unknown space, a route or pair naming an
            unknown waypoint.
    """
    doc = read_yaml(path)
    try:
        m = _PlacesModel.model_validate({} if doc is None else doc)
    except ValidationError as exc:
        raise InputError.from_validation(exc, path) from None
    waypoints = {}
    for name, value in m.waypoints.items():
        x, y, yaw = (*value, 0.0) if len(value) == 2 else value
        try:
            check_point(grid, (x, y), f"waypoints.{name}")
        except InputError as exc:
            raise exc.within(path) from None
        waypoints[name] = Pose2(float(x), float(y), float(wrap_angle(yaw)))
    for where, names in [
        *((f"routes.{r}", n) for r, n in m.routes.items()),
        *((f"pairs.{i}", p) for i, p in enumerate(m.pairs)),
    ]:
        for name in names:
            if name not in waypoints:
                raise InputError(
                    f"unknown waypoint {name!r}",
                    source=path,
                    field=where,
                    hint=f"known waypoints: {', '.join(sorted(waypoints)) or 'none'}",
                )
    routes = {r: tuple(n) for r, n in m.routes.items()}
    for r, names in routes.items():
        if len(names) < 2:
            raise InputError(
                "a route needs at least two waypoints", source=path, field=f"routes.{r}"
            )
    return Places(waypoints, routes, tuple(tuple(p) for p in m.pairs))


def parse_point(text: str, field_name: str) -> tuple[float, ...]:
    """``"x,y"`` or ``"x,y,yaw"`` (m, rad) as a tuple, or an :class:`InputError` naming it."""
    try:
        values = tuple(float(v) for v in str(text).split(","))
    except ValueError:
        values = ()
    if len(values) not in (2, 3) or not np.all(np.isfinite(values)):
        raise InputError(
            f"expected x,y or x,y,yaw (m, rad), got {text!r}",
            field=field_name,
            hint="e.g. 12.5,4.0 or 12.5,4.0,1.57",
        )
    return values


def check_point(
    grid: OccupancyGrid, point: ArrayLike, field_name: str, clearance_m: float = 0.0
) -> None:
    """Refuse a point outside the map, in occupied or unknown space, or without clearance.

    Args:
        grid: The map.
        point: World ``(x, y)`` or ``(x, y, yaw)``.
        field_name: What the error names (``start``, ``waypoints.lobby``).
        clearance_m: The robot's clearance (m); ``0`` checks only the cell.

    Raises:
        InputError: One sentence naming the field, the point and what is wrong.
    """
    xy = np.asarray(point, dtype=float).reshape(-1)[:2]
    where = f"({xy[0]:g}, {xy[1]:g})"
    cell = grid.world_to_cell(xy)
    if not grid.in_bounds(cell):
        x0, y0 = grid.cell_to_world([0, 0]) - 0.5 * grid.resolution_m
        w, h = grid.size_m
        raise InputError(
            f"{where} lies outside the map",
            field=field_name,
            hint=f"the map spans ({x0:g}, {y0:g}) .. ({x0 + w:g}, {y0 + h:g}) m",
        )
    value = int(grid.cells[cell[1], cell[0]])
    if value != FREE:
        kind = {OCCUPIED: "an occupied cell", UNKNOWN: "unknown space"}[value]
        raise InputError(
            f"{where} lies in {kind} of the map",
            field=field_name,
            hint="pick a point in the map's known free space",
        )
    if clearance_m > 0.0 and not grid.traversable(clearance_m)[cell[1], cell[0]]:
        raise InputError(
            f"{where} is closer than the robot's clearance {clearance_m:g} m to an obstacle "
            "or unknown space",
            field=field_name,
            hint="move it away from walls, or lower robot.planning_margin_m",
        )


def robot_region(grid: OccupancyGrid, clearance_m: float) -> NDArray[np.bool_]:
    """``(H, W)`` the largest 4-connected set of cells where the robot's disc fits.

    The disc of radius ``clearance_m`` touches no occupied or unknown cell
    (:meth:`~worlds.grid.OccupancyGrid.traversable`); 4-connected, as the planner's
    reachable sets are, so any two cells of the region can be joined by a path.

    Raises:
        InputError: No cell of the map has that clearance.
    """
    from scipy import ndimage

    labels, count = ndimage.label(grid.traversable(clearance_m))
    if count == 0:
        raise InputError(
            f"no cell of the map is {clearance_m:g} m clear of obstacles and unknown space",
            field="robot.planning_margin_m",
            hint="lower the robot's planning margin, or check the map's thresholds",
        )
    sizes = np.bincount(labels.reshape(-1))[1:]
    return labels == 1 + int(np.argmax(sizes))


def free_clearance(grid: OccupancyGrid) -> NDArray[np.float64]:
    """``(H, W)`` metres from each cell centre to the nearest cell that is not free
    (occupied or unknown); zero on those cells."""
    from scipy.ndimage import distance_transform_edt

    return distance_transform_edt(grid.free) * grid.resolution_m


def open_spot(grid: OccupancyGrid, within: NDArray[np.bool_] | None = None) -> NDArray[np.float64]:
    """``(2,)`` world centre of the free cell (of ``within``, if given) farthest from any
    occupied or unknown cell: a map's most open spot, inside the building.

    Raises:
        InputError: No free cell.
    """
    clearance = free_clearance(grid)
    if within is not None:
        clearance = np.where(within, clearance, 0.0)
    k = int(np.argmax(clearance))
    if clearance.reshape(-1)[k] <= 0.0:
        raise InputError("the map has no free cell", field="cells", hint="check its thresholds")
    iy, ix = np.unravel_index(k, grid.shape)
    return grid.cell_to_world([ix, iy])


def sample_pairs(
    grid: OccupancyGrid, n: int, clearance_m: float, min_separation_m: float, seed: int
) -> NDArray[np.float64]:
    """``n`` start/goal pairs drawn uniformly over the robot's region, seeded.

    Both ends are cell centres of :func:`robot_region` at least ``min_separation_m``
    apart (straight line); both poses face from the start towards the goal. The same
    arguments give the same pairs.

    Returns:
        ``(n, 2, 3)`` poses ``[start, goal]``, world frame.

    Raises:
        InputError: No region, or too few pairs that far apart in it.
    """
    iy, ix = np.nonzero(robot_region(grid, clearance_m))
    centres = grid.cell_to_world(np.column_stack([ix, iy]))
    rng = np.random.default_rng(seed)
    found: list[NDArray[np.float64]] = []
    for _ in range(SAMPLE_BATCHES):
        k = rng.integers(len(centres), size=(CANDIDATES_PER_PAIR * n, 2))
        a, b = centres[k[:, 0]], centres[k[:, 1]]
        keep = np.hypot(*(b - a).T) >= min_separation_m
        found.extend(np.stack([a[keep], b[keep]], axis=1))
        if len(found) >= n:
            break
    if len(found) < n:
        raise InputError(
            f"found {len(found)} of {n} pairs at least {min_separation_m:g} m apart in the "
            "robot's free space",
            field="places.min_separation_m",
            hint="lower the minimum separation or ask for fewer pairs",
        )
    ends = np.array(found[:n])  # (n, 2, 2)
    d = ends[:, 1] - ends[:, 0]
    yaw = np.arctan2(d[:, 1], d[:, 0])
    return np.concatenate([ends, np.repeat(yaw[:, None, None], 2, axis=1)], axis=2)
