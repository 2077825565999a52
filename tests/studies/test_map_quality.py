"""The map-quality benchmark: every defect and method scored, names made unique, the
transfer summary."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import room_grid, scattered_world, square_room_log, tiny_vae_config

from quality.maps.build import POSE_DEFECTS, MapBuildConfig
from quality.maps.defects import DEFECTS, evaluation_domain
from quality.maps.detector import DetectorConfig
from quality.maps.vae import MapQualityModel, train_vae
from testbed.studies.log_maps import MapBuildRun
from testbed.studies.map_quality import (
    DETECTOR_METHODS,
    METHODS,
    BenchMap,
    ScoreRow,
    bench_cases,
    bench_map,
    self_supervised_detector,
    training_seeds,
    transfer_rows,
    unique_names,
    write_csv,
)
from worlds.errors import InputError
from worlds.grid import OccupancyGrid

TINY = tiny_vae_config()


@pytest.fixture(scope="module")
def room() -> OccupancyGrid:
    return room_grid()


@pytest.fixture(scope="module")
def model(room) -> MapQualityModel:
    return train_vae(room, TINY).calibrated(room)


def test_bench_scores_every_defect_and_method(model, room):
    other = OccupancyGrid.from_world(scattered_world(15, (12.0, 9.0), seed=2), 0.1)
    cases = list(bench_cases(model, ("room", room), [("other", other)], defects=DEFECTS[:2]))
    clean = {"room": room, "other": other}
    assert [(c.map, c.damaged.defect) for c in cases] == [
        ("room", "doubled_walls"),
        ("room", "thickened_walls"),
        ("other", "doubled_walls"),
        ("other", "thickened_walls"),
    ]
    for case in cases:
        assert [r.method for r in case.rows] == [m for m in METHODS if m not in DETECTOR_METHODS]
        assert all(0.0 <= r.auroc <= 1.0 and 0.0 <= r.average_precision <= 1.0 for r in case.rows)
        assert case.held_out == (case.map == "other")
        for row in case.rows:
            assert row.defect_regions >= 1
            assert 0.0 <= row.region_recall <= 1.0
            assert row.regions == 0 or 0.0 <= row.region_precision <= 1.0
            assert not (
                case.flags[row.method] & ~evaluation_domain(clean[case.map], case.damaged.grid)
            ).any()


def test_bench_scores_the_mapping_defects_of_a_log(model, room, tmp_path):
    log = square_room_log(tmp_path / "square.log", scans=60, side_m=8.0)
    run = MapBuildRun(build=MapBuildConfig(resolution_m=0.1, margin_m=0.5))
    held = bench_map(str(log), lambda spec: ("unused", room), run)
    assert held.name == "square" and [d.defect for d in held.mapping] == list(POSE_DEFECTS)
    for d in held.mapping:
        np.testing.assert_array_equal(d.mask, d.grid.cells != held.grid.cells)
    train_log = square_room_log(tmp_path / "train.log", scans=60, side_m=6.0)
    config = DetectorConfig(channels=4, steps=5, batch_size=2, crop_cells=32)
    detector = self_supervised_detector([train_log], training_seeds(2), run, config)
    cases = list(bench_cases(model, ("room", room), [held], defects=DEFECTS[:1], detector=detector))
    assert [(c.map, c.damaged.defect) for c in cases] == [
        ("room", DEFECTS[0]),
        ("square", DEFECTS[0]),
        ("square", "registration"),
        ("square", "loop_closure"),
    ]
    assert all([r.method for r in c.rows] == list(METHODS) for c in cases)
    assert all(c.scores["detector"].shape == c.damaged.grid.shape for c in cases)


def test_detector_learns_from_every_training_log_and_needs_one(tmp_path):
    run = MapBuildRun(build=MapBuildConfig(resolution_m=0.1, margin_m=0.5))
    config = DetectorConfig(channels=4, steps=3, batch_size=2, crop_cells=32)
    logs = [square_room_log(tmp_path / f"{side}.log", scans=60, side_m=side) for side in (6.0, 8.0)]
    stages = []
    one = self_supervised_detector(logs[:1], training_seeds(1), run, config)
    both = self_supervised_detector(
        logs, training_seeds(1), run, config, lambda stage, *_: stages.append(stage)
    )
    assert dict.fromkeys(stages) == {"build 6.0.log": None, "build 8.0.log": None, "train": None}
    weights = [d.network.state_dict()["full.0.weight"] for d in (one, both)]
    assert not np.allclose(*weights)
    with pytest.raises(InputError, match="no log"):
        self_supervised_detector([], training_seeds(1), run, config)


def test_training_seeds_avoid_the_test_defects_seed():
    seeds = training_seeds(12)
    assert len(set(seeds)) == 12 and 0 not in seeds


def test_bench_refuses_an_uncalibrated_model_and_unknown_defects(model, room):
    with pytest.raises(InputError, match="no threshold"):
        next(bench_cases(train_vae(room, TINY), ("room", room), []))
    with pytest.raises(InputError, match="unknown defect"):
        next(bench_cases(model, ("room", room), [], defects=("melted",)))


def test_unique_names_number_repeats_and_leave_the_input_alone(room):
    taken = ["room"]
    maps = unique_names(taken, [BenchMap(n, room) for n in ("room", "other", "room")])
    assert [m.name for m in maps] == ["room-2", "other", "room-3"]
    assert taken == ["room"]


def test_transfer_rows_average_held_out_maps_and_the_real_ones(tmp_path):
    def row(name, defect, method, auroc, held_out=True):
        return ScoreRow(name, defect, method, auroc, 0.5 * auroc, 0.25 * auroc, held_out)

    rows = [
        row("train", DEFECTS[0], "vae_loss", 0.1, held_out=False),
        row("real", DEFECTS[0], "vae_loss", 0.9),
        row("world", DEFECTS[0], "vae_loss", 0.7),
    ] + [row(name, d, "vae_loss", 0.6) for d in DEFECTS[1:] for name in ("real", "world")]
    summary = transfer_rows(rows, "train", {"real"})
    assert [(r["defect"], r["method"]) for r in summary] == [(d, "vae_loss") for d in DEFECTS]
    first = summary[0]
    assert first["train"] == "train"
    assert first["auroc_real"] == pytest.approx(0.9)
    assert first["auroc_min_real"] == pytest.approx(0.9)
    assert first["auroc_all"] == pytest.approx(0.8)
    assert first["average_precision_all"] == pytest.approx(0.4)
    assert first["iou_all"] == pytest.approx(0.2)
    path = write_csv(tmp_path / "transfer.csv", summary)
    assert path.read_text().splitlines()[0].startswith("train,defect,method,auroc_real")
