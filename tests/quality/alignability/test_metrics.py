"""Per-pose alignability metrics: known answers on exact and rasterised geometry, bad input."""

import math

import numpy as np
import pytest

from quality.alignability.layers import AlignabilityConfig, MapContext, fill_values, pose_metrics
from quality.alignability.metrics import (
    MetricConfig,
    NormalField,
    ScanGeometry,
    covariance_metrics,
    cramer_rao_covariance,
    fisher_information,
    nobili_alpha,
    overlap,
    resolve_range_std,
    scan_geometry,
)
from worlds import FREE, OCCUPIED, InputError, LidarSpec, OccupancyGrid

RES = 0.05
SIGMA = 0.01
CONFIG = MetricConfig()


def _grid(occupied: np.ndarray) -> OccupancyGrid:
    return OccupancyGrid(np.where(occupied, OCCUPIED, FREE).astype(np.int8), RES)


def _centres(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    yy, xx = (np.mgrid[0:h, 0:w] + 0.5) * RES
    return xx, yy


def _exact_geometry(directions: np.ndarray, ranges: np.ndarray, normals: np.ndarray):
    """A one-pose ScanGeometry from exact beams (every beam on the map with a normal)."""
    hit = np.isfinite(ranges)
    return ScanGeometry(ranges[None], directions[None], normals[None], hit[None], hit[None].copy())


def _beams(n: int) -> np.ndarray:
    a = -np.pi + 2 * np.pi * np.arange(n) / n
    return np.stack([np.cos(a), np.sin(a)], axis=-1)


# --- exact geometry: the formulas' known answers ----------------------------------------


def test_centre_of_a_round_room_hides_the_heading_and_fixes_position_isotropically():
    n, radius = 360, 3.0
    d = _beams(n)
    geo = _exact_geometry(d, np.full(n, radius), -d)  # normals point back at the centre
    assert nobili_alpha(geo, CONFIG)[0] == pytest.approx(1.0, abs=1e-9)
    m = covariance_metrics(cramer_rao_covariance(geo, SIGMA, CONFIG), CONFIG)
    # Perpendicular hits carry no heading information: the heading std is the cap.
    assert m.yaw_std_rad[0] == pytest.approx(CONFIG.yaw_std_cap_rad, rel=1e-6)
    # I_tt = N / (2 sigma^2) * identity, so the worst position std is sigma * sqrt(2 / N).
    assert m.pos_std_m[0] == pytest.approx(SIGMA * math.sqrt(2.0 / n), rel=1e-6)


def test_single_straight_wall_leaves_the_along_wall_direction_unconstrained():
    d = _beams(360)
    down = d[:, 1] < -0.2  # beams that reach the wall y = 0 from (0, 1.5)
    ranges = np.where(down, 1.5 / np.where(down, -d[:, 1], 1.0), np.inf)
    normals = np.where(down[:, None], [0.0, 1.0], 0.0)
    geo = _exact_geometry(d, ranges, normals)
    geo = ScanGeometry(geo.ranges_m, geo.directions, geo.normals, down[None], down[None])
    assert nobili_alpha(geo, CONFIG)[0] == pytest.approx(0.0, abs=1e-12)
    info = fisher_information(geo, SIGMA, CONFIG)[0]
    assert np.allclose(info[0], 0.0)  # no beam tells anything about x
    cov = cramer_rao_covariance(geo, SIGMA, CONFIG)
    m = covariance_metrics(cov, CONFIG)
    assert m.pos_std_m[0] == pytest.approx(CONFIG.std_cap_m, rel=1e-6)
    assert math.sqrt(cov[0, 1, 1]) < 0.01  # across the wall it is well fixed
    assert m.yaw_std_rad[0] < 0.01


def test_grazing_beams_are_left_out_of_the_bound():
    d = np.array([[1.0, 0.0], [math.cos(1.5), math.sin(1.5)]])
    n = np.array([[-1.0, 0.0], [-1.0, 0.0]])  # the second beam meets its wall at ~86 deg
    both = fisher_information(_exact_geometry(d, np.array([2.0, 5.0]), n), SIGMA, CONFIG)
    first = fisher_information(_exact_geometry(d[:1], np.array([2.0]), n[:1]), SIGMA, CONFIG)
    np.testing.assert_allclose(both, first)
    assert first[0, 0, 0] == pytest.approx(SIGMA**-2)


def test_overlap_counts_beams_on_the_map_over_all_beams():
    on = np.array([[True, False, True, True]])
    geo = ScanGeometry(np.ones((1, 4)), np.zeros((1, 4, 2)), np.zeros((1, 4, 2)), on, on)
    assert overlap(geo)[0] == pytest.approx(0.75)


# --- bad input: defined values, never NaN ---------------------------------------------------


def test_a_scan_without_beams_gets_defined_values():
    empty = ScanGeometry(
        np.zeros((2, 0)), np.zeros((2, 0, 2)), np.zeros((2, 0, 2)),
        np.zeros((2, 0), bool), np.zeros((2, 0), bool),
    )  # fmt: skip
    assert np.array_equal(overlap(empty), [0.0, 0.0])
    assert np.array_equal(nobili_alpha(empty, CONFIG), [0.0, 0.0])
    m = covariance_metrics(cramer_rao_covariance(empty, SIGMA, CONFIG), CONFIG)
    assert np.allclose(m.pos_std_m, CONFIG.std_cap_m, rtol=1e-6)
    assert np.allclose(m.yaw_std_rad, CONFIG.yaw_std_cap_rad, rtol=1e-6)


def test_too_few_normals_give_alpha_zero():
    d = _beams(8)
    geo = _exact_geometry(d, np.full(8, 2.0), -d)
    assert nobili_alpha(geo, MetricConfig(min_normals=9))[0] == 0.0
    assert nobili_alpha(geo, MetricConfig(min_normals=8))[0] == pytest.approx(1.0)


def test_noise_free_lidar_needs_an_explicit_sigma():
    with pytest.raises(InputError, match="range_std_m"):
        resolve_range_std(0.0, MetricConfig())
    assert resolve_range_std(0.0, MetricConfig(range_std_m=0.03)) == 0.03
    assert resolve_range_std(0.02, MetricConfig()) == 0.02


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [({"min_normals": 1}, "min_normals"), ({"max_incidence_rad": 2.0}, "max_incidence_rad"),
     ({"std_cap_m": 0.0}, "std_cap_m"), ({"range_std_m": -1.0}, "range_std_m")],
)  # fmt: skip
def test_bad_metric_config_names_the_field(kwargs, name):
    with pytest.raises(InputError, match=rf"alignability\.metrics\.{name}"):
        MetricConfig(**kwargs)


# --- map normals from the signed distance field --------------------------------------------


def test_normals_of_a_straight_wall_point_into_free_space():
    _, yy = _centres(60, 100)
    field = NormalField.from_grid(_grid(yy < 1.0), smoothing_cells=2.0)
    pts = np.array([[1.3, 1.0], [2.71, 1.0], [4.0, 1.02]])
    normals, dist, valid = field.sample(pts)
    assert valid.all()
    np.testing.assert_allclose(normals, [[0.0, 1.0]] * 3, atol=1e-6)
    assert np.all(dist < 0.03)
    _, dist_free, _ = field.sample([[2.0, 2.5]])
    assert dist_free[0] == pytest.approx(1.5, abs=0.03)


def test_normals_of_a_rotated_wall_follow_the_wall_not_its_staircase():
    xx, yy = _centres(200, 200)
    angle = math.radians(30.0)
    # Half-plane below the line through (5, 5) at 30 degrees.
    occupied = (-(xx - 5) * math.sin(angle) + (yy - 5) * math.cos(angle)) < 0.0
    field = NormalField.from_grid(_grid(occupied), smoothing_cells=2.0)
    t = np.linspace(-3, 3, 25)
    pts = np.stack([5 + t * math.cos(angle), 5 + t * math.sin(angle)], axis=-1)
    normals, _, valid = field.sample(pts)
    assert valid.all()
    err = np.degrees(np.arccos(np.clip(normals @ [-math.sin(angle), math.cos(angle)], -1, 1)))
    assert err.max() < 6.0


def test_map_without_structure_has_no_normals():
    field = NormalField.from_grid(_grid(np.zeros((20, 20), bool)))
    normals, dist, valid = field.sample([[0.5, 0.5]])
    assert not valid.any() and np.isinf(dist).all() and np.all(normals == 0.0)


def test_scan_geometry_flags_returns_off_the_map():
    _, yy = _centres(60, 100)
    field = NormalField.from_grid(_grid(yy < 1.0))
    # A return 1 m short of the wall (a person in the way) is not on the map.
    geo = scan_geometry(field, [[2.0, 2.5, 0.0]], [[1.5, 0.5, np.inf]],
                        [-np.pi / 2, -np.pi / 2, 0.0], CONFIG)  # fmt: skip
    assert geo.on_map[0].tolist() == [True, False, False]
    assert overlap(geo)[0] == pytest.approx(1 / 3)


# --- rasterised worlds through pose_metrics -------------------------------------------------


@pytest.fixture(scope="module")
def synthetic_metrics():
    """All metrics at one pose in each synthetic room (6 m lidar, 1 cm noise)."""
    xx, yy = _centres(200, 800)
    xr, yr = _centres(240, 240)
    cases = {
        "wall": (_grid(yy < 0.2), [20.0, 2.0, 0.3]),
        "corner": (_grid((yy < 0.2) | (xx < 0.2)), [2.0, 2.0, 0.3]),
        "round": (_grid(np.hypot(xr - 6, yr - 6) > 4.0), [6.0, 6.0, 0.3]),
        "square": (_grid((np.abs(xr - 6) > 3.6) | (np.abs(yr - 6) > 3.6)), [6.0, 6.0, 0.3]),
    }
    spec = LidarSpec(max_range_m=6.0, range_noise_std_m=SIGMA)
    out = {}
    for name, (grid, pose) in cases.items():
        ctx = MapContext.build(grid, spec, AlignabilityConfig())
        out[name] = {k: float(v[0]) for k, v in pose_metrics(ctx, [pose]).items()}
    return out


def test_rasterised_wall_is_degenerate_along_itself(synthetic_metrics):
    wall, corner = synthetic_metrics["wall"], synthetic_metrics["corner"]
    assert wall["alpha_nobili"] < 0.01 < 0.5 < corner["alpha_nobili"]
    assert wall["crb_pos_std_m"] == pytest.approx(CONFIG.std_cap_m, rel=1e-3)
    assert corner["crb_pos_std_m"] < 0.01
    # NDT cells discretise the wall, so its along-wall std is finite, yet clearly worse.
    assert wall["ndt_pos_std_m"] > 2.5 * corner["ndt_pos_std_m"]
    assert wall["ndt_trace_m2"] > 3.0 * corner["ndt_trace_m2"]


def test_rasterised_round_room_hides_the_heading(synthetic_metrics):
    rnd, sq = synthetic_metrics["round"], synthetic_metrics["square"]
    assert rnd["alpha_nobili"] > 0.95 and sq["alpha_nobili"] > 0.95
    # Only the staircase of the rasterised circle gives any heading information.
    assert rnd["crb_yaw_std_rad"] > 10.0 * sq["crb_yaw_std_rad"]
    assert rnd["ndt_yaw_std_rad"] > 1.5 * sq["ndt_yaw_std_rad"]
    assert rnd["crb_pos_std_m"] < 0.002 and sq["crb_pos_std_m"] < 0.002


def test_all_beams_at_max_range_give_the_fill_values():
    _, yy = _centres(60, 400)
    spec = LidarSpec(beams=90, max_range_m=2.0, range_noise_std_m=SIGMA)
    ctx = MapContext.build(_grid(yy < 0.2), spec, AlignabilityConfig())
    far = pose_metrics(ctx, [[10.0, 2.8, 0.0]])  # 2.6 m from the only wall
    measured = pose_metrics(ctx, [[10.0, 2.8, 0.0]], np.full((1, 90), np.inf))
    fill = fill_values(CONFIG)
    for values in (far, measured):
        for name, v in values.items():
            assert np.isfinite(v).all()
            assert v[0] == pytest.approx(fill[name], rel=1e-3, abs=1e-9), name


def test_measured_scan_of_the_wrong_size_is_rejected():
    _, yy = _centres(60, 100)
    ctx = MapContext.build(_grid(yy < 0.2), LidarSpec(beams=90), AlignabilityConfig())
    with pytest.raises(InputError, match="90 beams"):
        pose_metrics(ctx, [[2.0, 1.0, 0.0]], np.ones((1, 45)))
