"""Alignability layers of a map, cached on disk, and their results folder.

:func:`load_or_build` returns a map's :class:`~quality.alignability.layers.AlignabilityMap`
from the cache when everything the layers depend on (grid cells and geometry, lidar,
configuration: :func:`cache_key`) is unchanged, and builds and stores it otherwise.
:func:`save_outputs` writes the NPZ, one ROS map per layer's cost and the figure;
:func:`alignability_layers` does both for a world and reports what it did.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from types import MappingProxyType

import numpy as np
import yaml

from quality.alignability.cost_ramps import CostmapConfig
from quality.alignability.layers import (
    AlignabilityConfig,
    AlignabilityMap,
    Progress,
    build_alignability_map,
)
from quality.alignability.nav2 import nav2_parameters
from worlds.errors import InputError
from worlds.grid import OccupancyGrid
from worlds.lidar import SIMULATION_FIELDS, LidarSpec
from worlds.world import World

# Bump when the metrics change, so that cached maps of older code are not reused.
CACHE_VERSION = 1
CACHE_APP_DIR = "risk-aware-testbed"


def cache_key(grid: OccupancyGrid, lidar: LidarSpec, config: AlignabilityConfig) -> str:
    """SHA-256 of everything a map depends on: grid cells and geometry, lidar, config."""
    h = hashlib.sha256()
    h.update(f"alignability-v{CACHE_VERSION}".encode())
    hash_grid_and_sensor(h, grid, lidar)
    h.update(json.dumps(hashed_config(config), sort_keys=True).encode())
    return h.hexdigest()


def hash_grid_and_sensor(h: hashlib._Hash, grid: OccupancyGrid, lidar: LidarSpec) -> None:
    """Feed ``h`` the grid's cells and geometry and the lidar (:func:`hashed_sensor`)."""
    h.update(np.ascontiguousarray(grid.cells).tobytes())
    h.update(np.array(grid.shape, np.int64).tobytes())
    h.update(np.array([grid.resolution_m, *grid.origin], np.float64).tobytes())
    h.update(json.dumps(hashed_sensor(lidar), sort_keys=True).encode())


def hashed_sensor(lidar: LidarSpec) -> dict:
    """The lidar as :func:`cache_key` hashes it: what it measures, not how the simulator
    casts it; without the mount when it is the centre, so that maps cached before the mount
    existed keep their keys."""
    sensor = {k: v for k, v in asdict(lidar).items() if k not in SIMULATION_FIELDS}
    if not lidar.mounted:
        del sensor["mount"]
    return sensor


def hashed_config(config: AlignabilityConfig) -> dict:
    """The config as :func:`cache_key` hashes it: without the table caster's fields for the
    exact caster, so that maps cached before the table existed keep their keys."""
    plain = asdict(config)
    if plain["caster"] == "exact":
        del plain["caster"], plain["table_angle_bins"]
    return plain


def cache_root() -> Path:
    """``$XDG_CACHE_HOME/risk-aware-testbed`` (``~/.cache`` without it): each cache of
    built layers or maps is a folder below it."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / CACHE_APP_DIR


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/risk-aware-testbed/alignability`` (``~/.cache`` without it)."""
    return cache_root() / "alignability"


@dataclass(frozen=True)
class CachedBuild:
    """A map from :func:`load_or_build` (or :func:`cached_map`) and where it came from.

    Args:
        map: The alignability map.
        cache_hit: Whether it was read from the cache instead of built.
        path: The cache file.
        seconds: Wall time of the load or the build (s).
    """

    map: AlignabilityMap
    cache_hit: bool
    path: Path
    seconds: float


def load_or_build(
    grid: OccupancyGrid,
    lidar: LidarSpec,
    config: AlignabilityConfig | None = None,
    cache_dir: str | Path | None = None,
    progress: Progress | None = None,
) -> CachedBuild:
    """The map from the cache when its inputs are unchanged, else built and cached.

    Args:
        grid, lidar, config, progress: As :func:`build_alignability_map`.
        cache_dir: Folder of the cache (default :func:`default_cache_dir`). A cache file
            that cannot be read is rebuilt and overwritten.
    """
    config = config or AlignabilityConfig()
    folder = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    path = folder / f"{cache_key(grid, lidar, config)}.npz"
    return cached_map(path, lambda: build_alignability_map(grid, lidar, config, progress))


def cached_map(path: Path, build: Callable[[], AlignabilityMap]) -> CachedBuild:
    """The map cached at ``path``, or ``build()`` stored there when there is none (or it
    cannot be read, then overwritten)."""
    t0 = time.perf_counter()
    if path.is_file():
        try:
            amap = AlignabilityMap.load(path)
        except InputError:
            pass
        else:
            return CachedBuild(amap, True, path, time.perf_counter() - t0)
    amap = build()
    path.parent.mkdir(parents=True, exist_ok=True)
    # Write beside the target and rename, so a reader never sees half a file.
    partial = path.with_name(f"{path.stem}.{os.getpid()}.partial.npz")
    amap.save(partial)
    partial.replace(path)
    return CachedBuild(amap, False, path, time.perf_counter() - t0)


def save_outputs(
    amap: AlignabilityMap,
    grid: OccupancyGrid,
    out_dir: str | Path,
    title: str = "",
    config: CostmapConfig | None = None,
    stem: str = "alignability",
) -> dict[str, Path]:
    """Write a map's results folder.

    Files: ``<stem>.npz`` (:meth:`AlignabilityMap.save`), ``layers/<name>.pgm`` and
    ``.yaml`` per layer, nav2 ``map_server`` files in ``raw`` mode
    (:meth:`AlignabilityMap.save_layer`), ``layers/nav2_params.yaml`` to serve them and
    read them into a costmap (:func:`~quality.alignability.nav2.nav2_parameters`) and
    ``<stem>.png`` (:func:`testbed.figures.alignability.plot_layers`). Returns the
    paths by name (``npz``, ``figure``, ``nav2_params``, each layer).
    """
    from testbed.figures.alignability import plot_layers  # matplotlib: only when writing

    out = Path(out_dir)
    paths = {"npz": amap.save(out / f"{stem}.npz")}
    layers = {
        name: amap.save_layer(name, out / "layers" / f"{name}.yaml", config) for name in amap.names
    }
    paths.update(layers)
    params = out / "layers" / "nav2_params.yaml"
    params.write_text(yaml.safe_dump(nav2_parameters(layers), sort_keys=False))
    paths["nav2_params"] = params
    paths["figure"] = plot_layers(amap, grid, out / f"{stem}.png", title, config)
    return paths


@dataclass(frozen=True)
class LayerStats:
    """One layer's values over the evaluated cells."""

    min: float
    median: float
    max: float


@dataclass(frozen=True)
class LayersReport:
    """What :func:`alignability_layers` built and wrote.

    Args:
        world: The world's name.
        shape: ``(h, w)`` layer cells.
        resolution_m: Layer cell side (m).
        cells_evaluated: Cells whose centre is free, where the metrics were computed.
        cache_hit: Whether the map was read from the cache.
        cache_file: The cache file.
        seconds: Wall time of the load or the build (s).
        layers: Each layer's statistics, in layer order.
        outputs: The files written (:func:`save_outputs`), by name.
    """

    world: str
    shape: tuple[int, int]
    resolution_m: float
    cells_evaluated: int
    cache_hit: bool
    cache_file: Path
    seconds: float
    layers: Mapping[str, LayerStats]
    outputs: Mapping[str, Path]


def layer_stats(amap: AlignabilityMap) -> dict[str, LayerStats]:
    """Minimum, median and maximum of every layer over the evaluated cells."""
    out = {}
    for name in amap.names:
        v = amap.layer(name)[amap.evaluated]
        out[name] = LayerStats(float(v.min()), float(np.median(v)), float(v.max()))
    return out


def alignability_layers(
    world: World,
    lidar: LidarSpec,
    out_dir: str | Path,
    config: AlignabilityConfig | None = None,
    grid_resolution_m: float = 0.05,
    cache_dir: str | Path | None = None,
    progress: Progress | None = None,
) -> LayersReport:
    """A world's alignability layers, from the cache or built, and its results folder.

    Args:
        world: The world; rasterised at ``grid_resolution_m`` as the robot's map.
        lidar: The robot's lidar.
        out_dir: Results folder (:func:`save_outputs`).
        config: Layer resolution, headings and metrics.
        grid_resolution_m: Cell size of the map the rays are cast on (m).
        cache_dir, progress: As :func:`load_or_build`.
    """
    config = config or AlignabilityConfig()
    grid = OccupancyGrid.from_world(world, grid_resolution_m)
    built = load_or_build(grid, lidar, config, cache_dir=cache_dir, progress=progress)
    amap = built.map
    title = f"{world.name}: lidar {lidar.beams} beams, {lidar.max_range_m:g} m"
    paths = save_outputs(amap, grid, out_dir, title=title)
    return LayersReport(
        world=world.name,
        shape=amap.shape,
        resolution_m=amap.resolution_m,
        cells_evaluated=int(amap.evaluated.sum()),
        cache_hit=built.cache_hit,
        cache_file=built.path,
        seconds=built.seconds,
        layers=MappingProxyType(layer_stats(amap)),
        outputs=MappingProxyType(paths),
    )
