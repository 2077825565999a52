"""The map-quality VAE: loss map, training, threshold, checkpoints, real maps."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from helpers import box_world, room_grid, tiny_vae_config

from quality.maps.defects import evaluation_domain, inject_defect, score_cells
from quality.maps.vae import MapQualityModel, load_model, train_vae
from quality.maps.vae_net import (
    VAEConfig,
    cell_losses,
    gather_patches,
    remap_cells,
    scored_origins,
    training_origins,
)
from worlds.catalog import resolve_grid
from worlds.errors import InputError
from worlds.grid import UNKNOWN, OccupancyGrid

TINY = tiny_vae_config()


@pytest.fixture(scope="module")
def room() -> OccupancyGrid:
    return room_grid()


@pytest.fixture(scope="module")
def model(room) -> MapQualityModel:
    """Trained long enough (20 epochs, about 3 s) to reconstruct the room's walls."""
    return train_vae(room, dataclasses.replace(TINY, epochs=20, patience=20)).calibrated(room)


def test_augmentation_changes_the_model_not_the_training_patches(room):
    """TINY augments (the default), so the seeded-repeat test above covers it too."""
    augmented = train_vae(room, TINY)
    plain = train_vae(room, dataclasses.replace(TINY, augment=False))
    assert not np.array_equal(augmented.loss_map(room), plain.loss_map(room))
    assert augmented.history.patches == plain.history.patches


def test_loss_map_is_the_mean_over_covering_patches(model, room):
    """The scatter accumulation equals a per-patch loop over the same network."""
    n = model.config.patch_size
    origins = scored_origins(room, model.config)
    values = remap_cells(room)
    total = np.zeros(room.shape)
    count = np.zeros(room.shape)
    with torch.no_grad():
        x = torch.from_numpy(gather_patches(values, origins, n))[:, None]
        err = cell_losses(model.network(x)[0], x)[:, 0].double().numpy()
    for (r, c), e in zip(origins, err, strict=True):
        total[r : r + n, c : c + n] += e
        count[r : r + n, c : c + n] += 1
    expected = np.where(count > 0, total / np.maximum(count, 1), 0.0)
    np.testing.assert_allclose(model.loss_map(room), expected, rtol=1e-5, atol=1e-6)


def test_same_seed_same_loss_map_other_seed_other(room):
    a = train_vae(room, TINY).loss_map(room)
    b = train_vae(room, TINY).loss_map(room)
    c = train_vae(room, dataclasses.replace(TINY, seed=1)).loss_map(room)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_training_lowers_the_validation_loss_and_keeps_the_best_epoch(room):
    config = dataclasses.replace(TINY, epochs=4)
    h = train_vae(room, config).history
    assert len(h.val_loss) == len(h.train_loss) <= 4
    assert h.val_loss[h.best_epoch] == min(h.val_loss)
    assert min(h.val_loss) < h.val_loss[0]
    assert h.patches == len(training_origins(room, config))


def test_progress_reports_every_epoch(room):
    seen = []
    train_vae(room, TINY, progress=lambda done, total: seen.append((done, total)))
    assert seen == [(1, 2), (2, 2)]


def test_calibrated_threshold_flags_the_requested_share_of_a_clean_map(model, room):
    result = model.assess(room)
    known = ~room.unknown
    share = np.count_nonzero(result.flags & known) / np.count_nonzero(known)
    assert share <= 0.01 + 1e-9
    assert share > 0.0
    assert model.with_threshold(0.0).assess(room).flags.sum() >= result.flags.sum()


def test_speckle_is_found_by_the_loss_map(model, room):
    """Isolated occupied cells in free space are what a VAE cannot reconstruct."""
    from quality.maps.defects import DefectConfig

    damaged = inject_defect(
        room, "speckle", np.random.default_rng(0), DefectConfig(region_cells=30, regions=2)
    )
    loss = model.loss_map(damaged.grid)
    s = score_cells(loss, damaged.mask, evaluation_domain(room, damaged.grid))
    assert s.auroc > 0.8


def test_save_and_load_round_trip(model, room, tmp_path):
    path = model.save(tmp_path / "m.pt")
    back = load_model(path, patch_size=16)
    assert back.config == model.config
    assert back.threshold == model.threshold
    assert back.history == model.history
    np.testing.assert_array_equal(back.loss_map(room), model.loss_map(room))


def test_bad_models_fail_with_clear_errors(model, tmp_path):
    with pytest.raises(InputError, match="not found"):
        load_model(tmp_path / "missing.pt")
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"\x00not a checkpoint" * 10)
    with pytest.raises(InputError, match="cannot read the model file"):
        load_model(corrupt)
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(model.save(tmp_path / "whole.pt").read_bytes()[:300])
    with pytest.raises(InputError, match="cannot read the model file"):
        load_model(truncated)
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(3)}, foreign)
    with pytest.raises(InputError, match="not a map-quality model"):
        load_model(foreign)
    with pytest.raises(InputError, match=r"trained on 16 x 16 patches, not 28 x 28"):
        load_model(tmp_path / "whole.pt", patch_size=28)


def test_bad_maps_fail_with_clear_errors(model):
    small = OccupancyGrid(np.zeros((10, 40), np.int8), 0.05)
    with pytest.raises(InputError, match="smaller than one 16 x 16 patch"):
        train_vae(small, TINY)
    with pytest.raises(InputError, match="smaller than one 16 x 16 patch"):
        model.loss_map(small)
    unknown = OccupancyGrid(np.full((50, 50), UNKNOWN, np.int8), 0.05)
    with pytest.raises(InputError, match="all unknown"):
        model.assess(unknown)
    with pytest.raises(InputError, match="0 patch"):
        train_vae(unknown, TINY)
    with pytest.raises(InputError, match="patch_size"):
        VAEConfig(patch_size=30)
    uncalibrated = train_vae(OccupancyGrid.from_world(box_world(), 0.1), TINY)
    with pytest.raises(InputError, match="no threshold"):
        uncalibrated.assess(OccupancyGrid.from_world(box_world(), 0.1))


# The real maps (the IPA images have no YAML; resolve_grid reads Intel with the data README's
# thresholds, >= 250 free, 216-249 unknown, <= 215 occupied).
REAL_MAPS = (
    "maps/ipa_coverage_planning/intel_map.png",
    "maps/ipa_coverage_planning/Freiburg79_scan.png",
    "maps/ipa_coverage_planning/Freiburg101_scan.png",
    "maps/patrolling_sim/DIAG_floor1/DIAG_floor1.yaml",
    "maps/patrolling_sim/DIAG_labs/DIAG_labs.yaml",
)


@pytest.mark.parametrize("path", REAL_MAPS)
def test_every_real_map_has_training_patches_and_a_loss_map(path, shared_data, model):
    _, grid = resolve_grid(str(shared_data / path), 0.05)
    assert len(training_origins(grid, VAEConfig())) > 100
    coarse = dataclasses.replace(model, config=dataclasses.replace(model.config, stride=16))
    result = coarse.assess(grid)
    assert result.loss.shape == grid.shape
    assert np.isfinite(result.loss).all() and result.loss.max() > 0.0
    assert result.flags.any() and not result.flags.all()


def test_normalised_score_needs_a_reference_and_round_trips(model, room, tmp_path):
    with pytest.raises(InputError, match="no reference"):
        train_vae(room, TINY).normalised_map(room)
    loss = model.loss_map(room)
    score = model.normalised_map(room, loss)
    np.testing.assert_allclose(score, loss - model.reference.loss(room), rtol=1e-6, atol=1e-6)
    back = load_model(model.save(tmp_path / "m.pt"))
    np.testing.assert_array_equal(back.reference.log_prob, model.reference.log_prob)
    np.testing.assert_array_equal(back.normalised_map(room), score)


def test_normalised_score_leaves_speckle_to_the_raw_loss(model, room):
    """A speckle cell (an occupied cell alone in free space) is even less likely for the
    3 x 3 reference than for the VAE, so the ratio is negative there while the raw loss
    is high: the known price of this reference (the bench scores both)."""
    from quality.maps.defects import DefectConfig

    damaged = inject_defect(
        room, "speckle", np.random.default_rng(0), DefectConfig(region_cells=30, regions=2)
    )
    loss = model.loss_map(damaged.grid)
    score = model.normalised_map(damaged.grid, loss)
    assert np.median(score[damaged.mask]) < 0.0 < np.median(loss[damaged.mask])


def test_per_map_rule_sets_the_threshold_on_the_map_itself(model, room):
    result = model.assess(room, per_map_k=2.0)
    from quality.maps.vae import per_map_threshold

    assert result.threshold == pytest.approx(per_map_threshold(result.loss, room, 2.0))
    np.testing.assert_array_equal(result.flags, result.loss > result.threshold)
    assert sum(r.area_cells for r in result.regions) <= result.flags.sum()
    assert [r.rank for r in result.regions] == list(range(1, len(result.regions) + 1))
    with pytest.raises(InputError, match="no threshold"):
        train_vae(room, TINY).assess(room)
    empty = OccupancyGrid(np.zeros((40, 40), np.int8), 0.1)
    with pytest.raises(InputError, match="no occupied cell"):
        per_map_threshold(np.zeros((40, 40)), empty, 2.0)
