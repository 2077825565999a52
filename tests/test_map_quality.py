"""The map-quality VAE: patches, loss map, training, threshold, checkpoints, CLI."""

from __future__ import annotations

import csv
import dataclasses

import numpy as np
import pytest
import torch
import typer
from helpers import box_world, scattered_world
from typer.testing import CliRunner

from quality.map_defects import DEFECTS, evaluation_domain, inject_defect, score_cells
from quality.map_quality import (
    METHODS,
    MapQualityModel,
    VAEConfig,
    bench_cases,
    cell_losses,
    coverage,
    gather_patches,
    load_model,
    patch_classes,
    patch_origins,
    remap_cells,
    scored_origins,
    symmetry,
    torch_session,
    train_vae,
    training_origins,
)
from testbed.cli.map_quality import IMAGE_THRESHOLDS, load_grid, register
from worlds.errors import InputError
from worlds.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid

# A tiny model that trains in a fraction of a second per epoch on a 100 x 80 map. One
# thread: the test machine is shared, and oversubscribed torch threads crawl.
TINY = VAEConfig(
    patch_size=16,
    stride=4,
    train_stride=4,
    latent_dim=4,
    channels=(4, 8),
    epochs=2,
    batch_size=64,
    learning_rate=1e-2,
    threads=1,
)


@pytest.fixture(scope="module")
def room() -> OccupancyGrid:
    """The box world at 0.1 m: 100 x 80 cells, 2-cell walls, four obstacles."""
    return OccupancyGrid.from_world(box_world(), 0.1)


@pytest.fixture(scope="module")
def model(room) -> MapQualityModel:
    """Trained long enough (20 epochs, about 3 s) to reconstruct the room's walls."""
    return train_vae(room, dataclasses.replace(TINY, epochs=20, patience=20)).calibrated(room)


def test_remap_values():
    cells = np.array([[FREE, OCCUPIED, UNKNOWN]], np.int8)
    np.testing.assert_array_equal(
        remap_cells(OccupancyGrid(cells, 0.05)), np.array([[0.0, 0.25, 1.0]], np.float32)
    )


@pytest.mark.parametrize(("shape", "stride"), [((30, 41), 4), ((28, 28), 7), ((50, 33), 28)])
def test_patches_cover_every_cell_and_stay_inside(shape, stride):
    origins = patch_origins(shape, 28, stride)
    assert (origins >= 0).all()
    assert (origins[:, 0] + 28 <= shape[0]).all() and (origins[:, 1] + 28 <= shape[1]).all()
    assert coverage(shape, origins, 28).min() >= 1
    steps = np.diff(np.unique(origins[:, 0]))
    assert steps.max(initial=0) <= stride


def test_coverage_matches_a_direct_count():
    origins = np.array([[0, 0], [2, 3], [2, 3], [5, 1]])
    direct = np.zeros((12, 12), int)
    for r, c in origins:
        direct[r : r + 6, c : c + 6] += 1
    np.testing.assert_array_equal(coverage((12, 12), origins, 6), direct)


def test_training_filter_keeps_exactly_the_patches_within_tau_o_and_tau_u():
    grid = OccupancyGrid.from_world(scattered_world(20, (12.0, 9.0), seed=1), 0.1)
    cells = grid.cells.copy()
    cells[:, :40] = UNKNOWN  # so that the unknown limit matters too
    grid = OccupancyGrid(cells, 0.1)
    config = VAEConfig(train_stride=5)
    kept = {tuple(o) for o in training_origins(grid, config)}
    for r, c in patch_origins(grid.shape, 28, 5):
        patch = grid.cells[r : r + 28, c : c + 28]
        ok = (patch == OCCUPIED).mean() >= 0.05 and (patch == UNKNOWN).mean() <= 0.45
        assert ((r, c) in kept) == ok
    assert 0 < len(kept) < len(patch_origins(grid.shape, 28, 5))


def test_scored_patches_are_the_non_uniform_ones(room):
    for r, c in scored_origins(room, TINY):
        assert np.unique(room.cells[r : r + 16, c : c + 16]).size > 1


def test_patch_classes_invert_the_remap():
    x = torch.tensor([[0.0, 0.25, 1.0, 0.25]])
    assert patch_classes(x).tolist() == [[0, 1, 2, 1]]


def test_cell_loss_is_near_zero_only_for_a_confident_right_class():
    x = torch.tensor([0.0, 0.25, 1.0]).reshape(1, 1, 1, 3)
    right = 20.0 * torch.eye(3).T.reshape(1, 3, 1, 3)  # cell j gets a large logit for class j
    assert cell_losses(right, x).shape == (1, 1, 1, 3)
    assert (cell_losses(right, x) < 1e-6).all()
    wrong = right.roll(1, dims=1)
    assert (cell_losses(wrong, x) > 10.0).all()
    unsure = torch.zeros(1, 3, 1, 3)
    np.testing.assert_allclose(cell_losses(unsure, x).numpy(), np.log(3.0), rtol=1e-6)


def test_symmetries_are_the_eight_distinct_maps_of_the_square():
    x = torch.arange(16.0).reshape(1, 1, 4, 4)
    images = [symmetry(x, k) for k in range(8)]
    assert len({tuple(im.flatten().tolist()) for im in images}) == 8
    for im in images:  # each is a permutation of the cells, so patch statistics survive
        assert sorted(im.flatten().tolist()) == list(range(16))
    np.testing.assert_array_equal(symmetry(symmetry(x, 1), 3), x)
    np.testing.assert_array_equal(symmetry(symmetry(x, 5), 5), x)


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


def test_torch_session_restores_global_state():
    threads = torch.get_num_threads()
    deterministic = torch.are_deterministic_algorithms_enabled()
    with torch_session(0, 1, torch.device("cpu")):
        assert torch.get_num_threads() == 1
        assert torch.are_deterministic_algorithms_enabled()
    assert torch.get_num_threads() == threads
    assert torch.are_deterministic_algorithms_enabled() == deterministic


def test_calibrated_threshold_flags_the_requested_share_of_a_clean_map(model, room):
    result = model.assess(room)
    known = ~room.unknown
    share = np.count_nonzero(result.flags & known) / np.count_nonzero(known)
    assert share <= 0.01 + 1e-9
    assert share > 0.0
    assert model.with_threshold(0.0).assess(room).flags.sum() >= result.flags.sum()


def test_speckle_is_found_by_the_loss_map(model, room):
    """Isolated occupied cells in free space are what a VAE cannot reconstruct."""
    from quality.map_defects import DefectConfig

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


def test_bench_scores_every_defect_and_method(model, room):
    other = OccupancyGrid.from_world(scattered_world(15, (12.0, 9.0), seed=2), 0.1)
    cases = list(bench_cases(model, ("room", room), [("other", other)], defects=DEFECTS[:2]))
    assert [(c.map, c.damaged.defect) for c in cases] == [
        ("room", "doubled_walls"),
        ("room", "thickened_walls"),
        ("other", "doubled_walls"),
        ("other", "thickened_walls"),
    ]
    for case in cases:
        assert [r.method for r in case.rows] == list(METHODS)
        assert all(0.0 <= r.auroc <= 1.0 and 0.0 <= r.average_precision <= 1.0 for r in case.rows)
        assert case.held_out == (case.map == "other")


# --- CLI -----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def cli() -> typer.Typer:
    app = typer.Typer()
    register(app)
    return app


@pytest.fixture(scope="module")
def map_yaml(room, tmp_path_factory):
    return room.save(tmp_path_factory.mktemp("maps") / "room.yaml")


TINY_FLAGS = ["--epochs", "1", "--latent", "4"]


def test_cli_trains_assesses_and_reloads(cli, map_yaml, tmp_path):
    runner = CliRunner()
    out = tmp_path / "first"
    res = runner.invoke(
        cli, ["map-quality", str(map_yaml), "--train", "--out", str(out), *TINY_FLAGS]
    )
    assert res.exit_code == 0, res.output
    for name in ("map_quality.png", "loss.npy", "flags.npy", "flags.png", "model.pt"):
        assert (out / name).is_file(), name
    loss = np.load(out / "loss.npy")
    assert loss.shape == (80, 100)
    again = tmp_path / "again"
    res = runner.invoke(
        cli, ["map-quality", str(map_yaml), "--model", str(out / "model.pt"), "--out", str(again)]
    )
    assert res.exit_code == 0, res.output
    np.testing.assert_array_equal(np.load(again / "loss.npy"), loss)
    np.testing.assert_array_equal(np.load(again / "flags.npy"), np.load(out / "flags.npy"))


def test_cli_errors_are_one_line_and_exit_2(cli, map_yaml, tmp_path):
    runner = CliRunner()
    res = runner.invoke(cli, ["map-quality", str(map_yaml), "--out", str(tmp_path)])
    assert res.exit_code == 2 and "--model" in res.output
    bad = tmp_path / "bad.pt"
    bad.write_text("garbage")
    res = runner.invoke(cli, ["map-quality", str(map_yaml), "--model", str(bad)])
    assert res.exit_code == 2 and "cannot read the model file" in res.output
    model_path = tmp_path / "m28.pt"
    res = runner.invoke(
        cli,
        [
            "map-quality",
            str(map_yaml),
            "--train",
            "--model",
            str(model_path),
            "--out",
            str(tmp_path / "o"),
            *TINY_FLAGS,
        ],
    )
    assert res.exit_code == 0, res.output
    res = runner.invoke(
        cli, ["map-quality", str(map_yaml), "--model", str(model_path), "--patch-size", "32"]
    )
    assert res.exit_code == 2 and "trained on 28 x 28 patches, not 32 x 32" in res.output
    tiny = tmp_path / "tiny.yaml"
    OccupancyGrid(np.zeros((20, 20), np.int8), 0.05).save(tiny)
    res = runner.invoke(cli, ["map-quality", str(tiny), "--model", str(model_path)])
    assert res.exit_code == 2 and "smaller than one 28 x 28 patch" in res.output


def test_load_grid_reads_map_yamls_images_and_worlds(room, map_yaml):
    name, grid = load_grid(str(map_yaml), 0.05, 0.196, 0.65)
    assert name == "room" and grid == room
    image = map_yaml.with_suffix(".pgm")
    name, grid = load_grid(str(image), 0.1, 0.196, 0.65)
    assert name == "room"
    np.testing.assert_array_equal(grid.cells, room.cells)
    np.testing.assert_array_equal(load_grid(str(image), 0.1)[1].cells, room.cells)
    name, grid = load_grid("corridor", 0.1, 0.196, 0.65)
    assert name == "corridor" and grid.resolution_m == 0.1
    _, solid = load_grid("corridor", 0.1, solid_worlds=True)
    assert not solid.unknown.any()
    # Scanned: the surfaces stay, the interiors of the thick blocks are unknown.
    assert grid.unknown.any() and (grid.unknown <= solid.occupied).all()
    np.testing.assert_array_equal(grid.free, solid.free)


def test_load_grid_reads_intel_with_the_data_readme_thresholds(shared_data):
    path = shared_data / "maps/ipa_coverage_planning/intel_map.png"
    assert IMAGE_THRESHOLDS[path.name] == (0.02, 0.155)
    _, grid = load_grid(str(path), 0.05)
    # The data README's class fractions for these thresholds: 0.56 / 0.08 / 0.36.
    assert grid.free.mean() == pytest.approx(0.56, abs=0.01)
    assert grid.occupied.mean() == pytest.approx(0.08, abs=0.01)
    assert grid.unknown.mean() == pytest.approx(0.36, abs=0.01)
    _, ros = load_grid(str(path), 0.05, 0.196, 0.65)
    assert ros.occupied.mean() < 0.5 * grid.occupied.mean()


def test_cli_bench_writes_scores_and_figures(cli, map_yaml, tmp_path):
    other = OccupancyGrid.from_world(scattered_world(15, (12.0, 9.0), seed=2), 0.1)
    other_yaml = other.save(tmp_path / "other.yaml")
    out = tmp_path / "bench"
    res = CliRunner().invoke(
        cli,
        [
            "map-quality-bench",
            "--train",
            str(map_yaml),
            "--test",
            str(other_yaml),
            "--out",
            str(out),
            *TINY_FLAGS,
        ],
    )
    assert res.exit_code == 0, res.output
    with (out / "scores.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert {"map", "defect", "method", "auroc", "average_precision", "iou"} <= set(rows[0])
    assert len(rows) == 2 * len(DEFECTS) * len(METHODS)
    assert {r["map"] for r in rows} == {"room", "other"}
    for name in ("room_defects.png", "other_defects.png", "auroc.png", "global_metrics.csv"):
        assert (out / name).is_file(), name


# --- Real maps --------------------------------------------------------------------------

# The real maps (the IPA images have no YAML; load_grid reads Intel with the data README's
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
    _, grid = load_grid(str(shared_data / path), 0.05)
    assert len(training_origins(grid, VAEConfig())) > 100
    coarse = dataclasses.replace(model, config=dataclasses.replace(model.config, stride=16))
    result = coarse.assess(grid)
    assert result.loss.shape == grid.shape
    assert np.isfinite(result.loss).all() and result.loss.max() > 0.0
    assert result.flags.any() and not result.flags.all()
