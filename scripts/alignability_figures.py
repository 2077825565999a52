"""Alignability maps of both shipped worlds, with a 12 m lidar and cropped to 6 m.

Writes ``results/alignability/<world>-<range>m/`` (``alignability.npz``, per-layer ROS map
PGM + YAML, ``alignability.png``) and prints each layer's range. Maps come from the cache
when their inputs are unchanged::

    .venv/bin/python scripts/alignability_figures.py
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from quality.alignability_map import load_or_build, save_outputs
from testbed.experiments.runner import ExperimentConfig
from worlds import OccupancyGrid
from worlds.catalog import resolve_world

WORLDS = ("warehouse", "corridor")
RANGES_M = (12.0, 6.0)
OUT = Path("results/alignability")


def main() -> None:
    base = ExperimentConfig()
    for name in WORLDS:
        world = resolve_world(name)
        grid = OccupancyGrid.from_world(world, base.grid_resolution_m)
        for range_m in RANGES_M:
            lidar = dataclasses.replace(base.lidar, max_range_m=range_m)
            built = load_or_build(grid, lidar)
            folder = OUT / f"{name}-{range_m:g}m"
            title = f"{name}: lidar {lidar.beams} beams, {range_m:g} m"
            paths = save_outputs(built.map, grid, folder, title=title)
            source = "cache" if built.cache_hit else "built"
            print(f"{name} {range_m:g} m: {source} in {built.seconds:.2f} s -> {paths['figure']}")
            amap = built.map
            for layer in amap.names:
                v = amap.layer(layer)[amap.evaluated]
                print(f"  {layer:16s} {v.min():10.4g} {np.median(v):10.4g} {v.max():10.4g}")


if __name__ == "__main__":
    main()
