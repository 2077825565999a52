"""The environment description: bounds, oriented box obstacles, named waypoints and routes.

A :class:`World` is plain data. It is validated when built (obstacles and waypoints inside
the bounds, waypoints outside obstacles, routes and pairs naming known waypoints) and
round-trips through YAML::

    name: warehouse
    bounds: [0.0, 0.0, 44.0, 32.0]        # x_min, y_min, x_max, y_max (m)
    wall_height_m: 2.0
    obstacles:
      - {center: [10.0, 4.0], size: [24.0, 1.0], yaw: 0.0, kind: shelf}
    waypoints: {dock: [2.0, 2.0, 0.0]}     # x, y, yaw
    routes: {tour: [dock, aisle_1_w, ...]} # the first route is the default
    pairs: [[dock, aisle_3_e]]            # start/goal pairs for planning experiments
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from worlds.errors import InputError
from worlds.se2 import Pose2, transform_points, wrap_angle

# Obstacles may touch the bounds; this absorbs rounding in generated coordinates.
BOUNDS_TOLERANCE_M = 1e-6
# Kind of the boxes that stand for a map's unknown space: the robot cannot drive into them,
# the lidar sees through them, and a rasterised world holds them as UNKNOWN cells.
UNKNOWN_KIND = "unknown"


@dataclass(frozen=True)
class Box:
    """An oriented rectangular obstacle, extruded to the world's wall height.

    Args:
        x, y: Centre in the world frame (m).
        yaw: Orientation of the box's length axis (rad).
        length, width: Side lengths along and across ``yaw`` (m).
        kind: A label for rendering and statistics (``wall``, ``shelf``, ``pallet``...).
    """

    x: float
    y: float
    yaw: float
    length: float
    width: float
    kind: str = "obstacle"

    def corners(self) -> NDArray[np.float64]:
        """The four corners, ``(4, 2)`` world metres, counter-clockwise."""
        hl, hw = self.length / 2.0, self.width / 2.0
        local = np.array([[-hl, -hw], [hl, -hw], [hl, hw], [-hl, hw]])
        return transform_points([self.x, self.y, self.yaw], local)

    def contains(self, points_xy: ArrayLike) -> NDArray[np.bool_]:
        """Whether each point lies inside the box (boundary included), ``(M,)``."""
        return boxes_contain(np.array([self.as_row()]), points_xy)[0]

    def as_row(self) -> NDArray[np.float64]:
        """``(5,)`` array ``[x, y, yaw, length, width]``."""
        return np.array([self.x, self.y, self.yaw, self.length, self.width])


def boxes_contain(boxes: ArrayLike, points_xy: ArrayLike) -> NDArray[np.bool_]:
    """Point-in-box tests for many boxes and points at once.

    Args:
        boxes: ``(K, 5)`` rows ``[x, y, yaw, length, width]``.
        points_xy: ``(M, 2)`` world points.

    Returns:
        ``(K, M)`` mask, true where point ``m`` is inside box ``k``.
    """
    b = np.asarray(boxes, dtype=float).reshape(-1, 5)
    p = np.asarray(points_xy, dtype=float).reshape(-1, 2)
    dx = p[None, :, 0] - b[:, None, 0]
    dy = p[None, :, 1] - b[:, None, 1]
    c, s = np.cos(b[:, 2])[:, None], np.sin(b[:, 2])[:, None]
    u = c * dx + s * dy
    v = -s * dx + c * dy
    return (np.abs(u) <= b[:, None, 3] / 2.0) & (np.abs(v) <= b[:, None, 4] / 2.0)


@dataclass(frozen=True)
class World:
    """A planar world: bounds, obstacles, named waypoints, routes and start/goal pairs.

    Args:
        name: Identifier used in file names and tables.
        bounds: ``(x_min, y_min, x_max, y_max)`` in metres.
        obstacles: Oriented boxes, all inside the bounds.
        waypoints: Named poses ``(x, y, yaw)`` in free space.
        routes: Named sequences of waypoint names; the first is the default route.
        pairs: ``(start, goal)`` waypoint names for planning experiments.
        regions: Named axis-aligned rectangles ``(x_min, y_min, x_max, y_max)`` (m) marking
            areas of interest for analysis (a warehouse's aisles, a building's corridors);
            the simulator ignores them.
        wall_height_m: Height the boxes are extruded to in simulation.
        meta: Provenance (generator name, parameters, seed); carried, never interpreted.
    """

    name: str
    bounds: tuple[float, float, float, float]
    obstacles: tuple[Box, ...] = ()
    waypoints: dict[str, Pose2] = field(default_factory=dict)
    routes: dict[str, tuple[str, ...]] = field(default_factory=dict)
    pairs: tuple[tuple[str, str], ...] = ()
    regions: dict[str, tuple[float, float, float, float]] = field(default_factory=dict)
    wall_height_m: float = 2.0
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self._validate()

    def _validate(self) -> None:
        x0, y0, x1, y1 = self.bounds
        if not np.all(np.isfinite(self.bounds)) or x1 <= x0 or y1 <= y0:
            raise InputError(
                f"bounds {self.bounds} must be finite with x_max > x_min and y_max > y_min",
                field="bounds",
            )
        if not self.wall_height_m > 0.0:
            raise InputError("must be positive", field="wall_height_m")
        for i, box in enumerate(self.obstacles):
            if not np.all(np.isfinite(box.as_row())):
                raise InputError("NaN or infinite value", field=f"obstacles.{i}")
            if box.length <= 0.0 or box.width <= 0.0:
                raise InputError("size must be positive", field=f"obstacles.{i}.size")
            corners = box.corners()
            tol = BOUNDS_TOLERANCE_M
            if (
                corners[:, 0].min() < x0 - tol
                or corners[:, 0].max() > x1 + tol
                or corners[:, 1].min() < y0 - tol
                or corners[:, 1].max() > y1 + tol
            ):
                raise InputError(
                    f"obstacle at ({box.x:g}, {box.y:g}) reaches outside the bounds {self.bounds}",
                    field=f"obstacles.{i}",
                    hint="move or shrink it, or enlarge the bounds",
                )
        boxes = self.box_array()
        for name, pose in self.waypoints.items():
            p = pose.as_array()
            if not np.all(np.isfinite(p)):
                raise InputError("NaN or infinite value in pose", field=f"waypoints.{name}")
            if not (x0 <= p[0] <= x1 and y0 <= p[1] <= y1):
                raise InputError("waypoint lies outside the bounds", field=f"waypoints.{name}")
            inside = boxes_contain(boxes, p[None, :2])[:, 0]
            if inside.any():
                raise InputError(
                    f"waypoint lies inside obstacle {int(np.argmax(inside))}",
                    field=f"waypoints.{name}",
                    hint="waypoints must be in free space",
                )
        for route, names in self.routes.items():
            self._check_names(names, f"routes.{route}")
            if len(names) < 2:
                raise InputError("a route needs at least two waypoints", field=f"routes.{route}")
        for i, pair in enumerate(self.pairs):
            self._check_names(pair, f"pairs.{i}")
        for name, (rx0, ry0, rx1, ry1) in self.regions.items():
            if not (x0 <= rx0 < rx1 <= x1 and y0 <= ry0 < ry1 <= y1):
                raise InputError(
                    f"region {(rx0, ry0, rx1, ry1)} must be a non-empty rectangle "
                    "(x_min, y_min, x_max, y_max) inside the bounds",
                    field=f"regions.{name}",
                )

    def _check_names(self, names: tuple[str, ...], where: str) -> None:
        for name in names:
            if name not in self.waypoints:
                raise InputError(
                    f"unknown waypoint {name!r}",
                    field=where,
                    hint=f"known waypoints: {', '.join(sorted(self.waypoints)) or 'none'}",
                )

    @property
    def size_m(self) -> tuple[float, float]:
        """Width and height of the bounds."""
        x0, y0, x1, y1 = self.bounds
        return x1 - x0, y1 - y0

    def box_array(self) -> NDArray[np.float64]:
        """Obstacles as ``(K, 5)`` rows ``[x, y, yaw, length, width]``."""
        if not self.obstacles:
            return np.zeros((0, 5))
        return np.stack([b.as_row() for b in self.obstacles])

    def poses(self, names: tuple[str, ...] | list[str]) -> NDArray[np.float64]:
        """Poses of the named waypoints, ``(K, 3)``."""
        self._check_names(tuple(names), "waypoints")
        return np.array([self.waypoints[n].as_array() for n in names]).reshape(-1, 3)

    @property
    def default_route(self) -> str:
        if not self.routes:
            raise InputError(f"world {self.name!r} has no routes", field="routes")
        return next(iter(self.routes))

    def route_poses(self, route: str | None = None) -> NDArray[np.float64]:
        """Waypoint poses of a route (the default route when ``None``), ``(K, 3)``."""
        name = self.default_route if route is None else route
        if name not in self.routes:
            raise InputError(
                f"unknown route {name!r}", field="routes", hint=f"known: {', '.join(self.routes)}"
            )
        return self.poses(self.routes[name])

    def free_mask(self, points_xy: ArrayLike) -> NDArray[np.bool_]:
        """Whether each point is inside the bounds and outside every obstacle, ``(M,)``."""
        p = np.asarray(points_xy, dtype=float).reshape(-1, 2)
        x0, y0, x1, y1 = self.bounds
        inside = (p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1)
        return inside & ~boxes_contain(self.box_array(), p).any(axis=0)

    def in_regions(
        self, points_xy: ArrayLike, names: Sequence[str] | None = None
    ) -> NDArray[np.bool_]:
        """Whether each point lies in any of the named regions (all by default), ``(M,)``.

        Raises:
            InputError: A name that is not one of the world's regions.
        """
        names = list(self.regions) if names is None else list(names)
        unknown = [n for n in names if n not in self.regions]
        if unknown:
            raise InputError(
                f"unknown region {unknown[0]!r}",
                field="regions",
                hint=f"known: {', '.join(self.regions) or '(none)'}",
            )
        p = np.asarray(points_xy, dtype=float).reshape(-1, 2)
        r = np.array([self.regions[n] for n in names], dtype=float).reshape(-1, 4)
        x, y = p[:, 0, None], p[:, 1, None]
        return ((x >= r[:, 0]) & (x <= r[:, 2]) & (y >= r[:, 1]) & (y <= r[:, 3])).any(axis=1)

    def to_dict(self) -> dict[str, Any]:
        """The YAML document, plain Python types only."""
        return {
            "name": self.name,
            "bounds": [float(v) for v in self.bounds],
            "wall_height_m": float(self.wall_height_m),
            "obstacles": [
                {
                    "center": [float(b.x), float(b.y)],
                    "size": [float(b.length), float(b.width)],
                    "yaw": float(b.yaw),
                    "kind": b.kind,
                }
                for b in self.obstacles
            ],
            "waypoints": {n: p.as_array().tolist() for n, p in self.waypoints.items()},
            "routes": {n: list(r) for n, r in self.routes.items()},
            "pairs": [list(p) for p in self.pairs],
            "regions": {n: [float(v) for v in r] for n, r in self.regions.items()},
            "meta": self.meta,
        }

    def save(self, path: str | Path) -> Path:
        """Write the world as YAML; returns the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        text = yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=None, width=100)
        path.write_text(text)
        return path


class _BoxModel(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    center: tuple[float, float]
    size: tuple[float, float]
    yaw: float = 0.0
    kind: str = "obstacle"


class _WorldModel(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    name: str
    bounds: tuple[float, float, float, float]
    wall_height_m: float = 2.0
    obstacles: list[_BoxModel] = Field(default_factory=list)
    waypoints: dict[str, tuple[float, float, float]] = Field(default_factory=dict)
    routes: dict[str, list[str]] = Field(default_factory=dict)
    pairs: list[tuple[str, str]] = Field(default_factory=list)
    regions: dict[str, tuple[float, float, float, float]] = Field(default_factory=dict)
    meta: dict[str, Any] = Field(default_factory=dict)


def world_from_dict(doc: Any, source: str | Path | None = None) -> World:
    """Build a :class:`World` from a parsed YAML document, with errors naming the field."""
    try:
        m = _WorldModel.model_validate(doc)
    except ValidationError as exc:
        raise InputError.from_validation(exc, source) from None
    try:
        return World(
            name=m.name,
            bounds=m.bounds,
            obstacles=tuple(
                Box(
                    b.center[0], b.center[1], float(wrap_angle(b.yaw)), b.size[0], b.size[1], b.kind
                )
                for b in m.obstacles
            ),
            waypoints={
                n: Pose2(x, y, float(wrap_angle(t))) for n, (x, y, t) in m.waypoints.items()
            },
            routes={n: tuple(r) for n, r in m.routes.items()},
            pairs=tuple(tuple(p) for p in m.pairs),
            regions=dict(m.regions),
            wall_height_m=m.wall_height_m,
            meta=m.meta,
        )
    except InputError as exc:
        if source is None:
            raise
        raise exc.within(source) from None


def read_yaml(path: str | Path) -> Any:
    """Parse a YAML file, turning a missing file or a syntax error into :class:`InputError`."""
    path = Path(path)
    if not path.is_file():
        raise InputError("file not found", source=path, hint="check the path")
    try:
        return yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise InputError(f"malformed YAML{where}", source=path, hint="fix the syntax") from None


def load_world(path: str | Path) -> World:
    """Load a world YAML file."""
    return world_from_dict(read_yaml(path), source=path)
