"""Alignability map of a real map before and after restricting it to known free space.

Before: the map's unknown cells read as free, as ``to_world`` did (every non-occupied
cell of the building's bounding box is evaluated, most of them outside the building).
After: the world ``worlds.catalog`` builds from the map, whose unknown space (and free
islands the main free space does not reach) is unknown, so only known free cells are
evaluated. Same lidar (the study's 6 m), metrics and 0.5 m layer cells, one process.
Reports, for every shared map, the cells evaluated and how many of them lie in the map's
unknown or occupied space, and for DIAG_labs the seconds of both builds. Run with
``make bench``.
"""

from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table
from timing import best_seconds

from quality.alignability.layers import AlignabilityConfig, build_alignability_map, layer_cells
from testbed.experiments.spec import study_lidar
from worlds import FREE, OCCUPIED, OccupancyGrid
from worlds.catalog import resolve_grid, resolve_world

MAPS = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "maps"
SHARED_MAPS = {
    "DIAG_floor1": MAPS / "patrolling_sim/DIAG_floor1/DIAG_floor1.yaml",
    "DIAG_labs": MAPS / "patrolling_sim/DIAG_labs/DIAG_labs.yaml",
    "Freiburg79": MAPS / "ipa_coverage_planning/Freiburg79_scan.png",
    "Freiburg101": MAPS / "ipa_coverage_planning/Freiburg101_scan.png",
    "intel": MAPS / "ipa_coverage_planning/intel_map.png",
}
TIMED = "DIAG_labs"
RESOLUTION_M = 0.5
REPEATS = 1


def grids(path: Path) -> tuple[OccupancyGrid, OccupancyGrid, OccupancyGrid]:
    """The map as read, with unknown read as free (before), and as the world holds it."""
    _, raw = resolve_grid(path, 0.05)
    before = OccupancyGrid(
        np.where(raw.occupied, OCCUPIED, FREE).astype(np.int8), raw.resolution_m, raw.origin
    )
    return raw, before, OccupancyGrid.from_world(resolve_world(path), raw.resolution_m)


def evaluated_cells(raw: OccupancyGrid, grid: OccupancyGrid) -> tuple[int, int]:
    """Cells an alignability map of ``grid`` evaluates, and how many are not free in ``raw``."""
    centres, evaluated = layer_cells(grid, RESOLUTION_M)
    return int(evaluated.sum()), int((raw.values_at(centres[evaluated]) != FREE).sum())


def main():
    console = Console(width=120)
    cells = Table(title=f"Alignability cells at {RESOLUTION_M:g} m: unknown read as free / known")
    for col in ("map", "before", "of them unknown/occupied", "after", "of them unknown/occupied"):
        cells.add_column(col, justify="left" if col == "map" else "right")
    for name, path in SHARED_MAPS.items():
        raw, before, after = grids(path)
        cells.add_row(
            name, *map(str, (*evaluated_cells(raw, before), *evaluated_cells(raw, after)))
        )
    console.print(cells)

    raw, before, after = grids(SHARED_MAPS[TIMED])
    lidar = study_lidar()
    config = AlignabilityConfig(resolution_m=RESOLUTION_M)
    build_alignability_map(after, lidar, AlignabilityConfig(resolution_m=8.0))  # compile
    table = Table(title=f"Alignability map build of {TIMED} at {RESOLUTION_M:g} m, 6 m lidar")
    for col in ("map", "cells evaluated", "seconds", "speed-up"):
        table.add_column(col, justify="left" if col == "map" else "right")
    rows = []
    for label, grid in (("unknown read as free (before)", before), ("known free (after)", after)):
        built = []

        def build(g=grid, out=built):
            out.append(build_alignability_map(g, lidar, config))

        seconds = best_seconds(build, REPEATS)
        rows.append((label, int(built[-1].evaluated.sum()), seconds))
    for label, n, seconds in rows:
        table.add_row(label, str(n), f"{seconds:.1f}", f"{rows[0][2] / seconds:.1f}x")
    console.print(table)


if __name__ == "__main__":
    main()
