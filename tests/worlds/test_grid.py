"""Occupancy grids: real ROS maps, round trips, rasterisation, distance fields, errors."""

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from worlds import FREE, OCCUPIED, UNKNOWN, Box, InputError, OccupancyGrid, World
from worlds.catalog import shipped_worlds
from worlds.grid import load_image, load_map, load_map_values, surface_view, write_map
from worlds.world import UNKNOWN_KIND, load_world

# Thresholds the data README recommends for intel_map.png (not map_server grey levels):
# >= 250 free, 216..249 unknown, <= 215 occupied, in p = (255 - v) / 255 terms.
INTEL_THRESHOLDS = {"occupied_thresh": 0.155, "free_thresh": 0.02}

# map file -> loader keyword arguments and the README's free / occupied / unknown fractions.
REAL_MAPS = {
    "patrolling_sim/DIAG_floor1/DIAG_floor1.yaml": ({}, (0.15, 0.01, 0.84)),
    "patrolling_sim/DIAG_labs/DIAG_labs.yaml": ({}, (0.16, 0.01, 0.83)),
    "ipa_coverage_planning/intel_map.png": (INTEL_THRESHOLDS, (0.56, 0.08, 0.36)),
    "ipa_coverage_planning/Freiburg79_scan.png": ({}, (0.30, 0.02, 0.69)),
    "ipa_coverage_planning/Freiburg101_scan.png": ({}, (0.26, 0.01, 0.73)),
}


def _load_real(shared_data: Path, name: str) -> OccupancyGrid:
    path = shared_data / "maps" / name
    kwargs, _ = REAL_MAPS[name]
    return load_map(path) if path.suffix == ".yaml" else load_image(path, 0.05, **kwargs)


@pytest.mark.parametrize("name", sorted(REAL_MAPS))
def test_real_map_loads_with_documented_cell_fractions_and_round_trips(shared_data, name, tmp_path):
    grid = _load_real(shared_data, name)
    fractions = (grid.free.mean(), grid.occupied.mean(), grid.unknown.mean())
    np.testing.assert_allclose(fractions, REAL_MAPS[name][1], atol=0.011)
    saved = grid.save(tmp_path / "copy.yaml")
    back = load_map(saved)
    assert back == grid
    assert back.resolution_m == grid.resolution_m
    np.testing.assert_array_equal(back.origin, grid.origin)


def test_every_map_in_shared_data_is_covered(shared_data):
    images = {
        str(p.relative_to(shared_data / "maps"))
        for p in (shared_data / "maps").rglob("*")
        if p.suffix in (".png", ".pgm")
    }
    covered = {n if n.endswith(".png") else n.replace(".yaml", ".pgm") for n in REAL_MAPS}
    assert images == covered


def test_yaml_origin_and_image_rows_are_honoured(shared_data):
    path = shared_data / "maps/patrolling_sim/DIAG_labs/DIAG_labs.yaml"
    grid = load_map(path)
    with Image.open(path.parent / "DIAG_labs.pgm") as img:
        pixels = np.asarray(img)
    # The image's top row is the grid's last row (y grows upwards in the map frame).
    top_free = (255 - pixels[0].astype(float)) / 255 < 0.10
    np.testing.assert_array_equal(grid.free[-1], top_free)
    assert grid.shape == pixels.shape


@pytest.mark.parametrize("world_name", sorted(shipped_worlds()))
def test_shipped_world_rasterises_and_round_trips(world_name, tmp_path):
    world = load_world(shipped_worlds()[world_name])
    world.save(tmp_path / "w.yaml")
    assert load_world(tmp_path / "w.yaml") == world
    grid = OccupancyGrid.from_world(world, 0.05)
    assert grid.size_m == pytest.approx(world.size_m, abs=0.05)
    assert load_map(grid.save(tmp_path / "map.yaml")) == grid
    # Obstacle centres are occupied, waypoints free.
    centres = world.box_array()[:, :2]
    assert np.all(grid.values_at(centres) == OCCUPIED)
    assert np.all(grid.values_at(world.poses(list(world.waypoints))[:, :2]) == FREE)


def test_thresholds_and_negate_follow_map_server(tmp_path):
    values = np.arange(256, dtype=np.uint8).reshape(16, 16)
    Image.fromarray(values).save(tmp_path / "ramp.png")
    p = (255.0 - values[::-1].astype(float)) / 255.0
    grid = load_image(tmp_path / "ramp.png", 0.1, occupied_thresh=0.65, free_thresh=0.196)
    np.testing.assert_array_equal(grid.occupied, p > 0.65)
    np.testing.assert_array_equal(grid.free, p < 0.196)
    np.testing.assert_array_equal(grid.unknown, (p >= 0.196) & (p <= 0.65))
    negated = load_image(tmp_path / "ramp.png", 0.1, negate=True)
    np.testing.assert_array_equal(negated.occupied, 1.0 - p > 0.65)


def test_world_to_cell_with_shifted_rotated_origin():
    grid = OccupancyGrid(np.zeros((10, 20), np.int8), 0.5, np.array([2.0, -1.0, np.pi / 2]))
    # Cell (ix=3, iy=1) centre in the grid frame is (1.75, 0.75); rotated by 90 degrees.
    centre = grid.cell_to_world([3, 1])
    np.testing.assert_allclose(centre, [2.0 - 0.75, -1.0 + 1.75])
    np.testing.assert_array_equal(grid.world_to_cell(centre), [3, 1])
    assert grid.values_at([[100.0, 100.0]])[0] == UNKNOWN


def test_distance_field_and_inflation_known_answers():
    cells = np.zeros((21, 21), np.int8)
    cells[10, 10] = OCCUPIED
    grid = OccupancyGrid(cells, 0.1)
    assert grid.distance_field[10, 13] == pytest.approx(0.3)
    assert grid.distance_field[13, 14] == pytest.approx(0.5)
    inflated = grid.inflate(0.25)
    # Cells within 0.25 m of the occupied centre: offsets with 0.1 * |d| <= 0.25.
    iy, ix = np.mgrid[-10:11, -10:11]
    np.testing.assert_array_equal(inflated.occupied, 0.1 * np.hypot(ix, iy) <= 0.25 + 1e-12)
    assert grid.occupied.sum() == 1  # the input is untouched
    assert np.isinf(OccupancyGrid(np.zeros((3, 3), np.int8), 0.1).distance_field).all()


def test_grid_becomes_world_with_the_same_cells(shared_data):
    grid = _load_real(shared_data, "ipa_coverage_planning/intel_map.png")
    world = grid.to_world("intel")
    walls = [b for b in world.obstacles if b.kind == "map"]
    assert len(walls) < grid.occupied.sum() / 3  # runs merge into rectangles
    assert {b.kind for b in world.obstacles} == {"map", UNKNOWN_KIND}
    back = OccupancyGrid.from_world(world, grid.resolution_m)
    # Occupied, free and unknown cells all come back: unknown space is blocked, not free.
    assert back == grid


def test_thin_boxes_do_not_vanish_when_rasterised():
    world = World("thin", (0.0, 0.0, 4.0, 4.0), (Box(2.0, 2.0, 0.3, 3.0, 0.01, "wall"),))
    grid = OccupancyGrid.from_world(world, 0.1)
    assert grid.occupied.sum() >= 30


@pytest.mark.parametrize(
    ("doc", "field"),
    [
        ("image: nope.pgm\nresolution: 0.05\n", "image"),
        ("image: m.pgm\nresolution: -0.05\n", "resolution"),
        ("image: m.pgm\nresolution: 0.0\n", "resolution"),
        ("image: m.pgm\nresolution: 0.05\nmode: bogus\n", "mode"),
        ("resolution: 0.05\n", "image"),
        ("image: m.pgm\nresolution: 0.05\norigin: [0, 0]\n", "origin"),
    ],
)
def test_bad_map_yaml_names_file_and_field(tmp_path, doc, field):
    Image.fromarray(np.full((4, 4), 254, np.uint8)).save(tmp_path / "m.pgm")
    path = tmp_path / "map.yaml"
    path.write_text(doc)
    with pytest.raises(InputError) as err:
        load_map(path)
    assert err.value.field.split(".")[0] == field
    assert str(path) in str(err.value)


def test_malformed_yaml_and_unreadable_image(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("image: [unclosed\n")
    with pytest.raises(InputError, match="malformed YAML at line"):
        load_map(bad)
    (tmp_path / "junk.pgm").write_text("not an image")
    (tmp_path / "junk.yaml").write_text("image: junk.pgm\nresolution: 0.05\n")
    with pytest.raises(InputError, match="cannot read image"):
        load_map(tmp_path / "junk.yaml")


def test_constructor_rejects_bad_cells_and_resolution():
    with pytest.raises(InputError, match="resolution"):
        OccupancyGrid(np.zeros((2, 2), np.int8), 0.0)
    with pytest.raises(InputError, match="cells"):
        OccupancyGrid(np.full((2, 2), 7, np.int8), 0.1)
    with pytest.raises(InputError, match="resolution"):
        OccupancyGrid.from_world(World("w", (0.0, 0.0, 1.0, 1.0)), -1.0)


def test_surface_view_keeps_the_surfaces_and_hides_the_interiors():
    cells = np.zeros((20, 20), np.int8)
    cells[5:15, 5:15] = OCCUPIED  # a solid 10 x 10 block in free space
    grid = OccupancyGrid(cells, 0.05)
    seen = surface_view(grid)
    np.testing.assert_array_equal(seen.free, grid.free)
    ring = np.zeros((20, 20), bool)
    ring[5:15, 5:15] = True
    ring[6:14, 6:14] = False
    np.testing.assert_array_equal(seen.occupied, ring)
    np.testing.assert_array_equal(seen.unknown, grid.occupied & ~ring)
    assert surface_view(seen) == seen


def test_write_map_writes_what_load_map_reads_in_every_mode(tmp_path):
    pixels = np.array([[0, 100, 254], [205, 255, 30]], np.uint8)  # row 0 at the bottom
    origin = (1.5, -2.0, 0.25)
    path = write_map(tmp_path / "t.yaml", pixels, 0.1, origin)
    assert path == tmp_path / "t.yaml"
    doc = path.read_text().splitlines()
    assert doc[:2] == ["image: t.pgm", "mode: trinary"]
    with Image.open(tmp_path / "t.pgm") as img:
        np.testing.assert_array_equal(np.asarray(img), pixels[::-1])
    grid = load_map(path)
    np.testing.assert_allclose(grid.origin, origin)
    # p = (255 - v) / 255 against map_saver's thresholds 0.65 / 0.196.
    np.testing.assert_array_equal(
        grid.cells, [[OCCUPIED, UNKNOWN, FREE], [UNKNOWN, FREE, OCCUPIED]]
    )
    scaled = write_map(
        tmp_path / "s.yaml", pixels, 0.1, origin, mode="scale", occupied_thresh=1.0, free_thresh=0.0
    )
    assert "mode: scale" in scaled.read_text()
    # nav2's scale rule: rint(100 (p - free) / (occupied - free)) between the thresholds.
    np.testing.assert_array_equal(load_map_values(scaled).values, [[100, 61, 0], [20, 0, 88]])
    # ... which an occupancy grid cannot hold: refused, never read as trinary.
    with pytest.raises(InputError, match="scale map has 3 cells between free and occupied"):
        load_map(scaled)
    raw = write_map(tmp_path / "r.yaml", pixels, 0.1, origin, mode="raw")
    # nav2's raw rule: the grey level is the value, unknown above 100.
    np.testing.assert_array_equal(
        load_map_values(raw).values, [[0, 100, UNKNOWN], [UNKNOWN, UNKNOWN, 30]]
    )
    trinary_levels = write_map(tmp_path / "t2.yaml", np.array([[0, 100, 255]]), 0.1, origin, "raw")
    assert load_map(trinary_levels).cells.tolist() == [[FREE, OCCUPIED, UNKNOWN]]
    with pytest.raises(InputError, match="not supported"):
        write_map(tmp_path / "b.yaml", pixels, 0.1, origin, mode="bogus")


def test_scale_mode_reads_transparent_pixels_as_unknown(tmp_path):
    rgba = np.zeros((1, 3, 4), np.uint8)
    rgba[..., :3] = [[[254, 254, 254], [0, 0, 0], [254, 254, 254]]]
    rgba[..., 3] = [[255, 255, 0]]
    Image.fromarray(rgba, "RGBA").save(tmp_path / "a.png")
    doc = "image: a.png\nresolution: 0.1\nmode: {}\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
    (tmp_path / "s.yaml").write_text(doc.format("scale"))
    (tmp_path / "t.yaml").write_text(doc.format("trinary"))
    assert load_map(tmp_path / "s.yaml").cells.tolist() == [[FREE, OCCUPIED, UNKNOWN]]
    # trinary ignores alpha, as nav2 does: the transparent white pixel is free.
    assert load_map(tmp_path / "t.yaml").cells.tolist() == [[FREE, OCCUPIED, FREE]]
