"""Observable cells of a mapping defect and the oracle's AP: a corridor never revisited
after the jump hides most of its defect, a room seen again shows it (its doubled walls
lie beside the mixed cells, not on them); the exact expected AP agrees with shuffled
rankings."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from helpers import square_room_log
from sklearn.metrics import average_precision_score

from quality.maps.build import (
    MapBuildConfig,
    build_grid,
    corrupt_poses,
    defect_mask,
    grid_frame,
)
from quality.maps.observability import (
    N_STRATA,
    error_groups,
    expected_average_precision,
    kind_prior_rates,
    kind_prior_score,
    mixed_cells,
    observable_cells,
    oracle_average_precision,
    wall_strata,
)
from worlds.carmen import read_carmen
from worlds.errors import InputError
from worlds.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from worlds.lidar import Scan

CONFIG = MapBuildConfig(resolution_m=0.1, margin_m=0.5)
# The corridor robot's range: only the next 3 m are seen, so nothing is seen twice far apart.
SHORT = MapBuildConfig(resolution_m=0.1, margin_m=0.5, max_range_m=3.0)


def corridor_scans(length_m: float = 40.0, width_m: float = 2.0) -> list[Scan]:
    """A robot driving once down the middle of a straight corridor, facing along it."""
    angles = np.linspace(-np.pi / 2, np.pi / 2, 91)
    c, s = np.cos(angles), np.sin(angles)
    scans = []
    for x in np.arange(1.0, length_m - 1.0, 0.25):
        with np.errstate(divide="ignore"):
            side = np.where(s > 0, width_m / 2 / s, -width_m / 2 / s)
            end = np.where(c > 0, (length_m - x) / c, np.inf)
        pose = np.array([x, width_m / 2, 0.0])
        scans.append(Scan(np.minimum(np.abs(side), end), angles, pose))
    return scans


def defect_of(scans, seed: int, defect: str = "registration", config: MapBuildConfig = CONFIG):
    poses = np.array([s.pose_world for s in scans])
    frame = grid_frame(scans, poses, config)
    bad, what = corrupt_poses(poses, defect, np.random.default_rng(seed))
    clean = build_grid(scans, poses, config, frame)
    damaged = build_grid(scans, bad, config, frame)
    mixed = mixed_cells(scans, bad, error_groups(what, len(scans), config), config, frame)
    return defect_mask(clean, damaged), mixed


def share(mask, mixed, context_cells: float) -> float:
    return observable_cells(mask, mixed, context_cells).sum() / mask.sum()


@pytest.fixture(scope="module")
def room_scans(tmp_path_factory):
    return read_carmen(square_room_log(tmp_path_factory.mktemp("log") / "room.log")).scans


def test_a_jump_never_revisited_hides_most_of_its_defect():
    mask, mixed = defect_of(corridor_scans(), seed=0, config=SHORT)
    assert mask.sum() > 100
    # Even half a metre of context finds only the seam at the jump.
    assert share(mask, mixed, 5) < 0.25


def test_a_jump_in_a_room_seen_again_shows_most_of_it(room_scans):
    mask, mixed = defect_of(room_scans, seed=0)
    # The moved walls lie beyond the walls the earlier scans saw, where only the later
    # scans reach: a doubled wall, plain to see, but next to the mixed cells, not on them.
    assert share(mask, mixed, 0) < 0.3
    assert share(mask, mixed, 5) > 0.9


def test_context_adds_cells_near_mixed_ones_only(room_scans):
    mask, mixed = defect_of(room_scans, seed=1, defect="loop_closure")
    near = [observable_cells(mask, mixed, r) for r in (0, 1, 3)]
    assert np.all(near[0] <= near[1]) and np.all(near[1] <= near[2])
    assert near[0].sum() < near[2].sum() <= mask.sum()
    assert not observable_cells(mask, np.zeros_like(mixed), 3).any()


def test_one_group_mixes_nothing(room_scans):
    poses = np.array([s.pose_world for s in room_scans])
    frame = grid_frame(room_scans, poses, CONFIG)
    groups = np.zeros(len(room_scans), np.int64)
    assert not mixed_cells(room_scans, poses, groups, CONFIG, frame).any()
    groups[len(groups) // 2 :] = 1
    assert mixed_cells(room_scans, poses, groups, CONFIG, frame).any()
    with pytest.raises(InputError, match="scan groups"):
        mixed_cells(room_scans, poses, groups[:3], CONFIG, frame)


def test_error_groups_split_a_jump_in_two_and_a_drift_in_cell_steps(room_scans):
    poses = np.array([s.pose_world for s in room_scans])
    _, jump = corrupt_poses(poses, "registration", np.random.default_rng(0))
    groups = error_groups(jump, len(poses), CONFIG)
    assert set(groups[: jump.first_scan]) == {0} and len(set(groups[jump.first_scan :])) == 1
    assert groups[-1] > 0
    _, drift = corrupt_poses(poses, "loop_closure", np.random.default_rng(0))
    groups = error_groups(drift, len(poses), CONFIG)
    n = groups.max()
    dx, dy, dyaw = drift.error
    # n steps of the error move a point at the beams' range by at most one cell each.
    assert (np.hypot(dx, dy) + CONFIG.max_range_m * abs(dyaw)) / n <= CONFIG.resolution_m
    assert np.all(np.diff(groups) >= 0) and set(groups[: drift.first_scan]) == {0}
    assert set(groups[drift.last_scan :]) == {n}


def test_expected_average_precision_is_the_mean_over_every_arrangement():
    sizes, positives = (3, 4, 5, 2), (2, 2, 1, 0)
    # Every placement of each block's positives is equally likely: average them all.
    placements = [
        [np.isin(np.arange(n), c) for c in itertools.combinations(range(n), p)]
        for n, p in zip(sizes, positives, strict=True)
    ]
    score = -np.arange(sum(sizes), dtype=float)
    aps = [
        average_precision_score(np.concatenate(blocks), score)
        for blocks in itertools.product(*placements)
    ]
    assert expected_average_precision(np.array(sizes), np.array(positives)) == pytest.approx(
        np.mean(aps), rel=1e-12
    )
    assert expected_average_precision(np.array([4, 9]), np.array([4, 0])) == 1.0
    assert np.isnan(expected_average_precision(np.array([4]), np.array([0])))


def test_oracle_ranks_observable_cells_first_and_strata_help():
    rng = np.random.default_rng(1)
    mask = rng.random(2000) < 0.1
    observable = mask & (rng.random(2000) < 0.3)
    assert oracle_average_precision(mask, mask) == 1.0
    random_rest = oracle_average_precision(mask, observable)
    # A stratum holding most of the defect lifts the oracle; one stratum changes nothing.
    strata = (mask & (rng.random(2000) < 0.8)).astype(np.int64)
    assert oracle_average_precision(mask, observable, strata) > random_rest + 0.1
    assert oracle_average_precision(mask, observable, np.zeros(2000, np.int64)) == random_rest
    assert mask.mean() < oracle_average_precision(mask, np.zeros_like(mask)) < 0.2
    with pytest.raises(InputError, match="mask cells"):
        oracle_average_precision(mask, ~mask)


def test_wall_strata_separate_states_and_wall_distances(room_scans):
    grid = build_grid(room_scans, config=CONFIG)
    strata = wall_strata(grid)
    assert len(np.unique(strata[grid.occupied])) == 1
    assert not np.isin(strata[grid.free], strata[grid.occupied]).any()
    assert len(np.unique(strata[grid.free])) > 5


def test_wall_strata_are_the_same_kinds_on_every_map():
    # One wall in free space, with and without an unknown margin: a cell's stratum depends
    # on its state and wall distance only, not on which states the map holds.
    cells = np.full((9, 9), FREE, np.int8)
    cells[:, 4] = OCCUPIED
    margin = np.pad(cells, 2, constant_values=UNKNOWN)
    plain, padded = wall_strata(OccupancyGrid(cells, 0.1)), wall_strata(OccupancyGrid(margin, 0.1))
    np.testing.assert_array_equal(plain, padded[2:-2, 2:-2])
    assert padded.max() < N_STRATA and len(np.unique(plain)) == 5  # the wall, 1-4 cells off


def test_kind_prior_learns_each_kinds_defect_share_and_scores_by_it():
    cells = np.full((6, 8), FREE, np.int8)
    cells[:, 0] = OCCUPIED
    grid = OccupancyGrid(cells, 0.1)
    domain = np.ones(cells.shape, bool)
    domain[:, -1] = False  # outside the domain: not counted
    # The wall is a defect on one map and not on the other; of the free cells beside it,
    # the top half on the first map; the domain's last column would be all defect.
    mask = np.zeros(cells.shape, bool)
    mask[:, 0] = True
    mask[3:, 1] = True
    mask[:, -1] = True
    rates = kind_prior_rates([(grid, mask, domain), (grid, np.zeros_like(mask), domain)])
    strata = wall_strata(grid)
    assert rates[strata[0, 0]] == 0.5 and rates[strata[0, 1]] == 0.25
    assert rates[strata[0, 5]] == 0.0 and rates[strata[0, 7]] == 0.0  # 7: outside only
    assert np.count_nonzero(rates) == 2
    score = kind_prior_score(grid, rates)
    assert score.dtype == np.float32 and score[2, 0] == 0.5 and score[5, 1] == 0.25
    with pytest.raises(InputError, match="rates"):
        kind_prior_score(grid, rates[:-1])
