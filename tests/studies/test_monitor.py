"""Scoring the introspection monitor: per component, moving average, held-out combination."""

import numpy as np
from helpers import box_world

from testbed.experiments.records import RunResult
from testbed.localisation.introspection import FEATURES
from testbed.studies.monitor import monitor_scores
from testbed.studies.records import StudyRun
from worlds import OccupancyGrid


def _monitored_run(seed: int, rng: np.random.Generator):
    """A study run whose monitor's likelihood component follows the error, the rest noise."""
    n = 300
    err = rng.uniform(0.0, 0.6, n)
    comps = rng.normal(size=(n, 4))
    comps[:, 1] += 20.0 * err
    comps[::2] = np.nan  # checked every other step
    zeros = np.zeros(n)
    world = box_world()
    result = RunResult(
        t_s=0.1 * np.arange(n),
        pose_true=np.zeros((n, 3)),
        pose_est=np.zeros((n, 3)),
        cov=np.zeros((n, 3, 3)),
        n_particles=np.full(n, 100),
        error_m=err,
        heading_error_rad=zeros,
        coral_p_aligned=np.full(n, np.nan),
        collided=np.zeros(n, bool),
        action=np.full(n, ""),
        monitor=comps,
        monitor_risk=np.full(n, np.nan),
        monitor_flag=np.zeros(n, bool),
        mitigation=np.full(n, ""),
        outcome="reached",
        distance_m=0.0,
        duration_s=0.1 * (n - 1),
        wall_s=1.0,
        world=world,
        grid=OccupancyGrid.from_world(world, 0.1),
    )
    return StudyRun(seed, result, {}, {}, {})


def test_monitor_scores_each_component_and_the_held_out_combination():

    rng = np.random.default_rng(0)
    runs = [_monitored_run(seed, rng) for seed in range(3)]
    scores, combiner = monitor_scores(runs, errors_m=(0.3,))
    by = {s.component: s for s in scores}
    assert set(by) == {*FEATURES, "combined"}
    assert all(s.steps == 450 for s in scores)  # the checked steps only
    assert by["likelihood"].auroc > 0.9 and by["combined"].auroc > 0.9
    assert abs(by["alignability"].auroc - 0.5) < 0.1
    assert np.isnan(by["likelihood"].flag_rate_good)
    assert 0.0 <= by["combined"].flag_rate_good < 0.3
    assert FEATURES[int(np.argmax(np.abs(combiner.weights)))].startswith("likelihood")
