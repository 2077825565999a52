"""A study's folder as a page: its CSVs as tables (long ones linked), its figures, in Chromium."""

from __future__ import annotations

import csv

from browser import check_page
from PIL import Image

from testbed.figures.folder_page import MAX_TABLE_ROWS, write_folder_page
from testbed.figures.pages import PLOTLY_FILE


def _csv(path, n):
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["seed", "metric", "p_value"])
        writer.writerows([i, f"m{i % 3}", 0.5 / (i + 1)] for i in range(n))


def test_a_folders_csvs_and_figures_are_on_its_page(tmp_path):
    _csv(tmp_path / "granger.csv", 12)
    _csv(tmp_path / "timeseries.csv", MAX_TABLE_ROWS + 1)
    Image.new("RGB", (64, 48), "red").save(tmp_path / "series.png")
    page = write_folder_page(tmp_path, "a study")
    text = page.read_text()
    assert text.count("<tr>") == 12 + 1  # the short CSV as a table, header included
    assert f"timeseries.csv</a>: {MAX_TABLE_ROWS + 1} rows" in text  # the long one linked
    assert '<img src="series.png"' in text
    assert not (tmp_path / PLOTLY_FILE).exists()  # no plotly figure, no bundle
    check = check_page(page, None, tmp_path / "page.png")
    assert check.errors == []
    assert check.tables == 1 and check.images == 1
