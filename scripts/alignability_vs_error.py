"""Does low alignability precede localisation error? The study on both shipped worlds.

For the warehouse and the corridor: each world's tour driven forth and back for 4 laps
with the lidar cropped to 6 m, 5 runs (seeds 0-4), metrics from each step's actual scan
at the MCL estimate and, for contrast, from the map's expected scan at the true pose.
Writes the study's CSVs and figure under ``results/alignability-vs-error/``::

    .venv/bin/python scripts/alignability_vs_error.py
"""

from pathlib import Path

from testbed.studies.alignability import StudyConfig, run_study, write_study

OUT = Path("results/alignability-vs-error")

if __name__ == "__main__":
    for world in ("warehouse", "corridor"):
        for source in ("scan", "map"):
            config = StudyConfig(world=world, laps=4, seeds=tuple(range(5)), metrics_from=source)
            paths = write_study(run_study(config), OUT / f"{world}-{source}")
            print(f"{world}, metrics from {source}: {', '.join(map(str, paths.values()))}")
