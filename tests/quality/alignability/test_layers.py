"""Alignability maps: acceptance on the shipped worlds, sampling, cost maps, files, building."""

import dataclasses
import itertools
import math

import numpy as np
import pytest
import yaml
from helpers import box_world

from quality.alignability.layers import (
    LAYERS,
    NAV2_COST_SCALE,
    AlignabilityConfig,
    AlignabilityMap,
    build_alignability_map,
    costmap_for_grid,
    fill_values,
    layer_cells,
)
from quality.alignability.nav2 import costs_from_values, nav2_parameters
from worlds import OCCUPIED, UNKNOWN, InputError, LidarSpec, OccupancyGrid
from worlds.catalog import resolve_world
from worlds.config import from_mapping
from worlds.grid import load_map, load_map_values
from worlds.layout import MOUTH_OFFSET_M
from worlds.se2 import inverse, transform_points

LIDAR_12 = LidarSpec(beams=360, max_range_m=12.0, range_noise_std_m=0.02)


LIDAR_6 = LidarSpec(beams=360, max_range_m=6.0, range_noise_std_m=0.02)


RANGES = {"12m": LIDAR_12, "6m": LIDAR_6}


@pytest.fixture(scope="module")
def warehouse_maps():
    world = resolve_world("warehouse")
    grid = OccupancyGrid.from_world(world, 0.05)
    return world, grid, {k: build_alignability_map(grid, s) for k, s in RANGES.items()}


@pytest.fixture(scope="module")
def corridor_maps():
    world = resolve_world("corridor")
    grid = OccupancyGrid.from_world(world, 0.05)
    return world, grid, {k: build_alignability_map(grid, s) for k, s in RANGES.items()}


@pytest.fixture(scope="module")
def small():
    grid = OccupancyGrid.from_world(box_world(), 0.05)
    spec = LidarSpec(beams=180, max_range_m=8.0, range_noise_std_m=0.02)
    return grid, spec, build_alignability_map(grid, spec)


def _warehouse_regions(world, amap):
    """Masks of aisle-centre cells and of open-area cells, from the shelves' geometry."""
    shelves = np.array([b.corners() for b in world.obstacles if b.kind == "shelf"])
    x0, x1 = shelves[..., 0].min(), shelves[..., 0].max()
    y0, y1 = shelves[..., 1].min(), shelves[..., 1].max()
    aisle_y = np.array([p.y for n, p in world.waypoints.items() if n.endswith("_w")])
    centres, _ = layer_cells(OccupancyGrid.from_world(world, 0.05), amap.resolution_m)
    x, y = centres[..., 0], centres[..., 1]
    near_centre = np.abs(y[..., None] - aisle_y).min(axis=-1) <= amap.resolution_m / 2
    aisle = near_centre & (x > x0) & (x < x1) & amap.evaluated
    open_area = ((x < x0) | (x > x1) | (y < y0) | (y > y1)) & amap.evaluated
    return aisle, open_area


@pytest.mark.parametrize("lidar", list(RANGES))
def test_warehouse_aisle_centres_are_at_most_half_as_alignable_as_open_areas(warehouse_maps, lidar):
    world, _, maps = warehouse_maps
    amap = maps[lidar]
    aisle, open_area = _warehouse_regions(world, amap)
    assert aisle.sum() > 200 and open_area.sum() > 1000
    alpha = amap.layer("alpha_nobili")
    assert alpha[aisle].mean() <= 0.5 * alpha[open_area].mean()
    # The covariance layers agree that aisles are where position is worst known.
    for name in ("crb_pos_std_m", "ndt_pos_std_m", "ndt_trace_m2"):
        layer = amap.layer(name)
        assert np.median(layer[aisle]) > 1.3 * np.median(layer[open_area]), name


@pytest.mark.parametrize("lidar", list(RANGES))
def test_corridor_middles_score_lower_than_junctions_and_ends(corridor_maps, lidar):
    world, _, maps = corridor_maps
    amap = maps[lidar]
    wp = world.waypoints
    n = sum(1 for name in wp if name.startswith("corridor_") and name.endswith("_w"))
    for j in range(1, n + 1):
        y = wp[f"corridor_{j}_w"].y
        x_start = wp[f"corridor_{j}_w"].x + MOUTH_OFFSET_M
        x_end = wp[f"corridor_{j}_e"].x - MOUTH_OFFSET_M
        x_junction = [p.x for name, p in wp.items() if name.startswith(f"junction_{j}_")]
        stops = [x_start, *sorted(x_junction), x_end]
        middles = [(a + b) / 2.0 for a, b in itertools.pairwise(stops)]
        ends = [x_start + 0.5, x_end - 0.5]
        places = (("middle", middles), ("junction", x_junction), ("end", ends))
        alpha = {k: amap.value_at("alpha_nobili", [[x, y] for x in xs]) for k, xs in places}
        crb = {k: amap.value_at("crb_pos_std_m", [[x, y] for x in xs]) for k, xs in places}
        for better in ("junction", "end"):
            assert alpha["middle"].max() < alpha[better].min()
            assert crb["middle"].min() > crb[better].max()


def test_layers_are_finite_everywhere_with_fill_values_off_free_cells(warehouse_maps):
    _, grid, maps = warehouse_maps
    amap = maps["12m"]
    assert set(amap.names) == set(LAYERS)
    fill = fill_values(AlignabilityConfig().metrics)
    for name in amap.names:
        layer = amap.layer(name)
        assert np.isfinite(layer).all()
        assert np.all(layer[~amap.evaluated] == fill[name])
    centres, free = layer_cells(grid, amap.resolution_m)
    assert np.array_equal(free, amap.evaluated)
    assert not np.any(grid.values_at(centres[amap.evaluated]) == OCCUPIED)


def test_value_at_reproduces_cell_centres_and_ignores_walls(small):
    grid, _, amap = small
    centres, free = layer_cells(grid, amap.resolution_m)
    for name in ("alpha_nobili", "crb_pos_std_m"):
        layer = amap.layer(name)
        for method in ("bilinear", "nearest"):
            got = amap.value_at(name, centres[free], method)
            np.testing.assert_allclose(got, layer[free], rtol=1e-12)
    # Between a free cell and a wall cell, bilinear keeps to the free cell's value.
    iy, ix = np.argwhere(free & ~np.roll(free, -1, axis=1))[0]
    between = centres[iy, ix] + [0.5 * amap.resolution_m, 0.0]
    assert amap.value_at("alpha_nobili", between) == pytest.approx(
        amap.layer("alpha_nobili")[iy, ix]
    )
    outside = amap.value_at("overlap", [[-5.0, 3.0], [3.0, 100.0]])
    assert np.array_equal(outside, [amap.fill["overlap"]] * 2)
    with pytest.raises(InputError, match="method"):
        amap.value_at("overlap", [[1.0, 1.0]], "cubic")
    with pytest.raises(InputError, match="unknown layer"):
        amap.value_at("colour", [[1.0, 1.0]])


def _numpy_value_at(amap, name, points_xy, method):
    """``value_at`` as numpy expressions (the code before its compiled pass)."""
    values, (h, w) = amap.layer(name), amap.shape
    p = np.asarray(points_xy, dtype=float)
    g = transform_points(inverse(amap.origin), p.reshape(-1, 2)) / amap.resolution_m
    inside = (g[:, 0] >= 0.0) & (g[:, 0] <= w) & (g[:, 1] >= 0.0) & (g[:, 1] <= h)
    inside &= np.isfinite(g).all(axis=1)
    g = np.where(np.isfinite(g), g, 0.0)
    fill = amap.fill[name]
    if method == "nearest":
        ix = np.clip(np.floor(g[:, 0]).astype(int), 0, w - 1)
        iy = np.clip(np.floor(g[:, 1]).astype(int), 0, h - 1)
        out = values[iy, ix]
    else:
        u, v = g[:, 0] - 0.5, g[:, 1] - 0.5
        i0, j0 = np.floor(u).astype(int), np.floor(v).astype(int)
        fu, fv = u - i0, v - j0
        total, weight = np.zeros(len(g)), np.zeros(len(g))
        for di, dj, wk in ((0, 0, (1 - fu) * (1 - fv)), (1, 0, fu * (1 - fv)),
                           (0, 1, (1 - fu) * fv), (1, 1, fu * fv)):  # fmt: skip
            ix, iy = np.clip(i0 + di, 0, w - 1), np.clip(j0 + dj, 0, h - 1)
            wk = wk * amap.evaluated[iy, ix]
            total += wk * values[iy, ix]
            weight += wk
        out = np.where(weight > 0.0, total / np.where(weight > 0.0, weight, 1.0), fill)
    return np.where(inside, out, fill).reshape(p.shape[:-1])


@pytest.mark.numerics
def test_value_at_is_the_numpy_formula_within_rounding(small):
    """The compiled pass takes the numpy expressions' operations in their order (equal
    today); nearest values are a cell's (a lookup), bilinear ones a weighted mean of up to
    four (layer values from -29 to 200, some 0 or a log-determinant near 0): relative
    1e-12, absolute 1e-12 bound whatever rounding another build gives the weights. The
    points include cell edges, where the same transform feeds the same floor on both
    sides."""
    _, _, amap = small
    moved = dataclasses.replace(amap, origin=np.array([1.3, -0.7, 0.4]))
    rng = np.random.default_rng(3)
    for m in (amap, moved):
        h, w = m.shape
        size = np.array([w, h]) * m.resolution_m
        corner = transform_points(m.origin, np.array([[0.0, 0.0]]))[0]
        points = np.concatenate(
            [
                transform_points(m.origin, rng.uniform(-0.1, 1.1, (4000, 2)) * size),
                # Cell centres, cell corners and the map's edges, exactly.
                transform_points(
                    m.origin, np.array([[0.5, 0.5], [1.0, 2.0], [w, h]]) * m.resolution_m
                ),
                [corner, [np.nan, 1.0], [2.0, np.nan], [-1e9, 1e9]],
            ]
        )
        for name, method in itertools.product(m.names, ("bilinear", "nearest")):
            got, want = m.value_at(name, points, method), _numpy_value_at(m, name, points, method)
            np.testing.assert_allclose(
                got, want, rtol=1e-12, atol=1e-12, err_msg=f"{name} {method}"
            )
        assert m.value_at("overlap", points[0]).shape == ()


def test_cost_is_monotone_in_alignability_and_within_unit_interval(small):
    grid, _, amap = small
    for name, higher_better in LAYERS.items():
        values = amap.layer(name)
        cost = amap.to_costmap(name)
        assert cost.min() >= 0.0 and cost.max() <= 1.0
        order = np.argsort(values, axis=None)
        c = cost.reshape(-1)[order]
        assert np.all(np.diff(c) <= 1e-12) if higher_better else np.all(np.diff(c) >= -1e-12)
    planner_cost = costmap_for_grid(amap, grid, "alpha_nobili")
    assert planner_cost.shape == grid.shape
    assert planner_cost.min() >= 0.0 and planner_cost.max() <= 1.0


def test_npz_round_trip_and_ros_map_files(small, tmp_path):
    _, _, amap = small
    path = amap.save(tmp_path / "a.npz")
    with np.load(path) as data:
        assert list(data["layers"]) == list(amap.names)
        assert data["resolution"] == amap.resolution_m
        np.testing.assert_array_equal(data["origin"], amap.origin)
        for name in amap.names:
            np.testing.assert_array_equal(data[name], amap.layer(name))
    back = AlignabilityMap.load(path)
    assert back.names == amap.names and back.fill == amap.fill
    np.testing.assert_array_equal(back.evaluated, amap.evaluated)

    yaml_path = amap.save_layer("alpha_nobili", tmp_path / "alpha.yaml")
    doc = yaml.safe_load(yaml_path.read_text())
    assert doc["mode"] == "raw" and doc["resolution"] == amap.resolution_m


def test_nav2_layer_round_trip_is_exact_and_never_evaluated_is_unknown(small, tmp_path):
    _, _, amap = small
    evaluated = amap.evaluated
    assert evaluated.any() and not evaluated.all()
    for name in amap.names:
        path = amap.save_layer(name, tmp_path / f"{name}.yaml")
        back = load_map_values(path)
        np.testing.assert_array_equal(back.values, amap.layer_values(name))
        np.testing.assert_array_equal(back.values == UNKNOWN, ~evaluated)
        assert back.values.max() <= NAV2_COST_SCALE < 100  # never lethal in nav2
        assert back.resolution_m == amap.resolution_m
        np.testing.assert_array_equal(back.origin, amap.origin)
        cost = costs_from_values(back.values)
        assert np.isnan(cost[~evaluated]).all()
        np.testing.assert_allclose(
            cost[evaluated], amap.to_costmap(name)[evaluated], atol=0.5 / NAV2_COST_SCALE
        )
    # A cost layer is never read as a trinary map.
    between = (amap.layer_values("alpha_nobili") > 0) & (amap.layer_values("alpha_nobili") < 99)
    assert between.any()
    with pytest.raises(InputError, match="cost layer"):
        load_map(tmp_path / "alpha_nobili.yaml")


def test_nav2_parameters_read_every_layer_below_lethal(small, tmp_path):
    _, _, amap = small
    paths = {n: amap.save_layer(n, tmp_path / f"{n}.yaml") for n in amap.names[:2]}
    doc = nav2_parameters(paths)
    plugins = doc["global_costmap"]["global_costmap"]["ros__parameters"]
    for name, path in paths.items():
        server = doc[f"alignability_map_server_{name}"]["ros__parameters"]
        assert server["yaml_filename"] == path.name
        plugin = plugins[f"alignability_{name}"]
        assert plugin["map_topic"] == server["topic_name"]
        assert plugin["trinary_costmap"] is False and plugin["track_unknown_space"] is True
        assert plugin["lethal_cost_threshold"] > NAV2_COST_SCALE


def test_loading_a_bad_file_is_a_clear_error(tmp_path):
    with pytest.raises(InputError, match="not found"):
        AlignabilityMap.load(tmp_path / "missing.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip file")
    with pytest.raises(InputError, match="not an alignability map"):
        AlignabilityMap.load(bad)


def test_narrow_lidar_uses_several_headings_and_worst_is_no_better_than_mean():
    grid = OccupancyGrid.from_world(box_world(), 0.1)
    narrow = LidarSpec(beams=90, fov_rad=math.radians(180), max_range_m=8.0)
    assert AlignabilityConfig().heading_count(narrow) == 8
    assert AlignabilityConfig().heading_count(LidarSpec()) == 1
    calls = []
    mean = build_alignability_map(
        grid, narrow, AlignabilityConfig(resolution_m=1.0), lambda d, t: calls.append((d, t))
    )
    worst = build_alignability_map(
        grid, narrow, AlignabilityConfig(resolution_m=1.0, heading_aggregate="worst")
    )
    free = mean.evaluated
    assert calls[-1][0] == calls[-1][1] == free.sum()
    assert np.all(worst.layer("alpha_nobili")[free] <= mean.layer("alpha_nobili")[free] + 1e-12)
    assert np.all(worst.layer("ndt_pos_std_m")[free] >= mean.layer("ndt_pos_std_m")[free] - 1e-12)


def test_same_inputs_give_the_same_map(small):
    grid, spec, amap = small
    again = build_alignability_map(grid, spec)
    for name in amap.names:
        np.testing.assert_array_equal(again.layer(name), amap.layer(name))


def test_grid_without_free_cells_is_a_clear_error():
    grid = OccupancyGrid(np.full((20, 20), OCCUPIED, np.int8), 0.05)
    with pytest.raises(InputError, match="no free cell"):
        build_alignability_map(grid, LIDAR_12)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [({"resolution_m": 0.0}, "resolution_m"), ({"headings": 0}, "headings"),
     ({"heading_aggregate": "median"}, "heading_aggregate"), ({"caster": "fast"}, "caster")],
)  # fmt: skip
def test_bad_map_config_names_the_field(kwargs, name):
    with pytest.raises(InputError, match=f"alignability.{name}"):
        AlignabilityConfig(**kwargs)


def test_map_config_from_a_mapping_names_the_nested_field():
    config = from_mapping(AlignabilityConfig, {"metrics.min_normals": 12, "ndt": {"d2": 0.1}})
    assert config.metrics.min_normals == 12 and config.ndt.d2 == 0.1
    assert config.ndt.d1 == 1.0 and config.resolution_m == 0.5
    with pytest.raises(InputError, match=r"alignability\.metrics\.min_normals"):
        from_mapping(AlignabilityConfig, {"metrics": {"min_normals": 1}})
    with pytest.raises(InputError, match=r"alignability\.ndt\.resolution"):
        from_mapping(AlignabilityConfig, {"ndt": {"resolution": [1.0]}})  # unknown key
    with pytest.raises(InputError, match=r"alignability\.headings"):
        AlignabilityConfig(headings=2.0)  # a count is an int


def _ranks(x):
    return np.argsort(np.argsort(x))


def test_table_caster_screens_like_the_exact_one_and_caches_its_table(small, tmp_path, monkeypatch):
    # The lookup table quantises beam directions to 1 degree: layers move a little, the
    # ranking of cells (what screening candidates needs) stays.
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    grid, spec, exact = small
    table = build_alignability_map(grid, spec, AlignabilityConfig(caster="table"))
    free = exact.evaluated
    np.testing.assert_array_equal(table.evaluated, free)
    overlap_diff = np.abs(table.layer("overlap")[free] - exact.layer("overlap")[free])
    assert np.percentile(overlap_diff, 95) < 0.05
    for name in ("alpha_nobili", "crb_pos_std_m", "ndt_logdet"):
        rho = np.corrcoef(_ranks(exact.layer(name)[free]), _ranks(table.layer(name)[free]))[0, 1]
        assert rho > 0.9, name
    assert len(list(tmp_path.rglob("*.npy"))) == 1  # the table, cached for the next build
    again = build_alignability_map(grid, spec, AlignabilityConfig(caster="table"))
    np.testing.assert_array_equal(again.layer("alpha_nobili"), table.layer("alpha_nobili"))
