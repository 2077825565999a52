"""Map-quality figures: display values, the assessment folder, the transfer table."""

from __future__ import annotations

import csv
import json

import numpy as np
from helpers import box_world
from PIL import Image

from quality.maps.defects import DEFECTS
from quality.maps.regions import flag_regions
from quality.maps.vae import MapAssessment
from testbed.figures.map_quality import (
    FLAG_RGB,
    SHOW_FREE,
    SHOW_OCCUPIED,
    SHOW_UNKNOWN,
    map_image,
    plot_transfer,
    save_assessment,
)
from worlds.grid import FREE, OCCUPIED, UNKNOWN, OccupancyGrid


def test_map_image_shows_free_unknown_and_occupied():
    grid = OccupancyGrid(np.array([[FREE, UNKNOWN, OCCUPIED]], np.int8), 0.05)
    np.testing.assert_array_equal(map_image(grid), [[SHOW_FREE, SHOW_UNKNOWN, SHOW_OCCUPIED]])


def test_save_assessment_writes_the_loss_the_flags_and_the_figure(tmp_path):
    grid = OccupancyGrid.from_world(box_world(), 0.1)
    loss = np.linspace(0.0, 1.0, grid.cells.size, dtype=np.float32).reshape(grid.shape)
    flags = loss > 0.9
    regions, _ = flag_regions(loss, flags, 0.9)
    result = MapAssessment(loss, flags, 0.9, 12, tuple(regions))
    files = save_assessment(grid, result, tmp_path / "out", title="box")
    assert [f.name for f in files] == [
        "map_quality.png",
        "loss.npy",
        "flags.npy",
        "flags.png",
        "regions.csv",
        "regions.json",
    ]
    with files[4].open() as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["rank"]) for r in rows] == [r.rank for r in regions] and rows
    assert int(rows[0]["area_cells"]) == regions[0].area_cells
    assert json.loads(files[5].read_text())[0]["box"] == list(regions[0].box)
    np.testing.assert_array_equal(np.load(files[1]), loss)
    np.testing.assert_array_equal(np.load(files[2]), result.flags)
    with Image.open(files[3]) as img:
        pixels = np.asarray(img)[::-1]  # top row first in the image
    assert pixels.shape == (*grid.shape, 3)
    np.testing.assert_array_equal(pixels[result.flags], np.tile(FLAG_RGB, (result.flags.sum(), 1)))


def test_plot_transfer_writes_a_png(tmp_path):
    summary = [
        {"train": t, "defect": d, "method": m, "auroc_real": 0.7}
        for t in ("a", "b")
        for d in DEFECTS
        for m in ("vae_loss", "local_occupied")
    ]
    path = plot_transfer(summary, ["a", "b"], tmp_path / "transfer.png")
    assert path.stat().st_size > 0
