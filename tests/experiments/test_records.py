"""Run records: the summary's definitions (evo's RPE), its nulls, and strict JSON."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from helpers import box_world, noisy_estimate, random_track

from testbed.experiments.metrics import ape, rpe_per_metre, statistics, write_tum
from testbed.experiments.records import RunResult, RunSummary
from worlds import OccupancyGrid
from worlds.records import dumps, write_json


def _refuse(token: str) -> None:
    raise ValueError(f"non-standard JSON constant {token}")


def _result(gt: np.ndarray, est: np.ndarray, world=None) -> RunResult:
    world = box_world() if world is None else world
    err = ape(gt, est)
    n = len(gt)
    return RunResult(
        t_s=0.1 * np.arange(n),
        pose_true=gt,
        pose_est=est,
        cov=np.zeros((n, 3, 3)),
        n_particles=np.full(n, 500),
        error_m=err.translation_m,
        heading_error_rad=err.heading_rad,
        coral_p_aligned=np.full(n, np.nan),
        collided=np.zeros(n, bool),
        action=np.full(n, ""),
        monitor=np.full((n, 4), np.nan),
        monitor_risk=np.full(n, np.nan),
        monitor_flag=np.zeros(n, bool),
        mitigation=np.full(n, ""),
        outcome="reached",
        distance_m=float(np.hypot(*np.diff(gt[:, :2], axis=0).T).sum()),
        duration_s=0.1 * (n - 1),
        wall_s=1.0,
        world=world,
        grid=OccupancyGrid.from_world(world, 0.1),
    )


def test_rpe_is_the_rmse_of_the_relative_translation_errors_per_metre():
    rng = np.random.default_rng(6)
    gt = random_track(rng, 400)
    est = noisy_estimate(rng, gt)
    s = _result(gt, est).summary()
    relative = rpe_per_metre(gt, est, 1.0)
    assert s.rpe_rmse_m_per_m == pytest.approx(statistics(relative.translation_m).rmse, rel=1e-12)
    # Not the errors divided by each pair's actual path length (> 1 m): that is smaller.
    per_length = statistics(relative.translation_m / relative.path_m).rmse
    assert per_length < s.rpe_rmse_m_per_m


def test_rpe_equals_evo_rpe_on_the_tum_files(tmp_path):
    pytest.importorskip("evo")
    from evo.core import metrics as evo_metrics
    from evo.tools import file_interface

    rng = np.random.default_rng(11)
    gt = random_track(rng, 600)
    est = noisy_estimate(rng, gt)
    stamps = 0.1 * np.arange(len(gt))
    ref = file_interface.read_tum_trajectory_file(write_tum(tmp_path / "gt.tum", stamps, gt))
    traj = file_interface.read_tum_trajectory_file(write_tum(tmp_path / "est.tum", stamps, est))
    # evo_rpe tum gt.tum est.tum --delta 1 --delta_unit m --pairs_from_reference
    metric = evo_metrics.RPE(
        evo_metrics.PoseRelation.translation_part,
        delta=1.0,
        delta_unit=evo_metrics.Unit.meters,
        all_pairs=False,
        pairs_from_reference=True,
    )
    metric.process_data((ref, traj))
    expected = metric.get_statistic(evo_metrics.StatisticsType.rmse)
    assert _result(gt, est).summary().rpe_rmse_m_per_m == pytest.approx(expected, rel=1e-9)


def test_a_short_run_has_no_rpe_and_no_coral_and_writes_nulls(tmp_path):
    gt = np.column_stack([np.linspace(1.0, 1.5, 6), np.full(6, 4.0), np.zeros(6)])
    s = _result(gt, gt + np.array([0.01, 0.0, 0.0])).summary()
    assert s.rpe_rmse_m_per_m is None and s.coral_flagged_steps is None
    doc = json.loads(write_json(tmp_path / "s.json", s).read_text(), parse_constant=_refuse)
    assert doc["rpe_rmse_m_per_m"] is None
    assert set(doc) == {f for f in RunSummary.__dataclass_fields__}


def test_a_region_never_visited_is_null_in_json():
    world = dataclasses.replace(box_world(), regions={"far": (8.0, 6.0, 9.0, 7.0)})
    gt = np.column_stack([np.linspace(1.0, 3.0, 30), np.full(30, 4.0), np.zeros(30)])
    s = _result(gt, gt, world).summary()
    assert math.isnan(s.ape_mean_in_regions_m) and s.ape_mean_outside_regions_m == 0.0
    doc = json.loads(dumps(s), parse_constant=_refuse)
    assert doc["ape_mean_in_regions_m"] is None and doc["ape_mean_outside_regions_m"] == 0.0


def test_strict_json_turns_every_non_finite_number_into_null():
    value = {"a": math.nan, "b": [1.0, math.inf, -math.inf], "c": np.float32("nan"), "d": (1, 2)}
    doc = json.loads(dumps(value), parse_constant=_refuse)
    assert doc == {"a": None, "b": [1.0, None, None], "c": None, "d": [1, 2]}
    with pytest.raises(TypeError):
        dumps({"x": object()})
