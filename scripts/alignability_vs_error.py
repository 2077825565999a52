"""Does low alignability precede localisation error? The study on both shipped worlds.

Runs ``testbed alignability-vs-error`` for the warehouse and the corridor: each world's
tour driven forth and back for 4 laps with the lidar cropped to 6 m, 5 runs (seeds 0-4),
metrics from each step's actual scan at the MCL estimate and, for contrast, from the
map's expected scan at the true pose. Writes under ``results/alignability-vs-error/``::

    .venv/bin/python scripts/alignability_vs_error.py
"""

from pathlib import Path

from testbed.cli.alignability import alignability_vs_error

OUT = Path("results/alignability-vs-error")

if __name__ == "__main__":
    for world in ("warehouse", "corridor"):
        for source in ("scan", "map"):
            alignability_vs_error(
                world=world,
                laps=4,
                lidar_range=6.0,
                runs=5,
                metrics_from=source,
                out=OUT / f"{world}-{source}",
            )
