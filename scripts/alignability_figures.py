"""Alignability maps of both shipped worlds, with a 12 m lidar and cropped to 6 m.

Writes ``results/alignability/<world>-<range>m/`` (``alignability.npz``, per-layer ROS map
PGM + YAML, ``alignability.png``) and prints each layer's range. Maps come from the cache
when their inputs are unchanged::

    .venv/bin/python scripts/alignability_figures.py
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from quality.alignability.layers import AlignabilityConfig
from testbed.experiments.alignability_layers import alignability_layers
from testbed.experiments.spec import ExperimentConfig
from worlds.catalog import resolve_world

WORLDS = ("warehouse", "corridor")
RANGES_M = (12.0, 6.0)
OUT = Path("results/alignability")


def main() -> None:
    base = ExperimentConfig()
    for name in WORLDS:
        world = resolve_world(name)
        for range_m in RANGES_M:
            lidar = dataclasses.replace(base.lidar, max_range_m=range_m)
            report = alignability_layers(
                world,
                lidar,
                OUT / f"{name}-{range_m:g}m",
                AlignabilityConfig(),
                grid_resolution_m=base.grid_resolution_m,
            )
            source = "cache" if report.cache_hit else "built"
            figure = report.outputs["figure"]
            print(f"{name} {range_m:g} m: {source} in {report.seconds:.2f} s -> {figure}")
            for layer, v in report.layers.items():
                print(f"  {layer:16s} {v.min:10.4g} {v.median:10.4g} {v.max:10.4g}")


if __name__ == "__main__":
    main()
