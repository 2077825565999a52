"""The mapping-defect detector: trained on a synthetic room's corrupted maps it finds the
defect of a corruption it has not seen, above ordinary walls; one seed one detector; the
checkpoint round trip and the files it refuses."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from helpers import square_room_log
from sklearn.metrics import average_precision_score, roc_auc_score

from quality.maps.build import (
    POSE_DEFECTS,
    MapBuildConfig,
    build_grid,
    corrupt_poses,
    defect_mask,
    grid_frame,
)
from quality.maps.defects import evaluation_domain, local_occupied_proportion
from quality.maps.detector import (
    PER_MAP_K,
    DefectExample,
    DefectNet,
    DetectorConfig,
    detector_input,
    load_detector,
    train_detector,
)
from quality.maps.observability import kind_prior_rates
from quality.maps.vae import per_map_threshold
from worlds.carmen import read_carmen
from worlds.errors import InputError

BUILD = MapBuildConfig(resolution_m=0.1, margin_m=0.5)
CONFIG = DetectorConfig(channels=8, steps=120, batch_size=8, crop_cells=32, learning_rate=5e-3)


def _examples(log, seeds):
    poses = log.poses()
    frame = grid_frame(log.scans, poses, BUILD)
    clean = build_grid(log.scans, poses, BUILD, frame)
    out = []
    for seed in seeds:
        for i, d in enumerate(POSE_DEFECTS):
            bad, _ = corrupt_poses(poses, d, np.random.default_rng([seed, i]))
            damaged = build_grid(log.scans, bad, BUILD, frame)
            out.append(
                DefectExample(
                    damaged, defect_mask(clean, damaged), evaluation_domain(clean, damaged)
                )
            )
    return out


@pytest.fixture(scope="module")
def room(tmp_path_factory):
    log = read_carmen(square_room_log(tmp_path_factory.mktemp("log") / "room.log", scans=60))
    return _examples(log, range(1, 5)), _examples(log, [99])


@pytest.fixture(scope="module")
def detector(room):
    return train_detector(room[0], CONFIG)


def test_detector_finds_an_unseen_defect_better_than_the_local_baseline(room, detector):
    for ex in room[1]:
        score = detector.score_map(ex.grid)
        assert score.shape == ex.grid.shape and score.dtype == np.float32
        y, s = ex.mask[ex.domain], score[ex.domain]
        ap = average_precision_score(y, s)
        assert ap > 3.0 * y.mean()
        assert roc_auc_score(y, s) > 0.8
        local = local_occupied_proportion(ex.grid, 28)[ex.domain]
        assert ap > average_precision_score(y, local)
        assert ap > average_precision_score(y, detector.kind_prior(ex.grid)[ex.domain])


def test_detector_carries_the_kind_prior_of_its_training_maps(room, detector):
    expected = kind_prior_rates((e.grid, e.mask, e.domain) for e in room[0])
    np.testing.assert_array_equal(detector.kind_rates, expected)
    assert expected.max() > 0


def test_assess_flags_known_cells_in_ranked_regions(room, detector):
    ex = room[1][0]
    result = detector.assess(ex.grid)
    assert result.flags.any() and not (result.flags & ex.grid.unknown).any()
    assert result.threshold == pytest.approx(
        per_map_threshold(result.loss, ex.grid, PER_MAP_K), rel=1e-6
    )
    masses = [r.mass for r in result.regions]
    assert masses and masses == sorted(masses, reverse=True)
    # The flags find the defect: more of them on it than the defect's share of known cells.
    known = ~ex.grid.unknown
    assert (result.flags & ex.mask).sum() / result.flags.sum() > ex.mask[known].mean()


def test_training_loss_falls(detector):
    curve = detector.train_loss
    assert len(curve) == 10 and curve[-1] < curve[0]


def test_same_seed_same_detector_and_scores(room, detector):
    again = train_detector(room[0], CONFIG)
    grid = room[1][0].grid
    np.testing.assert_array_equal(detector.score_map(grid), again.score_map(grid))
    other = train_detector(room[0], dataclasses.replace(CONFIG, seed=1))
    assert not np.array_equal(detector.score_map(grid), other.score_map(grid))


def test_same_detector_and_scores_whatever_the_thread_count(room, detector, tmp_path):
    # torch runs on one thread whatever the process or a checkpoint asks: with two, oneDNN
    # splits its sums otherwise (measured: other score bits, other weights after 10 steps).
    # Files of the earlier format record a thread count; it is ignored.
    ex = room[1][0]
    grid = dataclasses.replace(ex.grid, cells=np.tile(ex.grid.cells, (3, 3)))
    doc = torch.load(detector.save(tmp_path / "d.pt"), weights_only=True)
    doc["config"]["threads"] = 2
    torch.save(doc, tmp_path / "two.pt")
    short = dataclasses.replace(CONFIG, steps=4)
    before = torch.get_num_threads()
    runs = []
    try:
        for threads, path in ((1, tmp_path / "d.pt"), (2, tmp_path / "two.pt")):
            torch.set_num_threads(threads)
            runs.append((load_detector(path).score_map(grid), train_detector(room[0], short)))
    finally:
        torch.set_num_threads(before)
    (score_1, trained_1), (score_2, trained_2) = runs
    np.testing.assert_array_equal(score_1, score_2)
    for w1, w2 in zip(trained_1.network.parameters(), trained_2.network.parameters(), strict=True):
        np.testing.assert_array_equal(w1.detach().numpy(), w2.detach().numpy())


def test_network_keeps_any_map_shape():
    net = DefectNet(4)
    for h, w in ((33, 40), (40, 33), (1, 1)):
        assert net(torch.zeros(2, 3, h, w)).shape == (2, 1, h, w)


def test_input_is_one_hot(room):
    grid = room[1][0].grid
    x = detector_input(grid)
    assert x.shape == (3, *grid.shape)
    np.testing.assert_array_equal(x.sum(axis=0), 1.0)
    np.testing.assert_array_equal(x[1] > 0, grid.occupied)


def test_checkpoint_round_trip(room, detector, tmp_path):
    path = detector.save(tmp_path / "d.pt")
    loaded = load_detector(path)
    grid = room[1][0].grid
    np.testing.assert_array_equal(loaded.score_map(grid), detector.score_map(grid))
    np.testing.assert_array_equal(loaded.kind_prior(grid), detector.kind_prior(grid))
    assert loaded.config == detector.config and loaded.train_loss == detector.train_loss
    # A checkpoint of an earlier version has no kind prior: it loads without one.
    doc = torch.load(path, weights_only=True)
    del doc["kind_rates"]
    torch.save(doc, tmp_path / "old.pt")
    assert load_detector(tmp_path / "old.pt").kind_prior(grid) is None
    doc["kind_rates"] = [0.5]
    torch.save(doc, tmp_path / "bad.pt")
    with pytest.raises(InputError, match="kind prior"):
        load_detector(tmp_path / "bad.pt")


def test_refuses_bad_files_and_no_examples(tmp_path, room):
    with pytest.raises(InputError, match="no such"):
        load_detector(tmp_path / "missing.pt")
    (tmp_path / "junk.pt").write_text("not a checkpoint")
    with pytest.raises(InputError, match="not a detector"):
        load_detector(tmp_path / "junk.pt")
    torch.save({"format": "map-quality-vae"}, tmp_path / "vae.pt")
    with pytest.raises(InputError, match="not a detector"):
        load_detector(tmp_path / "vae.pt")
    with pytest.raises(InputError, match="no damaged maps"):
        train_detector([], CONFIG)
    big = DetectorConfig(crop_cells=1000)
    with pytest.raises(InputError, match="crop_cells"):
        train_detector(room[0], big)
