"""Alignability layers on disk: cache hits and misses, the cache folder, the results folder
and the report."""

import dataclasses
import json

import numpy as np
import pytest
import yaml
from helpers import box_world

from quality.alignability.layers import LAYERS, AlignabilityConfig, build_alignability_map
from testbed.experiments.alignability_layers import (
    alignability_layers,
    cache_key,
    default_cache_dir,
    hashed_config,
    hashed_sensor,
    layer_stats,
    load_or_build,
)
from worlds import LidarSpec, OccupancyGrid


@pytest.fixture(scope="module")
def small():
    grid = OccupancyGrid.from_world(box_world(), 0.05)
    spec = LidarSpec(beams=180, max_range_m=8.0, range_noise_std_m=0.02)
    return grid, spec, build_alignability_map(grid, spec)


def test_unchanged_rebuild_hits_the_cache_and_changes_miss(small, tmp_path):
    grid, spec, amap = small
    first = load_or_build(grid, spec, cache_dir=tmp_path)
    second = load_or_build(grid, spec, cache_dir=tmp_path)
    assert not first.cache_hit and second.cache_hit and second.path == first.path
    for name in amap.names:
        np.testing.assert_array_equal(second.map.layer(name), amap.layer(name))
    assert second.seconds < first.seconds
    cropped = LidarSpec(beams=180, max_range_m=6.0, range_noise_std_m=0.02)
    assert cache_key(grid, cropped, AlignabilityConfig()) != cache_key(
        grid, spec, AlignabilityConfig()
    )
    # How the simulator casts is not what the map depends on: the same key.
    grid_lidar = dataclasses.replace(spec, backend="table", table_angle_bins=90)
    assert cache_key(grid, grid_lidar, AlignabilityConfig()) == cache_key(
        grid, spec, AlignabilityConfig()
    )
    moved = OccupancyGrid(grid.cells, grid.resolution_m, [0.1, 0.0, 0.0])
    assert cache_key(moved, spec, AlignabilityConfig()) != cache_key(
        grid, spec, AlignabilityConfig()
    )
    # A corrupt cache file is rebuilt, not trusted.
    first.path.write_bytes(b"garbage")
    assert not load_or_build(grid, spec, cache_dir=tmp_path).cache_hit


def test_the_table_caster_has_keys_of_its_own(small):
    # Exact maps keep the keys they had before the table existed (its bins do not matter
    # to them); table maps get a key per bin count.
    grid, spec, _ = small
    exact = cache_key(grid, spec, AlignabilityConfig())
    assert cache_key(grid, spec, AlignabilityConfig(table_angle_bins=90)) == exact
    table = cache_key(grid, spec, AlignabilityConfig(caster="table"))
    coarse = cache_key(grid, spec, AlignabilityConfig(caster="table", table_angle_bins=90))
    assert len({exact, table, coarse}) == 3


def test_default_cache_dir_follows_xdg(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert default_cache_dir() == tmp_path / "risk-aware-testbed" / "alignability"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert default_cache_dir().parts[-3:] == (".cache", "risk-aware-testbed", "alignability")


def test_report_holds_the_stats_the_cache_and_the_files(small, tmp_path):
    _, spec, amap = small
    stats = layer_stats(amap)
    assert list(stats) == list(LAYERS)
    for name, s in stats.items():
        v = amap.layer(name)[amap.evaluated]
        assert (s.min, s.median, s.max) == (v.min(), np.median(v), v.max())
    first = alignability_layers(box_world(), spec, tmp_path / "out", grid_resolution_m=0.05,
                                cache_dir=tmp_path / "cache")  # fmt: skip
    assert not first.cache_hit and first.layers == stats
    assert first.world == "box_world" and first.shape == amap.shape
    assert first.cells_evaluated == int(amap.evaluated.sum())
    assert first.cache_file.parent == tmp_path / "cache"
    assert set(first.outputs) == {"npz", "figure", "nav2_params", *LAYERS}
    assert all(p.is_file() for p in first.outputs.values())
    doc = yaml.safe_load(first.outputs["alpha_nobili"].read_text())
    assert doc["mode"] == "raw"
    params = yaml.safe_load(first.outputs["nav2_params"].read_text())
    assert set(params) == {"global_costmap", *(f"alignability_map_server_{n}" for n in LAYERS)}
    again = alignability_layers(box_world(), spec, tmp_path / "out", grid_resolution_m=0.05,
                                cache_dir=tmp_path / "cache")  # fmt: skip
    assert again.cache_hit and again.cache_file == first.cache_file


def test_default_config_hashes_as_before():
    # The cache key hashes this JSON: a change of a default or of a type (an int default
    # read as float, a tuple as a list) would silently invalidate every cached map.
    text = json.dumps(hashed_config(AlignabilityConfig()), sort_keys=True)
    assert text == (
        '{"heading_aggregate": "mean", "headings": null, "metrics": {"max_incidence_rad": '
        '1.3962634015954636, "min_normals": 10, "normal_smoothing_cells": 2.0, '
        '"overlap_tolerance_m": 0.2, "range_std_m": null, "std_cap_m": 10.0, '
        '"yaw_std_cap_rad": 3.141592653589793}, "ndt": {"cell_spread_weight": 1.0, "d1": 1.0, '
        '"d2": 0.05, "max_iterations": 30, "mean_std_m": 0.03, "min_eigen_ratio": 0.01, '
        '"min_points": 3, "min_std_m": 0.005, "n_neighbours": 2, "resolutions_m": [2.0, 1.0, '
        '0.5], "step_tolerance": 0.01}, "resolution_m": 0.5}'
    )
    # The simulator's backend is not part of the sensor the maps depend on.
    assert json.dumps(hashed_sensor(LidarSpec()), sort_keys=True) == (
        '{"beams": 360, "dropout_prob": 0.0, "fov_rad": 6.283185307179586, "max_range_m": 30.0, '
        '"min_range_m": 0.05, "range_noise_std_m": 0.02}'
    )
