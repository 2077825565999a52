"""Study figure: error and metric along a run, with and without the p-value table."""

import numpy as np
from PIL import Image

from testbed.figures.study import plot_series


def test_plot_series_writes_a_png_and_widens_for_the_table(tmp_path):
    s = np.linspace(0.0, 50.0, 200)
    error = 0.3 + 0.4 * np.sin(s / 5.0) ** 2
    alpha = 0.2 + 0.1 * np.cos(s / 5.0)
    plain = plot_series(s, error, alpha, "alpha_nobili", tmp_path / "a.png", metric_event=0.15)
    table = plot_series(
        s, error, alpha, "alpha_nobili", tmp_path / "b.png", p_values={"alpha": (1e-4, 0.3)}
    )
    with Image.open(plain) as a, Image.open(table) as b:
        assert b.size[0] > a.size[0] > 0
