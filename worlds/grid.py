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
from worlds.se2 import as_poses, compose, inverse, transform_points
from worlds.world import Box, World, boxes_contain, read_yaml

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

    def inflate(self, radius_m: float) -> OccupancyGrid:
        """A new grid with every cell within ``radius_m`` of an occupied cell marked occupied."""
        if not radius_m >= 0.0:
            raise InputError(f"inflation radius must be >= 0, got {radius_m!r}", field="radius_m")
        cells = np.where(self.distance_field <= radius_m, OCCUPIED, self.cells)
        return OccupancyGrid(cells.astype(np.int8), self.resolution_m, self.origin)

    @classmethod
    def from_world(cls, world: World, resolution_m: float = 0.05) -> OccupancyGrid:
        """Rasterise a world over its bounds.

        A cell is occupied when its centre lies inside an obstacle; boxes thinner than a
        cell are widened to one cell so that no wall vanishes. Everything else inside the
        bounds is free.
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
        boxes = world.box_array()
        boxes[:, 3:5] = np.maximum(boxes[:, 3:5], resolution_m)
        centres = grid.cell_centers()
        occupied = np.zeros((h, w), bool)
        for box in boxes:
            # Test only the cells under the box's bounding square: a loop over boxes, not cells.
            reach = 0.5 * np.hypot(box[3], box[4])
            lo = np.floor((box[:2] - reach - (x0, y0)) / resolution_m).astype(int)
            hi = np.ceil((box[:2] + reach - (x0, y0)) / resolution_m).astype(int)
            ix0, iy0 = np.maximum(lo, 0)
            ix1, iy1 = np.minimum(hi, (w, h))
            window = centres[iy0:iy1, ix0:ix1].reshape(-1, 2)
            inside = boxes_contain(box[None, :], window)[0]
            occupied[iy0:iy1, ix0:ix1] |= inside.reshape(iy1 - iy0, ix1 - ix0)
        cells = np.where(occupied, OCCUPIED, FREE).astype(np.int8)
        return cls(cells, resolution_m, grid.origin)

    def to_world(self, name: str, unknown_as_occupied: bool = False) -> World:
        """Turn the grid into a :class:`World` whose boxes cover the occupied cells.

        Horizontal runs of occupied cells are found per row and runs with the same column
        span in consecutive rows merge into one rectangle, so a straight wall becomes one
        box. Free cells become free space; unknown cells too unless ``unknown_as_occupied``.
        """
        solid = self.occupied | (self.unknown if unknown_as_occupied else False)
        h, w = self.shape
        padded = np.zeros((h, w + 2), np.int8)
        padded[:, 1:-1] = solid
        edges = np.diff(padded, axis=1)
        start_rows, start_cols = np.nonzero(edges == 1)
        _, end_cols = np.nonzero(edges == -1)  # same row order as the starts
        # Group runs by column span, then by consecutive rows: each group is one rectangle.
        order = np.lexsort((start_rows, end_cols, start_cols))
        rows, c0, c1 = start_rows[order], start_cols[order], end_cols[order]
        new_rect = np.ones(len(rows), bool)
        new_rect[1:] = (c0[1:] != c0[:-1]) | (c1[1:] != c1[:-1]) | (rows[1:] != rows[:-1] + 1)
        rect_id = np.cumsum(new_rect) - 1
        first = np.nonzero(new_rect)[0]
        n_rows = np.bincount(rect_id)
        r0, col0, col1 = rows[first], c0[first], c1[first]
        res = self.resolution_m
        centres_grid = np.stack([(col0 + col1) / 2.0 * res, (r0 + n_rows / 2.0) * res], axis=-1)
        centres = transform_points(self.origin, centres_grid)
        yaw = float(self.origin[2])
        obstacles = tuple(
            Box(float(cx), float(cy), yaw, float(lx), float(ly), "map")
            for (cx, cy), lx, ly in zip(centres, (col1 - col0) * res, n_rows * res, strict=True)
        )
        corners = transform_points(
            self.origin, [[0, 0], [w * res, 0], [w * res, h * res], [0, h * res]]
        )
        bounds = (*corners.min(axis=0), *corners.max(axis=0))
        return World(name=name, bounds=tuple(float(b) for b in bounds), obstacles=obstacles)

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


# The map_server modes this module reads and writes.
MAP_MODES = ("trinary", "scale")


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
            as image files store rows top-down). ``map_server`` reads a pixel ``v`` as
            the occupancy probability ``p = (255 - v) / 255`` (``negate`` 0).
        resolution_m: Cell side (m).
        origin: ``(3,)`` world pose of the lower-left corner of cell ``(0, 0)``.
        mode: ``trinary`` or ``scale`` (see :data:`MAP_MODES`).
        occupied_thresh: ``p`` above which ``map_server`` calls a cell occupied.
        free_thresh: ``p`` below which it calls a cell free.

    Returns:
        The YAML path.
    """
    if mode not in MAP_MODES:
        raise InputError(
            f"map mode {mode!r} is not supported", field="mode", hint="use trinary or scale"
        )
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


class _MapYaml(BaseModel):
    model_config = ConfigDict(extra="ignore", allow_inf_nan=False)
    image: str
    resolution: float = Field(gt=0.0)
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    negate: int = 0
    occupied_thresh: float = SAVE_OCCUPIED_THRESH
    free_thresh: float = SAVE_FREE_THRESH
    mode: str = "trinary"


def load_map(yaml_path: str | Path) -> OccupancyGrid:
    """Load a ROS ``map_server`` map (YAML + PGM/PNG), honouring negate, thresholds and origin."""
    yaml_path = Path(yaml_path)
    doc = read_yaml(yaml_path)
    try:
        m = _MapYaml.model_validate(doc)
    except ValidationError as exc:
        raise InputError.from_validation(exc, yaml_path, show_input=False) from None
    if m.mode not in MAP_MODES:
        raise InputError(
            f"map mode {m.mode!r} is not supported",
            source=yaml_path,
            field="mode",
            hint="use trinary or scale",
        )
    try:
        return load_image(
            yaml_path.parent / m.image,
            resolution_m=m.resolution,
            origin=m.origin,
            negate=bool(m.negate),
            occupied_thresh=m.occupied_thresh,
            free_thresh=m.free_thresh,
        )
    except InputError as exc:
        raise InputError(exc.problem, source=yaml_path, field=exc.field, hint=exc.hint) from None


def load_image(
    image_path: str | Path,
    resolution_m: float,
    origin: ArrayLike = (0.0, 0.0, 0.0),
    negate: bool = False,
    occupied_thresh: float = SAVE_OCCUPIED_THRESH,
    free_thresh: float = SAVE_FREE_THRESH,
) -> OccupancyGrid:
    """Load a map image with the ``map_server`` rule.

    With ``p = (255 - v) / 255`` (or ``v / 255`` when ``negate``), a pixel is occupied if
    ``p > occupied_thresh``, free if ``p < free_thresh``, unknown otherwise. Colour images
    are averaged over their channels, as ``map_server`` does; alpha is ignored.
    """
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
            pixels = np.asarray(img.convert("RGBA" if img.mode in ("RGB", "RGBA", "P") else "L"))
    except OSError as exc:
        raise InputError(f"cannot read image: {exc}", field="image") from None
    value = pixels[..., :3].mean(axis=-1) if pixels.ndim == 3 else pixels.astype(float)
    p = value / 255.0 if negate else (255.0 - value) / 255.0
    cells = np.full(p.shape, UNKNOWN, np.int8)
    cells[p > occupied_thresh] = OCCUPIED
    cells[p < free_thresh] = FREE
    return OccupancyGrid(cells[::-1], resolution_m, np.asarray(origin, dtype=float))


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
