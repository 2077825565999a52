"""Replay throughput on the shipped ACES raw log: scans/s and the real-time factor.

The Freiburg benchmark's ACES3 raw log (7374 scans over 1365.5 s) is replayed in the map
built from its corrected log (``testbed map-build``'s defaults), from the start global
localisation finds, by MCL and ICP-EKF with their defaults. Each line gives the
localiser's pass in scans per CPU second and its real-time factor (the log's duration over
that time: the ratio against the recording itself), beside the relation error so a faster
replay is seen not to be a worse one. Reading the log, the global start, the agreement and
the results folder are not counted (``Replay.wall_s`` is the localiser's pass, on the
wall clock; the CPU clock of this process is printed beside it for a loaded machine).
"""

import tempfile
import time
from pathlib import Path

from timing import load_note

from testbed.experiments.spec import ExperimentConfig
from testbed.io.carmen import replay_log
from testbed.studies.regression_data import ReplayJob, map_yaml
from worlds.config import from_mapping

LASER = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "laser"
LOG = LASER / "raw" / "aces.clf.bz2"
RELATIONS = LASER / "raw" / "aces.relations"


def main() -> None:
    job = ReplayJob(LOG, LASER / "aces-corrected.log.gz", RELATIONS, None)
    grid_yaml = map_yaml(job)
    print(f"replay of {LOG.name} in the map of its corrected log ({load_note()})")
    for name in ("mcl", "icp_ekf"):
        config = from_mapping(ExperimentConfig, {"localiser": {"name": name}})
        with tempfile.TemporaryDirectory() as out:
            cpu0 = time.process_time()
            done = replay_log(LOG, config, out, grid_yaml, find_start=True, relations=RELATIONS)
            cpu = time.process_time() - cpu0
        rel = done.relations["trans_m"]
        print(
            f"  {name:8s} {done.scans_per_s:8.0f} scans/s, {done.real_time_factor:7.1f}x real "
            f"time (localiser's pass, wall); whole replay {cpu:.1f} CPU s; relation error "
            f"{rel[0]:.4f} +- {rel[1]:.4f} m"
        )


if __name__ == "__main__":
    main()
