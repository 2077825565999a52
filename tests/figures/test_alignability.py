"""Alignability figure: one panel per layer over the map."""

from helpers import box_world
from PIL import Image

from quality.alignability.layers import AlignabilityConfig, build_alignability_map
from testbed.figures.alignability import plot_layers
from worlds import LidarSpec, OccupancyGrid


def test_plot_layers_writes_one_figure_of_every_layer(tmp_path):
    grid = OccupancyGrid.from_world(box_world(), 0.1)
    spec = LidarSpec(beams=90, max_range_m=6.0, range_noise_std_m=0.02)
    amap = build_alignability_map(grid, spec, AlignabilityConfig(resolution_m=1.0))
    path = plot_layers(amap, grid, tmp_path / "fig" / "layers.png", title="box")
    with Image.open(path) as img:
        assert img.size[0] > 800
