"""CorAl figures: accuracy vs translation error (real logs and simulated worlds) and where
a misaligned real pair disagrees.

Writes, under ``results/coral_figure/``:

* ``real/accuracy.{csv,png}``: train on the Intel lab, test on Freiburg 079 (cross-building);
* ``sim/accuracy.{csv,png}``: train in the warehouse, test in the corridor world;
* ``disagreement.png``: one Freiburg 079 pair moved by 0.3 m, each point coloured by its
  joint - separate entropy (high where the two scans disagree).

Run from the repository root (takes a few minutes)::

    .venv/bin/python scripts/coral_figure.py
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from testbed.figures.coral import plot_disagreement
from testbed.studies.coral import EvalConfig, load_scan_set, run_coral_eval
from worlds.se2 import compose, transform_points

LASER = Path(__file__).resolve().parents[2] / "shared" / "data" / "laser"
OUT = Path("results/coral_figure")
REAL = ([str(LASER / "intel-corrected.log.gz")], [str(LASER / "freiburg-079-corrected.log.gz")])
SIM = (["warehouse"], ["corridor"])
# The disagreement figure: a pair of Freiburg 079 scans 10 apart, the source moved 0.3 m.
PAIR = (2000, 2010)
OFFSET = np.array([0.3 * np.cos(0.7), 0.3 * np.sin(0.7), 0.0])


def main() -> None:
    config = EvalConfig()
    for name, (train, test) in (("real", REAL), ("sim", SIM)):
        run_coral_eval(train, test, config, OUT / name)
        print(f"wrote {OUT / name}/accuracy.csv and accuracy.png")
    scans = load_scan_set(REAL[1][0], config.sim, np.random.default_rng(0)).scans
    a, b = scans[PAIR[0]], scans[PAIR[1]]
    pa = a.points_world()
    pb = transform_points(compose(b.pose_world, OFFSET), b.points())
    result = config.coral.score(pa, pb)
    path = plot_disagreement(
        pa, pb, result, OUT / "disagreement.png", title="freiburg-079, source moved 0.3 m"
    )
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
