"""A study's results folder as a web page: every CSV as a table that sorts, every figure.

The studies write CSVs and PNGs of their own shapes; :func:`write_folder_page` shows them
all in one ``index.html`` (the layout of :mod:`testbed.figures.pages`): a CSV of at most
:data:`MAX_TABLE_ROWS` rows as a sortable table (a longer one, such as a time series, as a
link with its row count), each PNG as an image, and the folder's files.
"""

from __future__ import annotations

import csv
import html
from pathlib import Path

from testbed.figures.pages import file_list, table, write_page

# A CSV with more rows is linked, not shown.
MAX_TABLE_ROWS = 300


def write_folder_page(folder: str | Path, title: str) -> Path:
    """``index.html`` of a results folder of CSVs and PNGs (see the module docstring)."""
    out = Path(folder)
    sections = []
    for path in sorted(out.glob("*.csv")):
        with path.open(newline="") as f:
            rows = list(csv.DictReader(f))
        name = html.escape(path.name)
        if len(rows) > MAX_TABLE_ROWS:
            body = f'<p><a href="{name}">{name}</a>: {len(rows)} rows.</p>'
        else:
            body = table(rows)
        sections.append((f"{path.name} (click a header to sort)", body))
    for path in sorted(out.glob("*.png")):
        name = html.escape(path.name)
        sections.append((path.name, f'<img src="{name}" alt="{name}" style="max-width: 100%">'))
    sections.append(("Files", file_list(out)))
    return write_page(out, title, sections, {})
