"""Alignability maps: every per-pose metric as a layer over the free cells of a grid.

:func:`build_alignability_map` ray casts the robot's lidar (``worlds.raycast``) from the
centre of every free layer cell, at several headings where the lidar does not see all
around, and evaluates the metrics of :mod:`quality.alignability.metrics` and
:mod:`quality.alignability.ndt` on those expected scans
(``testbed.experiments.alignability_layers`` caches them on disk, keyed by a hash of
everything the layers depend on). An :class:`AlignabilityMap` samples its layers at world
points (:meth:`AlignabilityMap.value_at`), turns a layer into a planner cost in [0, 1] with
the ramps of :mod:`quality.alignability.cost_ramps` (:meth:`AlignabilityMap.to_costmap`,
:func:`costmap_for_grid`) and saves itself as NPZ and as nav2 ``map_server`` files whose
never-evaluated cells are unknown (:meth:`AlignabilityMap.save_layer`,
:func:`~quality.alignability.nav2.nav2_parameters`).

Only known free cells are evaluated: a map's unknown space, and free islands the robot
cannot reach, are UNKNOWN cells of the world's grid (``worlds.catalog``). Cells that are
not evaluated (occupied, unknown or outside the map) hold the value of a pose that sees
nothing in memory: overlap 0, alpha 0, every std at its cap, the NDT trace at twice the
squared cap and the log-determinant at that of the caps. So no layer holds NaN and a
planner's cost treats walls as the worst places to localise; :attr:`AlignabilityMap.
evaluated` tells them apart, figures leave them uncoloured and exported layers mark
them unknown.
"""

from __future__ import annotations

import math
import zipfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from quality.alignability.cost_ramps import CostmapConfig
from quality.alignability.metrics import (
    MetricConfig,
    NormalField,
    covariance_metrics,
    cramer_rao_covariance,
    nobili_alpha,
    overlap,
    resolve_range_std,
    scan_geometry,
)
from quality.alignability.ndt import MapNDT, NDTConfig, covariance_at
from quality.alignability.sampling import sample_layer
from worlds.config import Count, PositiveFloat, stage
from worlds.errors import InputError
from worlds.grid import FREE, UNKNOWN, OccupancyGrid, write_map
from worlds.lidar import LidarSpec
from worlds.raycast import raycast
from worlds.raycast_table import RangeTable, load_or_build
from worlds.se2 import as_poses, inverse, transform_points

# The layers, in figure order, and whether a higher value means better alignability.
LAYERS: dict[str, bool] = {
    "overlap": True,
    "alpha_nobili": True,
    "crb_pos_std_m": False,
    "crb_yaw_std_rad": False,
    "ndt_trace_m2": False,
    "ndt_pos_std_m": False,
    "ndt_yaw_std_rad": False,
    "ndt_logdet": False,
}
# Headings per cell for a lidar that does not see all around.
DEFAULT_HEADINGS = 8
# Cells evaluated per batch: bounds the memory of the (poses, beams) arrays and sets how
# often ``progress`` is called. Results do not depend on it.
CHUNK_CELLS = 256

# ``progress(cells_done, cells_total)`` after every batch of cells.
Progress = Callable[[int, int], None]


@stage("alignability")
class AlignabilityConfig:
    """How an alignability map is built.

    Args:
        resolution_m: Side of a layer cell (m); metrics are evaluated at cell centres.
        headings: Headings per cell, evenly spaced from 0; ``None`` is 1 for a lidar that
            sees all around and :data:`DEFAULT_HEADINGS` otherwise.
        heading_aggregate: ``mean`` over the headings, or ``worst`` (the least
            alignable heading: the minimum of overlap and alpha, the maximum of stds).
        metrics: Per-pose metric parameters.
        ndt: NDT parameters (the covariance uses the finest resolution).
        caster, table_angle_bins: Cast scans ``exact`` or by a lookup ``table`` of these bins.
    """

    resolution_m: PositiveFloat = 0.5
    headings: Count | None = None
    heading_aggregate: Literal["mean", "worst"] = "mean"
    metrics: MetricConfig = field(default_factory=MetricConfig)
    ndt: NDTConfig = field(default_factory=NDTConfig)
    caster: Literal["exact", "table"] = "exact"
    table_angle_bins: Count = 360

    def heading_count(self, lidar: LidarSpec) -> int:
        if self.headings is not None:
            return self.headings
        return 1 if lidar.full_circle else DEFAULT_HEADINGS


def fill_values(config: MetricConfig) -> dict[str, float]:
    """Each layer's value for a pose that sees nothing (and for non-evaluated cells)."""
    cap, yaw_cap = config.std_cap_m, config.yaw_std_cap_rad
    return {
        "overlap": 0.0,
        "alpha_nobili": 0.0,
        "crb_pos_std_m": cap,
        "crb_yaw_std_rad": yaw_cap,
        "ndt_trace_m2": 2.0 * cap**2,
        "ndt_pos_std_m": cap,
        "ndt_yaw_std_rad": yaw_cap,
        "ndt_logdet": math.log(cap**4 * yaw_cap**2),
    }


@dataclass(frozen=True, eq=False)
class MapContext:
    """What evaluating metrics against one map needs, built once per map.

    Args:
        grid: The robot's map.
        lidar: The sensor.
        config: The metric and NDT parameters.
        normals: The map's normal field.
        ndt: The map's NDT.
        range_std_m: Range noise of the Cramér-Rao bound (m).
        table: The grid's lookup table (``caster: table``); ``None`` casts exactly.
    """

    grid: OccupancyGrid
    lidar: LidarSpec
    config: AlignabilityConfig
    normals: NormalField
    ndt: MapNDT
    range_std_m: float
    table: RangeTable | None = None

    @classmethod
    def build(cls, grid: OccupancyGrid, lidar: LidarSpec, config: AlignabilityConfig) -> MapContext:
        """Normal field, NDT (and lookup table, for ``caster: table``) of a grid.

        Raises:
            InputError: A noise-free lidar without ``range_std_m``, or a map without
                occupied cells.
        """
        sigma = resolve_range_std(lidar.range_noise_std_m, config.metrics)
        normals = NormalField.from_grid(grid, config.metrics.normal_smoothing_cells)
        table = load_or_build(grid, config.table_angle_bins) if config.caster == "table" else None
        return cls(grid, lidar, config, normals, MapNDT.from_grid(grid, config.ndt), sigma, table)


def pose_metrics(
    context: MapContext, poses_world: ArrayLike, ranges_m: ArrayLike | None = None
) -> dict[str, NDArray[np.float64]]:
    """Every layer's metric at a batch of poses.

    Args:
        context: The map.
        poses_world: ``(P, 3)`` sensor poses in the world frame.
        ranges_m: ``(P, B)`` measured ranges at those poses (``inf``/``nan`` no return),
            e.g. real scans placed at the estimated pose; ``None`` ray casts the
            expected scans from the map (with its lookup table when the context has one).

    Returns:
        ``{layer: (P,) values}`` for every name in :data:`LAYERS`. A scan without returns
        (or without beams) gives the values of :func:`fill_values`. The NDT covariance is
        evaluated at the given poses, without registering the scans first.
    """
    try:
        poses = as_poses(poses_world).reshape(-1, 3)
    except ValueError as exc:
        raise InputError(str(exc), field="poses") from None
    lidar = context.lidar
    angles = lidar.angles()
    if ranges_m is None:
        table = context.table  # either gives (P, B) ranges for (P, 3) poses
        r = raycast(context.grid, poses, lidar) if table is None else table.cast(poses, lidar)
    else:
        r = np.asarray(ranges_m, dtype=float).reshape(len(poses), -1)
        if r.shape[1] != angles.size:
            raise InputError(
                f"{r.shape[1]} ranges per scan for a lidar of {angles.size} beams",
                field="ranges_m",
            )
    # A range of 0 means the sensor sits inside an obstacle: no usable return.
    r = np.where(r > 0.0, r, np.inf)
    mc = context.config.metrics
    geo = scan_geometry(context.normals, poses, r, angles, mc)
    crb = covariance_metrics(cramer_rao_covariance(geo, context.range_std_m, mc), mc)
    returned = np.isfinite(r)
    r0 = np.where(returned, r, 0.0)
    points = np.stack([r0 * np.cos(angles), r0 * np.sin(angles)], axis=-1)
    points = np.where(returned[..., None], points, np.nan)
    ndt = covariance_metrics(covariance_at(context.ndt, points, poses, context.config.ndt, mc), mc)
    return {
        "overlap": overlap(geo),
        "alpha_nobili": nobili_alpha(geo, mc),
        "crb_pos_std_m": crb.pos_std_m,
        "crb_yaw_std_rad": crb.yaw_std_rad,
        "ndt_trace_m2": ndt.trace_m2,
        "ndt_pos_std_m": ndt.pos_std_m,
        "ndt_yaw_std_rad": ndt.yaw_std_rad,
        "ndt_logdet": ndt.logdet,
    }


@dataclass(frozen=True, eq=False)
class AlignabilityMap:
    """Alignability layers over a grid's extent.

    Args:
        layers: ``{name: (h, w) float64}``, every value finite; row 0 at the bottom,
            as in :class:`~worlds.grid.OccupancyGrid`.
        resolution_m: Layer cell side (m).
        origin: ``(3,)`` world pose of the lower-left corner of cell ``(0, 0)``.
        evaluated: ``(h, w)`` cells whose centre is free and where metrics were computed.
        fill: ``{name: value}`` held by the other cells (see :func:`fill_values`).
    """

    layers: Mapping[str, NDArray[np.float64]]
    resolution_m: float
    origin: NDArray[np.float64]
    evaluated: NDArray[np.bool_]
    fill: Mapping[str, float]

    def __post_init__(self) -> None:
        layers = {}
        for name, values in self.layers.items():
            a = np.array(values, dtype=float)
            if a.shape != np.shape(self.evaluated) or not np.all(np.isfinite(a)):
                raise InputError(
                    f"layer {name!r} must be a finite {np.shape(self.evaluated)} array",
                    field=f"layers.{name}",
                )
            a.setflags(write=False)
            layers[name] = a
        evaluated = np.array(self.evaluated, dtype=bool)
        evaluated.setflags(write=False)
        object.__setattr__(self, "layers", MappingProxyType(layers))
        object.__setattr__(self, "evaluated", evaluated)
        object.__setattr__(self, "origin", as_poses(self.origin).reshape(3).copy())
        object.__setattr__(self, "fill", MappingProxyType({k: float(self.fill[k]) for k in layers}))

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self.layers)

    @property
    def shape(self) -> tuple[int, int]:
        return self.evaluated.shape  # type: ignore[return-value]

    def layer(self, name: str) -> NDArray[np.float64]:
        """One layer, ``(h, w)``; :class:`InputError` for an unknown name."""
        if name not in self.layers:
            raise InputError(
                f"unknown layer {name!r}", field="layer", hint=f"layers: {', '.join(self.names)}"
            )
        return self.layers[name]

    def value_at(
        self, name: str, points_xy: ArrayLike, method: str = "bilinear"
    ) -> NDArray[np.float64]:
        """A layer at world points, ``(...)`` for points ``(..., 2)``.

        ``bilinear`` interpolates between the four surrounding cell centres, weighting
        only evaluated cells (so a point beside a wall is not dragged towards the
        wall's fill value); ``nearest`` takes the cell the point lies in. A point with no
        evaluated cell around it, or outside the map, gets the fill value.
        """
        if method not in ("bilinear", "nearest"):
            raise InputError(
                f"unknown method {method!r}", field="method", hint="use bilinear or nearest"
            )
        values = self.layer(name)
        p = np.asarray(points_xy, dtype=float)
        g = transform_points(inverse(self.origin), p.reshape(-1, 2)) / self.resolution_m
        out = sample_layer(
            values, self.evaluated, np.ascontiguousarray(g), self.fill[name], method == "nearest"
        )
        return out.reshape(p.shape[:-1])

    def to_costmap(self, name: str, config: CostmapConfig | None = None) -> NDArray[np.float64]:
        """A layer as a planner cost ``(h, w)`` in [0, 1] (low alignability -> high cost)."""
        return (config or CostmapConfig()).ramp(name)(self.layer(name))

    def save(self, path: str | Path) -> Path:
        """Write the NPZ: one array per layer, plus ``resolution``, ``origin``, ``layers``
        (the names), ``evaluated`` and ``fill`` (fill values in layer order)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(
            path,
            **dict(self.layers),
            resolution=np.float64(self.resolution_m),
            origin=self.origin,
            layers=np.array(self.names),
            evaluated=self.evaluated,
            fill=np.array([self.fill[n] for n in self.names]),
        )
        return path

    @classmethod
    def load(cls, path: str | Path) -> AlignabilityMap:
        """Read an NPZ written by :meth:`save`.

        Raises:
            InputError: A missing, unreadable or incomplete file.
        """
        path = Path(path)
        if not path.is_file():
            raise InputError("file not found", source=path, hint="check the path")
        try:
            with np.load(path, allow_pickle=False) as data:
                names = [str(n) for n in data["layers"]]
                fill = data["fill"]
                return cls(
                    layers={n: data[n] for n in names},
                    resolution_m=float(data["resolution"]),
                    origin=data["origin"],
                    evaluated=data["evaluated"],
                    fill=dict(zip(names, fill.tolist(), strict=True)),
                )
        except (OSError, EOFError, KeyError, ValueError, zipfile.BadZipFile) as exc:
            if isinstance(exc, InputError):
                raise exc.within(path) from None
            raise InputError(
                f"not an alignability map: {exc}", source=path, hint="rebuild it"
            ) from None

    def layer_values(self, name: str, config: CostmapConfig | None = None) -> NDArray[np.int8]:
        """A layer's cost as ``nav_msgs/OccupancyGrid`` values ``(h, w)`` int8.

        Evaluated cells hold ``rint(NAV2_COST_SCALE * cost)`` in ``0 .. 99`` (see
        :data:`NAV2_COST_SCALE`); cells never evaluated (walls, unknown space, outside the
        robot's free space) hold ``-1``, unknown.
        """
        values = np.rint(NAV2_COST_SCALE * self.to_costmap(name, config)).astype(np.int8)
        return np.where(self.evaluated, values, UNKNOWN).astype(np.int8)

    def save_layer(
        self, name: str, yaml_path: str | Path, config: CostmapConfig | None = None
    ) -> Path:
        """Write one layer's cost as a nav2 ``map_server`` map in ``raw`` mode.

        The PGM's grey level is the cell's value (:meth:`layer_values`), and 255 where the
        layer was never evaluated: ``map_server`` in ``raw`` mode serves the grey level
        as the occupancy value, unknown above 100. A costmap static layer with
        ``trinary_costmap: false`` turns value ``v`` into cost ``254 v / 100``, so the
        least alignable cell (99) costs 251, below nav2's inscribed (253) and lethal (254)
        costs, and the never-evaluated cells are NO_INFORMATION, not lethal
        (:func:`nav2_parameters` sets such a layer up). ``worlds.grid.load_map_values``
        reads the values back exactly; :func:`costs_from_values` turns them into costs.
        """
        values = self.layer_values(name, config)
        pixels = np.where(values == UNKNOWN, RAW_UNKNOWN_PIXEL, values).astype(np.uint8)
        return write_map(yaml_path, pixels, self.resolution_m, self.origin, mode="raw")


# Evaluated cells' cost in [0, 1] goes to nav2 occupancy values rint(99 cost): 99 is one
# below nav2's lethal threshold (a static layer's lethal_cost_threshold defaults to 100),
# so low alignability is expensive but never an obstacle.
NAV2_COST_SCALE = 99
# The grey level of a never-evaluated cell in a raw-mode layer image: above 100, unknown.
RAW_UNKNOWN_PIXEL = 255


def costmap_for_grid(
    amap: AlignabilityMap,
    grid: OccupancyGrid,
    layer: str,
    config: CostmapConfig | None = None,
    method: str = "bilinear",
) -> NDArray[np.float64]:
    """A layer's cost sampled at every cell centre of ``grid``: ``(H, W)`` in [0, 1].

    The plain array a planner takes, in the geometry of the robot's map (same shape,
    resolution and origin as ``grid``).
    """
    ramp = (config or CostmapConfig()).ramp(layer)
    return ramp(amap.value_at(layer, grid.cell_centers(), method))


def layer_cells(
    grid: OccupancyGrid, resolution_m: float
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Centres ``(h, w, 2)`` of the layer cells over a grid and which of them are free."""
    width_m, height_m = grid.size_m
    w = max(1, math.ceil(width_m / resolution_m - 1e-9))
    h = max(1, math.ceil(height_m / resolution_m - 1e-9))
    iy, ix = np.mgrid[0:h, 0:w]
    local = (np.stack([ix, iy], axis=-1) + 0.5) * resolution_m
    centres = transform_points(grid.origin, local.reshape(-1, 2)).reshape(h, w, 2)
    # A centre beyond the grid's edge reads UNKNOWN, so it is not free.
    return centres, grid.values_at(centres) == FREE


def build_alignability_map(
    grid: OccupancyGrid,
    lidar: LidarSpec,
    config: AlignabilityConfig | None = None,
    progress: Progress | None = None,
) -> AlignabilityMap:
    """Evaluate every metric at the free cells of a grid.

    Args:
        grid: The robot's map; rays stop at its OCCUPIED cells.
        lidar: The robot's lidar: beams, field of view, maximum range and range noise
            (the Cramér-Rao bound's sigma unless the config sets one).
        config: Layer resolution, headings and metric parameters.
        progress: Called as ``progress(cells_done, cells_total)`` after each batch.

    Raises:
        InputError: No free cell at the layer resolution, a map without occupied
            cells, or a noise-free lidar without ``range_std_m``.
    """
    config = config or AlignabilityConfig()
    centres, free = layer_cells(grid, config.resolution_m)
    if not free.any():
        raise InputError(
            f"the grid has no free cell at {config.resolution_m:g} m",
            field="grid",
            hint="use a map with free space, or a finer alignability resolution",
        )
    context = MapContext.build(grid, lidar, config)
    n_head = config.heading_count(lidar)
    yaws = 2.0 * math.pi * np.arange(n_head) / n_head
    xy = centres[free]
    fill = fill_values(config.metrics)
    per_cell: dict[str, list[NDArray[np.float64]]] = {name: [] for name in LAYERS}
    for lo in range(0, len(xy), CHUNK_CELLS):
        chunk = xy[lo : lo + CHUNK_CELLS]
        poses = np.column_stack([np.repeat(chunk, n_head, axis=0), np.tile(yaws, len(chunk))])
        values = pose_metrics(context, poses)
        for name, higher_better in LAYERS.items():
            v = values[name].reshape(len(chunk), n_head)
            if config.heading_aggregate == "mean":
                per_cell[name].append(v.mean(axis=1))
            else:
                per_cell[name].append(v.min(axis=1) if higher_better else v.max(axis=1))
        if progress is not None:
            progress(min(lo + CHUNK_CELLS, len(xy)), len(xy))
    layers = {}
    for name in LAYERS:
        layer = np.full(free.shape, fill[name])
        layer[free] = np.concatenate(per_cell[name])
        layers[name] = layer
    return AlignabilityMap(layers, config.resolution_m, grid.origin, free, fill)
