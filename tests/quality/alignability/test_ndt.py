"""2D NDT: cell Gaussians, analytic derivatives, D2D registration and its covariance."""

import math

import numpy as np
import pytest
from helpers import box_world

from quality.alignability.metrics import MetricConfig, covariance_metrics
from quality.alignability.ndt import (
    MapNDT,
    NDTConfig,
    covariance_at,
    d2d_objective,
    ndt_from_points,
    register,
    scan_cells,
    surface_points,
)
from worlds import FREE, OCCUPIED, InputError, LidarSpec, OccupancyGrid
from worlds.raycast import raycast
from worlds.se2 import compose, inverse

CONFIG = NDTConfig()
SPEC = LidarSpec(beams=360, max_range_m=8.0)


def _scan_points(grid: OccupancyGrid, poses: np.ndarray, spec: LidarSpec = SPEC) -> np.ndarray:
    """``(P, B, 2)`` sensor-frame end points of expected scans, NaN for no return."""
    r = raycast(grid, poses, spec).reshape(len(poses), -1)
    a = spec.angles()
    ok = np.isfinite(r)
    r0 = np.where(ok, r, 0.0)
    pts = np.stack([r0 * np.cos(a), r0 * np.sin(a)], axis=-1)
    return np.where(ok[..., None], pts, np.nan)


@pytest.fixture(scope="module")
def room():
    grid = OccupancyGrid.from_world(box_world(), 0.05)
    return grid, MapNDT.from_grid(grid, CONFIG)


def test_surface_points_lie_on_faces_between_occupied_and_free_cells(room):
    grid, _ = room
    pts = surface_points(grid)
    assert len(pts) > 100
    res = grid.resolution_m
    # Half a cell either side of a face point, across the face: one occupied, one not.
    u = pts[:, 0] / res
    on_x_face = np.abs(u - np.round(u)) < 1e-6
    offset = np.where(on_x_face[:, None], [0.5 * res, 0.0], [0.0, 0.5 * res])
    a = grid.values_at(pts - offset) == OCCUPIED
    b = grid.values_at(pts + offset) == OCCUPIED
    assert np.all(a != b)


def test_cell_gaussians_of_points_on_a_line_are_thin_not_singular():
    x = np.linspace(0.02, 0.48, 20)
    pts = np.stack([x, np.full_like(x, 0.3)], axis=-1)
    cell = ndt_from_points(pts, 0.5, CONFIG, np.zeros(2), np.array([0.5, 0.5]))
    assert cell.valid[0, 0]
    np.testing.assert_allclose(cell.means[0, 0], [0.25, 0.3], atol=1e-12)
    xx, xy, yy = cell.covs[0, 0]
    assert xx == pytest.approx(np.var(x, ddof=1))
    assert xy == pytest.approx(0.0, abs=1e-12)
    assert yy == pytest.approx(CONFIG.min_eigen_ratio * xx)


def test_scan_cells_pack_each_scan_and_skip_sparse_cells():
    pts = np.full((2, 6, 2), np.nan)
    pts[0, :4] = [[1.1, 1.1], [1.2, 1.3], [1.4, 1.2], [3.1, 3.1]]  # 3 in one cell, 1 alone
    pts[1, :3] = [[-1.1, 0.1], [-1.3, 0.2], [-1.2, 0.4]]
    cells = scan_cells(pts, 0.5, CONFIG)
    assert cells.start.tolist() == [0, 1, 2]
    np.testing.assert_allclose(cells.means[0], [3.7 / 3, 3.6 / 3], atol=1e-12)
    np.testing.assert_allclose(cells.means[1], [-1.2, 0.7 / 3], atol=1e-12)


def test_analytic_gradient_and_hessian_match_finite_differences(room):
    grid, ndt = room
    level = ndt.levels[-1]
    pose = np.array([[4.0, 4.0, 0.4]])
    cells = scan_cells(_scan_points(grid, pose), level.resolution_m, CONFIG)
    x = compose(inverse(ndt.origin), pose)[0] + [0.05, -0.03, 0.02]
    _, grad, hess = d2d_objective(level, cells, 0, x, CONFIG)
    h = 1e-6
    num_grad = np.zeros(3)
    num_hess = np.zeros((3, 3))
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        fp, gp, _ = d2d_objective(level, cells, 0, x + e, CONFIG)
        fm, gm, _ = d2d_objective(level, cells, 0, x - e, CONFIG)
        num_grad[k] = (fp - fm) / (2 * h)
        num_hess[:, k] = (gp - gm) / (2 * h)
    np.testing.assert_allclose(grad, num_grad, rtol=1e-5, atol=1e-8)
    np.testing.assert_allclose(hess, num_hess, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(hess, hess.T, atol=1e-10)


def test_registration_recovers_an_offset_in_a_structured_room(room):
    grid, ndt = room
    truth = np.array([[4.0, 4.0, 0.4], [7.5, 5.0, -2.0], [2.5, 3.0, 1.2]])
    pts = _scan_points(grid, truth)
    start = truth + np.array([[0.3, -0.2, 0.05], [-0.25, 0.25, -0.08], [0.2, 0.2, 0.1]])
    result = register(ndt, pts, start, CONFIG)
    err = result.poses - truth
    assert np.abs(err[:, :2]).max() < 0.03
    assert np.abs(err[:, 2]).max() < 0.01
    assert result.converged.all()
    assert np.all(result.iterations >= 1)
    # The same inputs give the same numbers.
    again = register(ndt, pts, start, CONFIG)
    assert np.array_equal(again.poses, result.poses)
    assert np.array_equal(again.covariances, result.covariances)


def test_single_scan_shapes_are_accepted(room):
    grid, ndt = room
    pose = np.array([4.0, 4.0, 0.4])
    result = register(ndt, _scan_points(grid, pose[None])[0], pose, CONFIG)
    assert result.poses.shape == (1, 3) and result.covariances.shape == (1, 3, 3)


def test_covariance_is_symmetric_positive_definite_and_worst_along_a_corridor():
    res = 0.05
    h, w = 80, 600
    yy = (np.mgrid[0:h, 0:w][0] + 0.5) * res
    corridor = np.where((yy < 0.5) | (yy > 3.5), OCCUPIED, FREE).astype(np.int8)
    grid = OccupancyGrid(corridor, res)
    ndt = MapNDT.from_grid(grid, CONFIG)
    poses = np.array([[15.0, 2.0, 0.0], [15.0, 2.0, 1.0]])
    cov = covariance_at(ndt, _scan_points(grid, poses), poses, CONFIG)
    np.testing.assert_allclose(cov, np.swapaxes(cov, 1, 2), atol=1e-15)
    assert np.all(np.linalg.eigvalsh(cov) > 0.0)
    for c in cov:
        vals, vecs = np.linalg.eigh(c[:2, :2])
        assert abs(vecs[0, 1]) > 0.99  # the worst direction is the corridor's axis (x)
        assert vals[1] > 4.0 * vals[0]


def test_scan_without_returns_reads_as_the_caps(room):
    _, ndt = room
    pts = np.full((1, 30, 2), np.nan)
    cov = covariance_at(ndt, pts, [[4.0, 4.0, 0.0]], CONFIG)
    m = covariance_metrics(cov, MetricConfig())
    assert m.pos_std_m[0] == pytest.approx(MetricConfig().std_cap_m, rel=1e-6)
    assert m.yaw_std_rad[0] == pytest.approx(MetricConfig().yaw_std_cap_rad, rel=1e-6)
    result = register(ndt, pts, [[4.0, 4.0, 0.0]], CONFIG)
    assert np.array_equal(result.poses, [[4.0, 4.0, 0.0]]) and result.converged.all()


def test_isotropic_mean_noise_reproduces_the_reference_sandwich(room):
    grid, ndt = room
    pose = np.array([[4.0, 4.0, 0.4]])
    pts = _scan_points(grid, pose)
    spread = covariance_at(ndt, pts, pose, CONFIG)
    reference = covariance_at(ndt, pts, pose, NDTConfig(cell_spread_weight=0.0))
    # Adding the cells' spread to the means' noise can only widen the covariance.
    assert np.all(np.linalg.eigvalsh(spread[0] - reference[0]) > -1e-12)
    assert math.sqrt(reference[0, 0, 0]) < 0.03


def test_map_without_occupied_cells_has_no_ndt():
    with pytest.raises(InputError, match="no occupied cells"):
        MapNDT.from_grid(OccupancyGrid(np.zeros((10, 10), np.int8), 0.1), CONFIG)


def test_mismatched_inputs_are_rejected(room):
    _, ndt = room
    with pytest.raises(InputError, match="points_sensor"):
        register(ndt, np.zeros((2, 5, 2)), np.zeros((3, 3)), CONFIG)
    with pytest.raises(InputError, match="resolutions"):
        register(ndt, np.zeros((1, 5, 2)), np.zeros((1, 3)), NDTConfig(resolutions_m=(0.5,)))


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [({"resolutions_m": ()}, "resolutions_m"), ({"n_neighbours": 0}, "n_neighbours"),
     ({"d2": 0.0}, "d2"), ({"mean_std_m": 0.0, "cell_spread_weight": 0.0}, "cell_spread_weight")],
)  # fmt: skip
def test_bad_ndt_config_names_the_field(kwargs, name):
    with pytest.raises(InputError, match=f"ndt.{name}"):
        NDTConfig(**kwargs)


def test_ndt_config_takes_a_list_of_resolutions_as_floats():
    config = NDTConfig(resolutions_m=[1, 0.5])
    assert config.resolutions_m == (1.0, 0.5)
    assert all(isinstance(r, float) for r in config.resolutions_m)
    with pytest.raises(InputError, match=r"ndt\.resolutions_m\.1"):
        NDTConfig(resolutions_m=(1.0, -0.5))
