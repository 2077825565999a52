"""Alignability map of a real map before and after restricting it to known free space.

Before: the map's unknown cells read as free, as ``to_world`` did (every non-occupied
cell of the building's bounding box is evaluated, most of them outside the building).
After: the world ``worlds.catalog`` builds from the map, whose unknown space (and free
islands the main free space does not reach) is unknown, so only known free cells are
evaluated. Same lidar (the study's 6 m), metrics and 0.5 m layer cells, one process.
Reports cells evaluated, how many of them lie in the map's unknown or occupied space,
and seconds. Run with ``make bench``.
"""

from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table
from timing import best_seconds

from quality.alignability_map import AlignabilityConfig, build_alignability_map, layer_cells
from testbed.experiments.spec import study_lidar
from worlds import FREE, OCCUPIED, OccupancyGrid
from worlds.catalog import resolve_world
from worlds.grid import load_map

MAP = Path(__file__).parents[1] / "../shared/data/maps/patrolling_sim/DIAG_labs/DIAG_labs.yaml"
RESOLUTION_M = 0.5
REPEATS = 1


def main():
    raw = load_map(MAP)
    before = OccupancyGrid(
        np.where(raw.occupied, OCCUPIED, FREE).astype(np.int8), raw.resolution_m, raw.origin
    )
    after = OccupancyGrid.from_world(resolve_world(MAP), raw.resolution_m)
    lidar = study_lidar()
    config = AlignabilityConfig(resolution_m=RESOLUTION_M)
    build_alignability_map(after, lidar, AlignabilityConfig(resolution_m=8.0))  # compile

    table = Table(title=f"Alignability map of {MAP.stem} at {RESOLUTION_M:g} m, 6 m lidar")
    for col in ("map", "cells evaluated", "of them in unknown/occupied", "seconds", "speed-up"):
        table.add_column(col, justify="left" if col == "map" else "right")
    rows = []
    for label, grid in (("unknown read as free (before)", before), ("known free (after)", after)):
        built = []

        def build(g=grid, out=built):
            out.append(build_alignability_map(g, lidar, config))

        seconds = best_seconds(build, REPEATS)
        amap = built[-1]
        centres, _ = layer_cells(grid, RESOLUTION_M)
        outside = int((amap.evaluated & (raw.values_at(centres) != FREE)).sum())
        rows.append((label, int(amap.evaluated.sum()), outside, seconds))
    base = rows[0][3]
    for label, cells, outside, seconds in rows:
        table.add_row(label, str(cells), str(outside), f"{seconds:.1f}", f"{base / seconds:.1f}x")
    Console(width=120).print(table)


if __name__ == "__main__":
    main()
