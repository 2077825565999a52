"""The crowd study's scoring: lost episodes, paired claims, one tiny cell end to end."""

import numpy as np
import pytest

from testbed.studies.crowd import (
    CrowdRun,
    CrowdStudyConfig,
    cell_config,
    lost_episodes,
    paired,
    table,
)
from worlds.errors import InputError


def _run(people, model, seed, rmse):
    return CrowdRun(6.0, people, model, seed, rmse, rmse, 0, 0.0, "reached", 10.0, 0, 1.0)


def test_lost_episodes_count_stretches_above_the_threshold():
    assert lost_episodes(np.array([0.1, 1.5, 2.0, 0.2, 1.1, 0.3]), 1.0) == 2
    assert lost_episodes(np.array([1.5, 0.1]), 1.0) == 1
    assert lost_episodes(np.zeros(4), 1.0) == 0


def test_paired_differences_over_seeds():
    runs = [
        _run(0, "likelihood_field", 0, 0.2),
        _run(0, "likelihood_field", 1, 0.3),
        _run(40, "likelihood_field", 0, 0.9),
        _run(40, "likelihood_field", 1, 0.2),
        _run(40, "beam", 0, 0.4),
        _run(40, "beam", 1, 0.1),
    ]
    rise = paired(
        runs,
        {"people": 0, "model": "likelihood_field"},
        {"people": 40, "model": "likelihood_field"},
    )
    assert rise.mean == pytest.approx(0.3) and (rise.higher, rise.lower, rise.seeds) == (1, 1, 2)
    gain = paired(
        runs, {"people": 40, "model": "likelihood_field"}, {"people": 40, "model": "beam"}
    )
    assert gain.mean == pytest.approx(-0.3) and gain.lower == 2
    config = CrowdStudyConfig(
        people=(0, 40), lidar_ranges_m=(6.0,), models=("likelihood_field", "beam")
    )
    text = table(runs, config)
    assert "| 6 | 40 | beam | 0.250 |" in text
    assert "beam vs likelihood field: mean paired change -0.300 m, lower on 2 of 2 seeds" in text


def test_a_cell_is_the_spec_with_that_range_count_and_model():
    config = CrowdStudyConfig()
    cell = cell_config(config, 30.0, 20, "beamskip", 3)
    assert (cell.lidar.max_range_m, cell.actors.people, cell.seed) == (30.0, 20, 3)
    assert cell.mcl.do_beamskip and not config.mcl.do_beamskip
    assert cell.recovery.continue_after_contact
    with pytest.raises(InputError, match="models"):
        CrowdStudyConfig(models=("nope",))
