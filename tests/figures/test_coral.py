"""CorAl figures: accuracy against error, and a pair's disagreement."""

import numpy as np
import pytest
from helpers import box_world

from quality.coral.entropy import Coral
from testbed.figures.coral import plot_accuracy, plot_disagreement
from testbed.studies.coral import EvalConfig, SimScans, evaluate, simulate_scans

SIM = SimScans(spacing_m=0.2)


@pytest.fixture(scope="module")
def box_scans():
    return simulate_scans(box_world(), SIM, np.random.default_rng(0))


def test_accuracy_and_disagreement_figures(tmp_path, box_scans):
    result = evaluate(
        [box_scans],
        [box_scans],
        EvalConfig(errors_m=(0.2,), max_pairs=5, pair_kinds=("consecutive",)),
    )
    assert plot_accuracy(result.rows, tmp_path / "acc.png").stat().st_size > 0
    a, b = box_scans.scans[3], box_scans.scans[4]
    pa, pb = a.points_world(), b.points_world() + np.array([0.2, 0.1])
    png = plot_disagreement(pa, pb, Coral().score(pa, pb), tmp_path / "dis.png")
    assert png.stat().st_size > 0
