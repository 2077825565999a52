"""The occlusion layer of a map of dynamics, cached on disk and exported like the
alignability layers.

:func:`occlusion_map` puts :func:`quality.dynamics.layers.occlusion_layer` (the expected
share of the scan's wall returns that people hide) and, given an alignability cost on the
same cells, :func:`~quality.dynamics.layers.combined_cost` (the cost of the scan that
remains) into an :class:`~quality.alignability.layers.AlignabilityMap`, so that everything
that reads, samples, plots or exports alignability layers takes them too. Both layers are
already costs in ``[0, 1]``; :data:`OCCLUSION_RAMPS` passes them through unchanged.

:func:`load_or_build_occlusion` caches the map as
:func:`~testbed.experiments.alignability_layers.load_or_build` caches the alignability
layers: under the SHA-256 of everything it depends on (:func:`occlusion_cache_key`).
:func:`save_occlusion_outputs` writes the results folder: ``occlusion.npz``, one nav2
``map_server`` map per layer and the parameters that serve them into a costmap
(:func:`~testbed.experiments.alignability_layers.save_outputs`), and the figure;
:func:`occlusion_layers` does both for a map of dynamics file (``testbed alignability
--dynamics-map``).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from quality.alignability.cost_ramps import CostmapConfig, CostRamp
from quality.alignability.layers import AlignabilityMap
from quality.dynamics.files import read_map
from quality.dynamics.layers import PERSON_RADIUS_M, combined_cost, occlusion_layer
from quality.dynamics.mod import MapOfDynamics
from testbed.experiments.alignability_layers import (
    CachedBuild,
    cache_root,
    cached_map,
    hash_grid_and_sensor,
    save_outputs,
)
from worlds.grid import OccupancyGrid
from worlds.lidar import LidarSpec

# Bump when the occlusion model changes, so that cached layers of older code are not reused.
OCCLUSION_CACHE_VERSION = 1
OCCLUSION = "occlusion"
COMBINED = "combined"
# Both layers are costs already: the identity ramp on [0, 1].
OCCLUSION_RAMPS = CostmapConfig(
    ramps={OCCLUSION: CostRamp(good=0.0, bad=1.0), COMBINED: CostRamp(good=0.0, bad=1.0)}
)


def occlusion_map(
    grid: OccupancyGrid,
    lidar: LidarSpec,
    mod: MapOfDynamics,
    resolution_m: float,
    alignability_cost: NDArray[np.float64] | None = None,
    headings: int = 1,
) -> AlignabilityMap:
    """The occlusion layer (and the combined risk) on the alignability layers' cells.

    Args:
        grid, lidar, mod, resolution_m, headings: As
            :func:`~quality.dynamics.layers.occlusion_layer`.
        alignability_cost: ``(h, w)`` alignability cost on the same cells
            (:meth:`AlignabilityMap.to_costmap`), for the ``combined`` layer; ``None``:
            the occlusion layer only.

    Returns:
        Layers ``occlusion`` (and ``combined``), evaluated where a beam returns; the other
        cells hold 0 (nothing to hide).
    """
    occ = occlusion_layer(grid, lidar, mod, resolution_m, headings)
    layers = {OCCLUSION: np.nan_to_num(occ, nan=0.0)}
    if alignability_cost is not None:
        layers[COMBINED] = combined_cost(alignability_cost, occ)
    return AlignabilityMap(
        layers, resolution_m, grid.origin, np.isfinite(occ), dict.fromkeys(layers, 0.0)
    )


def occlusion_cache_key(
    grid: OccupancyGrid,
    lidar: LidarSpec,
    mod: MapOfDynamics,
    resolution_m: float,
    alignability_cost: NDArray[np.float64] | None,
    headings: int,
) -> str:
    """SHA-256 of everything :func:`occlusion_map` depends on."""
    h = hashlib.sha256()
    h.update(f"occlusion-v{OCCLUSION_CACHE_VERSION}".encode())
    hash_grid_and_sensor(h, grid, lidar)
    h.update(np.ascontiguousarray(np.nan_to_num(mod.density, nan=0.0)).tobytes())
    h.update(np.array(mod.shape, np.int64).tobytes())
    h.update(np.array([mod.resolution_m, *mod.origin_xy], np.float64).tobytes())
    h.update(np.array([resolution_m, headings, PERSON_RADIUS_M], np.float64).tobytes())
    if alignability_cost is not None:
        h.update(np.ascontiguousarray(alignability_cost, dtype=np.float64).tobytes())
    return h.hexdigest()


def load_or_build_occlusion(
    grid: OccupancyGrid,
    lidar: LidarSpec,
    mod: MapOfDynamics,
    resolution_m: float,
    alignability_cost: NDArray[np.float64] | None = None,
    headings: int = 1,
    cache_dir: str | Path | None = None,
) -> CachedBuild:
    """:func:`occlusion_map` from the cache when its inputs are unchanged, else built and
    cached (in ``cache_dir``, default ``occlusion`` under
    :func:`~testbed.experiments.alignability_layers.cache_root`)."""
    folder = Path(cache_dir) if cache_dir is not None else cache_root() / OCCLUSION
    key = occlusion_cache_key(grid, lidar, mod, resolution_m, alignability_cost, headings)
    return cached_map(
        folder / f"{key}.npz",
        lambda: occlusion_map(grid, lidar, mod, resolution_m, alignability_cost, headings),
    )


def save_occlusion_outputs(
    amap: AlignabilityMap, grid: OccupancyGrid, out_dir: str | Path, title: str = ""
) -> dict[str, Path]:
    """The results folder of :func:`save_outputs` for the occlusion layers:
    ``occlusion.npz``, ``layers/<name>.pgm|yaml``, ``layers/nav2_params.yaml`` and
    ``occlusion.png``."""
    return save_outputs(amap, grid, out_dir, title, OCCLUSION_RAMPS, stem=OCCLUSION)


@dataclass(frozen=True)
class OcclusionReport:
    """What :func:`occlusion_layers` built and wrote.

    Args:
        dynamics_map: The map of dynamics file.
        layer: The alignability layer combined with the occlusion.
        cells_evaluated: Layer cells where a beam returns.
        occlusion_max, occlusion_mean: Over those cells.
        cache_hit: Whether the layers were read from the cache.
        cache_file: The cache file.
        outputs: The files written (:func:`save_occlusion_outputs`), by name.
    """

    dynamics_map: str
    layer: str
    cells_evaluated: int
    occlusion_max: float
    occlusion_mean: float
    cache_hit: bool
    cache_file: Path
    outputs: dict[str, Path]


def occlusion_layers(
    grid: OccupancyGrid,
    lidar: LidarSpec,
    alignability: AlignabilityMap,
    dynamics_map: str | Path,
    out_dir: str | Path,
    layer: str = "alpha_nobili",
    cache_dir: str | Path | None = None,
    title: str = "",
) -> OcclusionReport:
    """A map of dynamics' occlusion layer and its combination with an alignability layer,
    on that map's cells, from the cache or built, and their results folder.

    Args:
        grid, lidar: The robot's map and lidar.
        alignability: The world's alignability layers (its cells and ``layer``'s cost).
        dynamics_map: A map of dynamics file (:func:`quality.dynamics.files.read_map`).
        out_dir: Results folder (:func:`save_occlusion_outputs`).
        layer: The alignability layer of the ``combined`` layer.
        cache_dir: As :func:`load_or_build_occlusion`.
        title: The figure's title.

    Raises:
        InputError: An unreadable map of dynamics, one whose extent misses the grid, or an
            unknown layer.
    """
    mod = read_map(dynamics_map)
    built = load_or_build_occlusion(
        grid,
        lidar,
        mod,
        alignability.resolution_m,
        alignability.to_costmap(layer),
        cache_dir=cache_dir,
    )
    amap = built.map
    occ = amap.layer(OCCLUSION)[amap.evaluated]
    return OcclusionReport(
        dynamics_map=str(dynamics_map),
        layer=layer,
        cells_evaluated=int(amap.evaluated.sum()),
        occlusion_max=float(occ.max()) if occ.size else 0.0,
        occlusion_mean=float(occ.mean()) if occ.size else 0.0,
        cache_hit=built.cache_hit,
        cache_file=built.path,
        outputs=save_occlusion_outputs(amap, grid, out_dir, title),
    )
