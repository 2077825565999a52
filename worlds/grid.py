"""Occupancy grids: ROS map_server files, rasterised worlds, distance fields, inflation.

Cells follow the ROS ``nav_msgs/OccupancyGrid`` convention: ``cells[iy, ix]`` with row 0
at the bottom (``y = origin_y``), values :data:`FREE` (0), :data:`OCCUPIED` (100) and
:data:`UNKNOWN` (-1). ``origin`` is the world pose of the lower-left corner of cell
``(0, 0)``, as in a map YAML. Image files store rows top-down; loading and saving flip.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import yaml
from numpy.typing import ArrayLike, NDArray
from PIL import Image
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from worlds.errors import InputError
from worlds.rasterise import box_cover, merged_boxes
from worlds.se2 import as_poses, compose, inverse, transform_points
from worlds.world import UNKNOWN_KIND, World, read_yaml

FREE = 0
OCCUPIED = 100
UNKNOWN = -1
# Marks occupied cells in :attr:`OccupancyGrid.ray_clearance`.
OCCUPIED_MARK = -1.0
# Clearance, in cells, of a map with no occupied cell at all.
NO_OBSTACLE_CELLS = 1e12


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """A 2D occupancy grid.

    Args:
        cells: ``(H, W)`` int8 array of FREE / OCCUPIED / UNKNOWN, row 0 at the bottom.
        resolution_m: Cell side in metres.
        origin: ``(3,)`` world pose ``(x, y, yaw)`` of the lower-left corner of cell (0, 0).
    """

    cells: NDArray[np.int8]
    resolution_m: float
    origin: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        cells = np.asarray(self.cells)
        if cells.ndim != 2 or cells.size == 0:
            raise InputError(
                f"cells must be a non-empty 2-D array, got {cells.shape}", field="cells"
            )
        if not np.all(np.isin(cells, (FREE, OCCUPIED, UNKNOWN))):
            raise InputError(
                "cells must be FREE (0), OCCUPIED (100) or UNKNOWN (-1)", field="cells"
            )
        if not (np.isfinite(self.resolution_m) and self.resolution_m > 0.0):
            raise InputError(
                f"resolution must be a positive number of metres, got {self.resolution_m!r}",
                field="resolution",
            )
        cells = cells.astype(np.int8)
        cells.setflags(write=False)
        object.__setattr__(self, "cells", cells)
        object.__setattr__(self, "resolution_m", float(self.resolution_m))
        object.__setattr__(self, "origin", as_poses(self.origin).reshape(3).copy())

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, OccupancyGrid)
            and self.resolution_m == other.resolution_m
            and np.array_equal(self.origin, other.origin)
            and np.array_equal(self.cells, other.cells)
        )

    __hash__ = None  # type: ignore[assignment]

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` in cells."""
        return self.cells.shape  # type: ignore[return-value]

    @property
    def size_m(self) -> tuple[float, float]:
        """Width and height in metres."""
        h, w = self.shape
        return w * self.resolution_m, h * self.resolution_m

    @property
    def occupied(self) -> NDArray[np.bool_]:
        return self.cells == OCCUPIED

    @property
    def free(self) -> NDArray[np.bool_]:
        return self.cells == FREE

    @property
    def unknown(self) -> NDArray[np.bool_]:
        return self.cells == UNKNOWN

    def to_grid_frame(self, points_xy: ArrayLike) -> NDArray[np.float64]:
        """World points to metric coordinates in the grid frame (origin at cell (0, 0)'s corner)."""
        return transform_points(inverse(self.origin), np.asarray(points_xy, dtype=float))

    def poses_to_grid_frame(self, poses: ArrayLike) -> NDArray[np.float64]:
        """World poses ``(..., 3)`` to poses in the grid frame."""
        return compose(inverse(self.origin), as_poses(poses))

    def world_to_cell(self, points_xy: ArrayLike) -> NDArray[np.int64]:
        """Cell indices ``(..., 2)`` as ``(ix, iy)`` of world points; may lie outside the grid."""
        g = self.to_grid_frame(points_xy)
        return np.floor(g / self.resolution_m).astype(np.int64)

    def cell_to_world(self, cells_ixy: ArrayLike) -> NDArray[np.float64]:
        """World coordinates ``(..., 2)`` of the centres of cells given as ``(ix, iy)``."""
        c = (np.asarray(cells_ixy, dtype=float) + 0.5) * self.resolution_m
        return transform_points(self.origin, c)

    def in_bounds(self, cells_ixy: ArrayLike) -> NDArray[np.bool_]:
        """Whether ``(ix, iy)`` indices lie inside the grid."""
        c = np.asarray(cells_ixy)
        h, w = self.shape
        return (c[..., 0] >= 0) & (c[..., 0] < w) & (c[..., 1] >= 0) & (c[..., 1] < h)

    def values_at(self, points_xy: ArrayLike) -> NDArray[np.int8]:
        """Cell values at world points; UNKNOWN outside the grid."""
        c = self.world_to_cell(points_xy)
        ok = self.in_bounds(c)
        h, w = self.shape
        ix = np.clip(c[..., 0], 0, w - 1)
        iy = np.clip(c[..., 1], 0, h - 1)
        return np.where(ok, self.cells[iy, ix], UNKNOWN).astype(np.int8)

    def cell_centers(self) -> NDArray[np.float64]:
        """World coordinates of every cell centre, ``(H, W, 2)``."""
        h, w = self.shape
        iy, ix = np.mgrid[0:h, 0:w]
        return self.cell_to_world(np.stack([ix, iy], axis=-1))

    @cached_property
    def distance_field(self) -> NDArray[np.float64]:
        """``(H, W)`` metres from each cell centre to the nearest occupied cell centre.

        Zero on occupied cells; ``inf`` everywhere when nothing is occupied.
        """
        from scipy.ndimage import distance_transform_edt

        occ = self.occupied
        if not occ.any():
            dist = np.full(self.shape, np.inf)
        else:
            dist = distance_transform_edt(~occ) * self.resolution_m
        dist.setflags(write=False)
        return dist

    @cached_property
    def ray_clearance(self) -> NDArray[np.float32]:
        """``(H, W)`` float32 distance field in cells, OCCUPIED_MARK on occupied cells.

        What ray marching reads: one array lookup per step tells both whether the cell is
        occupied and how far the ray may jump.
        """
        clearance = np.where(
            self.occupied,
            OCCUPIED_MARK,
            np.minimum(self.distance_field / self.resolution_m, NO_OBSTACLE_CELLS),
        ).astype(np.float32)
        clearance.setflags(write=False)
        return clearance

    def traversable(self, radius_m: float, allow_unknown: bool = False) -> NDArray[np.bool_]:
        """``(H, W)`` cells where the centre of a disc of ``radius_m`` may be.

        A cell is traversable when it is free (or unknown, with ``allow_unknown``) and its
        centre lies farther than ``radius_m`` from every occupied cell centre (and every
        unknown one, without ``allow_unknown``): nav2's ``allow_unknown``, with unknown
        space kept at the robot's clearance like an obstacle when it is not allowed.
        """
        if not radius_m >= 0.0:
            raise InputError(f"radius must be >= 0, got {radius_m!r}", field="radius_m")
        if allow_unknown or not self.unknown.any():
            return (self.distance_field > radius_m) & (self.free | (allow_unknown & self.unknown))
        solid = OccupancyGrid(
            np.where(self.unknown, OCCUPIED, self.cells).astype(np.int8),
            self.resolution_m,
            self.origin,
        )
        return (solid.distance_field > radius_m) & self.free

    def inflate(self, radius_m: float) -> OccupancyGrid:
        """A new grid with every cell within ``radius_m`` of an occupied cell marked occupied."""
        if not radius_m >= 0.0:
            raise InputError(f"inflation radius must be >= 0, got {radius_m!r}", field="radius_m")
        cells = np.where(self.distance_field <= radius_m, OCCUPIED, self.cells)
        return OccupancyGrid(cells.astype(np.int8), self.resolution_m, self.origin)

    @classmethod
    def from_world(cls, world: World, resolution_m: float = 0.05) -> OccupancyGrid:
        """Rasterise a world over its bounds.

        A cell is occupied when its centre lies inside an obstacle, and unknown when it
        lies only inside boxes of kind :data:`~worlds.world.UNKNOWN_KIND` (the unknown space
        of a map, see :meth:`to_world`); boxes thinner than a cell are widened to one cell
        so that no wall vanishes. Everything else inside the bounds is free.
        """
        if not (np.isfinite(resolution_m) and resolution_m > 0.0):
            raise InputError(
                f"resolution must be a positive number of metres, got {resolution_m!r}",
                field="resolution",
            )
        x0, y0, x1, y1 = world.bounds
        w = max(1, int(np.ceil((x1 - x0) / resolution_m - 1e-9)))
        h = max(1, int(np.ceil((y1 - y0) / resolution_m - 1e-9)))
        grid = cls(np.zeros((h, w), np.int8), resolution_m, np.array([x0, y0, 0.0]))
        occupied, unknown = box_cover(world, grid.cell_centers(), resolution_m)
        cells = np.where(occupied, OCCUPIED, np.where(unknown, UNKNOWN, FREE)).astype(np.int8)
        return cls(cells, resolution_m, grid.origin)

    def to_world(self, name: str) -> World:
        """Turn the grid into a :class:`World` whose boxes cover its occupied and unknown cells.

        Occupied cells become boxes of kind ``map``. Unknown cells become boxes of kind
        :data:`~worlds.world.UNKNOWN_KIND`: solid for the simulated robot (it cannot drive
        into space the map does not know) but no ray target (the lidar sees only what the
        map knows), and rasterised back as UNKNOWN by :meth:`from_world`, so
        ``from_world(to_world(g))`` gives ``g``'s cells back for an unrotated grid.

        Horizontal runs of cells are found per row and runs with the same column span in
        consecutive rows merge into one rectangle, so a straight wall becomes one box.
        """
        res, origin = self.resolution_m, self.origin
        boxes = merged_boxes(self.occupied, res, origin, "map") + merged_boxes(
            self.unknown, res, origin, UNKNOWN_KIND
        )
        h, w = self.shape
        corners = transform_points(origin, [[0, 0], [w * res, 0], [w * res, h * res], [0, h * res]])
        bounds = (*corners.min(axis=0), *corners.max(axis=0))
        return World(name=name, bounds=tuple(float(b) for b in bounds), obstacles=boxes)

    def save(self, yaml_path: str | Path) -> Path:
        """Write a ROS ``map_server`` map: ``NAME.yaml`` beside ``NAME.pgm`` (trinary levels).

        Free cells are written as 254, occupied as 0 and unknown as 205, with the thresholds
        of ``map_saver`` so that ``map_server`` reads the same cells back.
        """
        pixels = np.full(self.shape, PGM_UNKNOWN, np.uint8)
        pixels[self.free] = PGM_FREE
        pixels[self.occupied] = PGM_OCCUPIED
        return write_map(yaml_path, pixels, self.resolution_m, self.origin)


# map_saver's trinary levels and thresholds: p = (255 - v) / 255 puts 205 between them.
PGM_FREE = 254
PGM_OCCUPIED = 0
PGM_UNKNOWN = 205
SAVE_OCCUPIED_THRESH = 0.65
SAVE_FREE_THRESH = 0.196


# The map_server modes this module reads and writes, with nav2's rules (nav2_map_server
# map_io): with ``p = (255 - v) / 255`` (``v / 255`` when negated) of the grey level ``v``,
# ``trinary`` gives OCCUPIED for ``p > occupied_thresh``, FREE for ``p < free_thresh`` and
# UNKNOWN otherwise; ``scale`` gives UNKNOWN for a pixel that is not opaque, OCCUPIED and
# FREE by the same thresholds and ``rint(100 (p - free) / (occupied - free))`` in between;
# ``raw`` takes the grey level itself as the value, UNKNOWN above 100.
MAP_MODES = ("trinary", "scale", "raw")
# Largest cell value of nav_msgs/OccupancyGrid; raw pixels above it read as unknown.
MAX_OCCUPANCY = 100


def write_map(
    yaml_path: str | Path,
    pixels: ArrayLike,
    resolution_m: float,
    origin: ArrayLike,
    mode: str = "trinary",
    occupied_thresh: float = SAVE_OCCUPIED_THRESH,
    free_thresh: float = SAVE_FREE_THRESH,
) -> Path:
    """Write a ROS ``map_server`` map: ``NAME.pgm`` and the ``NAME.yaml`` that points to it.

    The one writer of map files: :meth:`OccupancyGrid.save` and the alignability cost
    layers go through it.

    Args:
        yaml_path: The YAML to write; the image goes beside it with suffix ``.pgm``.
        pixels: ``(H, W)`` uint8 grey levels, row 0 at the bottom (flipped on writing,
            as image files store rows top-down). In ``trinary`` and ``scale`` mode
            ``map_server`` reads a pixel ``v`` as the occupancy probability
            ``p = (255 - v) / 255`` (``negate`` 0); in ``raw`` mode ``v`` is the cell value.
        resolution_m: Cell side (m).
        origin: ``(3,)`` world pose of the lower-left corner of cell ``(0, 0)``.
        mode: One of :data:`MAP_MODES`.
        occupied_thresh: ``p`` above which ``map_server`` calls a cell occupied.
        free_thresh: ``p`` below which it calls a cell free.

    Returns:
        The YAML path.
    """
    _check_mode(mode, None)
    yaml_path = Path(yaml_path)
    yaml_path.parent.mkdir(parents=True, exist_ok=True)
    image_path = yaml_path.with_suffix(".pgm")
    Image.fromarray(np.asarray(pixels, np.uint8)[::-1]).save(image_path)
    doc = {
        "image": image_path.name,
        "mode": mode,
        "resolution": float(resolution_m),
        "origin": [float(v) for v in np.asarray(origin, dtype=float).reshape(3)],
        "negate": 0,
        "occupied_thresh": occupied_thresh,
        "free_thresh": free_thresh,
    }
    yaml_path.write_text(yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))
    return yaml_path


def _check_mode(mode: str, source: Path | None) -> None:
    if mode not in MAP_MODES:
        raise InputError(
            f"map mode {mode!r} is not supported",
            source=source,
            field="mode",
            hint=f"use one of {', '.join(MAP_MODES)}",
        )


class _MapYaml(BaseModel):
    model_config = ConfigDict(extra="ignore", allow_inf_nan=False)
    image: str
    resolution: float = Field(gt=0.0)
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    negate: int = 0
    occupied_thresh: float = SAVE_OCCUPIED_THRESH
    free_thresh: float = SAVE_FREE_THRESH
    mode: str = "trinary"


@dataclass(frozen=True, eq=False)
class MapValues:
    """A map file's cells as ``nav_msgs/OccupancyGrid`` values, what ``map_server`` serves.

    Args:
        values: ``(H, W)`` int8, ``-1`` (unknown) or ``0 .. 100``; row 0 at the bottom.
        resolution_m: Cell side (m).
        origin: ``(3,)`` world pose of the lower-left corner of cell ``(0, 0)``.
        mode: The file's ``map_server`` mode.
    """

    values: NDArray[np.int8]
    resolution_m: float
    origin: NDArray[np.float64]
    mode: str


def load_map_values(yaml_path: str | Path) -> MapValues:
    """Read a ROS ``map_server`` map (YAML + image) into the cell values ``map_server`` serves.

    Every mode of :data:`MAP_MODES` with nav2's rules, ``negate``, thresholds and origin;
    what a cost layer written by :meth:`quality.alignability.layers.AlignabilityMap.save_layer`
    reads back with.

    Raises:
        InputError: Naming the file and the field (missing image, bad mode or thresholds).
    """
    yaml_path = Path(yaml_path)
    doc = read_yaml(yaml_path)
    try:
        m = _MapYaml.model_validate(doc)
    except ValidationError as exc:
        raise InputError.from_validation(exc, yaml_path, show_input=False) from None
    _check_mode(m.mode, yaml_path)
    try:
        values = _image_values(
            yaml_path.parent / m.image, m.mode, bool(m.negate), m.occupied_thresh, m.free_thresh
        )
    except InputError as exc:
        raise InputError(exc.problem, source=yaml_path, field=exc.field, hint=exc.hint) from None
    values.setflags(write=False)
    return MapValues(values, m.resolution, np.asarray(m.origin, dtype=float), m.mode)


def load_map(yaml_path: str | Path) -> OccupancyGrid:
    """Load a ROS ``map_server`` map (YAML + PGM/PNG) as an occupancy grid.

    Honours the mode (:data:`MAP_MODES`), negate, thresholds and origin. A ``scale`` or
    ``raw`` map whose cells are all free, occupied or unknown loads as they are; one with
    cells in between (a cost layer) is refused, never read as trinary: read it with
    :func:`load_map_values`.

    Raises:
        InputError: Naming the file and the field.
    """
    m = load_map_values(yaml_path)
    between = (m.values > FREE) & (m.values < OCCUPIED)
    if between.any():
        raise InputError(
            f"{m.mode} map has {int(between.sum())} cells between free and occupied "
            f"(values 1..99), which an occupancy grid cannot hold",
            source=Path(yaml_path),
            field="mode",
            hint="it is a cost layer: read it with worlds.grid.load_map_values, or pass the "
            "robot's map instead",
        )
    return OccupancyGrid(m.values, m.resolution_m, m.origin)


def load_image(
    image_path: str | Path,
    resolution_m: float,
    origin: ArrayLike = (0.0, 0.0, 0.0),
    negate: bool = False,
    occupied_thresh: float = SAVE_OCCUPIED_THRESH,
    free_thresh: float = SAVE_FREE_THRESH,
) -> OccupancyGrid:
    """Load a map image with the ``map_server`` trinary rule.

    With ``p = (255 - v) / 255`` (or ``v / 255`` when ``negate``), a pixel is occupied if
    ``p > occupied_thresh``, free if ``p < free_thresh``, unknown otherwise. Colour images
    are averaged over their channels, as ``map_server`` does; alpha is ignored.
    """
    values = _image_values(image_path, "trinary", negate, occupied_thresh, free_thresh)
    return OccupancyGrid(values, resolution_m, np.asarray(origin, dtype=float))


def _image_values(
    image_path: str | Path, mode: str, negate: bool, occupied_thresh: float, free_thresh: float
) -> NDArray[np.int8]:
    """``(H, W)`` cell values of an image by a mode's rule (see :data:`MAP_MODES`), row 0 at
    the bottom."""
    image_path = Path(image_path)
    if not image_path.is_file():
        raise InputError(
            f"map image {str(image_path)!r} not found", field="image", hint="check the path"
        )
    if not 0.0 <= free_thresh <= occupied_thresh <= 1.0:
        raise InputError(
            f"need 0 <= free_thresh ({free_thresh}) <= occupied_thresh ({occupied_thresh}) <= 1",
            field="free_thresh",
        )
    try:
        with Image.open(image_path) as img:
            colour = img.mode in ("RGB", "RGBA", "P", "LA", "PA")
            pixels = np.asarray(img.convert("RGBA" if colour else "L"))
    except OSError as exc:
        raise InputError(f"cannot read image: {exc}", field="image") from None
    value = pixels[..., :3].mean(axis=-1) if pixels.ndim == 3 else pixels.astype(float)
    if mode == "raw":
        grey = np.rint(value)
        cells = np.where(grey <= MAX_OCCUPANCY, grey, UNKNOWN).astype(np.int8)
        return cells[::-1]
    p = value / 255.0 if negate else (255.0 - value) / 255.0
    cells = np.full(p.shape, UNKNOWN, np.int8)
    if mode == "scale":
        span = max(occupied_thresh - free_thresh, np.finfo(float).tiny)
        between = np.rint(MAX_OCCUPANCY * (p - free_thresh) / span)
        cells = np.clip(between, 0, MAX_OCCUPANCY).astype(np.int8)
    cells[p > occupied_thresh] = OCCUPIED
    cells[p < free_thresh] = FREE
    if mode == "scale" and pixels.ndim == 3:
        cells[pixels[..., 3] != 255] = UNKNOWN
    return cells[::-1]


def known_free_space(grid: OccupancyGrid) -> OccupancyGrid:
    """The grid with free cells outside its largest 4-connected free region made UNKNOWN.

    A map's free space is where the robot can be: islands of free cells that the main
    region does not reach (free speckles in unknown space, a room seen through a window)
    are as unreachable as unknown space, so they are marked unknown too.
    """
    from scipy import ndimage

    labels, count = ndimage.label(grid.free)
    if count <= 1:
        return grid
    sizes = np.bincount(labels.reshape(-1))[1:]
    main = labels == 1 + int(np.argmax(sizes))
    cells = np.where(grid.free & ~main, UNKNOWN, grid.cells).astype(np.int8)
    return OccupancyGrid(cells, grid.resolution_m, grid.origin)


def surface_view(grid: OccupancyGrid) -> OccupancyGrid:
    """The map a range sensor would build of ``grid``: obstacle interiors turned unknown.

    A rasterised world has solid obstacles, but a laser only ever sees their surfaces:
    occupied cells that touch a free cell (8-neighbourhood) stay occupied, the others
    become unknown, as behind the walls of a real map.
    """
    from scipy import ndimage

    seen = ndimage.binary_dilation(grid.free, structure=np.ones((3, 3), bool))
    cells = grid.cells.copy()
    cells[grid.occupied & ~seen] = UNKNOWN
    return OccupancyGrid(cells, grid.resolution_m, grid.origin)
