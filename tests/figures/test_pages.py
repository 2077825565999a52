"""Results as web pages: a sweep report's page from its CSVs, opened in a real browser."""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

from browser import check_page

from testbed.figures.pages import PLOTLY_FILE, write_sweep_page

REPO = Path(__file__).resolve().parents[2]


def test_the_shipped_sweep_report_page_renders_every_figure_with_its_fields_on_hover(tmp_path):
    folder = tmp_path / "risk-weight"
    folder.mkdir()
    for name in ("groups.csv", "pareto.csv"):
        shutil.copy(REPO / "sweeps" / "risk-weight" / name, folder / name)
    page = write_sweep_page(folder, "risk-weight")
    assert (folder / PLOTLY_FILE).stat().st_size > 1_000_000  # plotly's own bundle, offline
    text = page.read_text()
    with (folder / "groups.csv").open() as f:
        assert text.count("<tr>") == len(list(csv.DictReader(f))) + 1  # header + every group
    check = check_page(page, "pareto", tmp_path / "sweep.png")
    assert check.errors == []
    assert check.empty_figures == []
    for field in ("world", "lidar.max_range_m", "planner.weight", "APE rmse"):
        assert field in check.hover_text
    assert (tmp_path / "sweep.png").stat().st_size > 20_000
