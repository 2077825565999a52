"""The map-quality VAE's parts: remapping, patches, coverage, network losses, symmetries,
and the torch session."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from helpers import room_grid, scattered_world

from quality.maps.vae_net import (
    VAEConfig,
    cell_losses,
    coverage,
    patch_classes,
    patch_origins,
    remap_cells,
    scored_origins,
    symmetry,
    torch_session,
    training_origins,
)
from worlds.errors import InputError
from worlds.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid

# 16-cell patches every 4 cells, as the tiny model of the VAE tests.
PATCHES = VAEConfig(patch_size=16, stride=4)


@pytest.fixture(scope="module")
def room() -> OccupancyGrid:
    return room_grid()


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
    for r, c in scored_origins(room, PATCHES):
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


def test_torch_session_restores_global_state():
    threads = torch.get_num_threads()
    deterministic = torch.are_deterministic_algorithms_enabled()
    with torch_session(0, torch.device("cpu")):
        assert torch.get_num_threads() == 1
        assert torch.are_deterministic_algorithms_enabled()
    assert torch.get_num_threads() == threads
    assert torch.are_deterministic_algorithms_enabled() == deterministic


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [({"patch_size": 30}, "patch_size"), ({"channels": (16,)}, "channels"),
     ({"channels": (16, 0)}, "channels"), ({"val_fraction": 1.0}, "val_fraction"),
     ({"learning_rate": 0.0}, "learning_rate"), ({"threshold_percentile": 101.0},
     "threshold_percentile"), ({"augment": 1}, "augment")],
)  # fmt: skip
def test_bad_vae_config_names_the_field(kwargs, name):
    with pytest.raises(InputError, match=rf"vae\.{name}"):
        VAEConfig(**kwargs)
    assert VAEConfig(channels=[8, 16]).channels == (8, 16)
