"""Results you open in a browser: a self-contained ``index.html`` beside a results folder's files.

Each page is one HTML file with interactive plotly figures and tables that sort when a
header is clicked. It opens from ``file://`` with no network: plotly's own bundle
(``plotly.min.js`` from the ``plotly`` package) is copied beside it, and the figures are
plain plotly JSON built here, so no figure library runs in Python.

- :func:`write_compare_page`: a comparison's folder. The paths over the cost map, with
  unknown space grey and each path's pair and planner on hover; APE rmse per run, with the
  run's fields on hover; each run's error over time; ``summary.csv`` as a table, linking
  each run's folder.
- :func:`write_run_page`: one run's folder (``testbed drive``, replay). The true and estimated
  trajectories over the robot's map, with time and error on hover; the error over time; the
  summary.
- :func:`write_sweep_page`: a sweep report's folder. The error-length front per world and
  lidar range, with each point's swept fields on hover, and ``groups.csv`` as a table.

Pages read the files the folder already holds (``summary.csv``, ``runs/*/steps.csv``,
``groups.csv``, ``pareto.csv``), so a page can be remade from a folder alone.
"""

from __future__ import annotations

import csv
import html
import json
import math
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from testbed.figures.compare import PairPaths
from worlds.grid import OccupancyGrid

PLOTLY_FILE = "plotly.min.js"
# Plotly's colours of the planners, as in the PNG figures.
PLANNER_COLOURS = {"shortest": "#d62728", "risk_aware": "#1f77b4", "risk_dynamics": "#2ca02c"}
# The cost map is drawn at most this many cells wide (block means of the free cells).
MAX_MAP_CELLS = 240
# An error series is drawn with at most this many points.
MAX_SERIES_POINTS = 400

_SORT_JS = """
document.querySelectorAll("table.sortable th").forEach((th, col) => {
  th.addEventListener("click", () => {
    const table = th.closest("table"), body = table.tBodies[0];
    const up = th.dataset.order !== "asc";
    table.querySelectorAll("th").forEach(h => delete h.dataset.order);
    th.dataset.order = up ? "asc" : "desc";
    const key = r => {
      const t = r.cells[col].dataset.value ?? r.cells[col].textContent;
      const n = parseFloat(t);
      return isNaN(n) ? t : n;
    };
    [...body.rows].sort((a, b) => {
      const x = key(a), y = key(b);
      return (x > y ? 1 : x < y ? -1 : 0) * (up ? 1 : -1);
    }).forEach(r => body.appendChild(r));
  });
});
"""

# A page whose bundle was not copied beside it (a folder from git: the bundle is not
# committed) says so instead of showing empty figures.
_MISSING_JS = f"""if (typeof Plotly === "undefined") {{
  document.body.insertAdjacentHTML("afterbegin", "<p><b>{PLOTLY_FILE} is missing beside this page: "
    + "write the page again (testbed report, or scripts/sweep_page.py FOLDER) to copy it.</b></p>");
}}
"""

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1100px; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.2em; margin-top: 2em; }
table { border-collapse: collapse; font-size: 0.85em; }
th, td { border-bottom: 1px solid #ddd; padding: 3px 8px; text-align: right; }
th { cursor: pointer; background: #f4f4f4; position: sticky; top: 0; }
th[data-order="asc"]::after { content: " \\25B2"; }
th[data-order="desc"]::after { content: " \\25BC"; }
td.text, th.text { text-align: left; }
.figure { width: 100%; min-height: 420px; }
"""


def _json(value: Any) -> str:
    """Strict JSON for a page's script: NaN and infinities as null."""

    def clean(v: Any) -> Any:
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [clean(x) for x in v]
        return v

    return json.dumps(clean(value), allow_nan=False).replace("</", "<\\/")


def table(rows: Sequence[Mapping[str, Any]], links: Mapping[str, str] | None = None) -> str:
    """A sortable HTML table of ``rows``; ``links`` maps a column to the row key of its href."""
    if not rows:
        return "<p>No rows.</p>"
    columns = list(rows[0])
    head = "".join(f'<th class="{_kind(rows, c)}">{html.escape(c)}</th>' for c in columns)
    body = []
    for row in rows:
        cells = []
        for c in columns:
            text = _format(row[c])
            if links and c in links and row.get(links[c]):
                text = f'<a href="{html.escape(str(row[links[c]]))}">{text}</a>'
            cells.append(
                f'<td class="{_kind(rows, c)}" data-value="{html.escape(str(row[c]))}">{text}</td>'
            )
        body.append("<tr>" + "".join(cells) + "</tr>")
    return (
        f'<table class="sortable"><thead><tr>{head}</tr></thead>'
        f"<tbody>{''.join(body)}</tbody></table>"
    )


def _kind(rows: Sequence[Mapping[str, Any]], column: str) -> str:
    return "num" if all(_number(r[column]) is not None for r in rows) else "text"


def _number(value: Any) -> float | None:
    try:
        return float(value)
    except (TypeError, ValueError):
        return None


def _format(value: Any) -> str:
    number = _number(value)
    if number is None or isinstance(value, bool) or str(value) in {"True", "False"}:
        return html.escape(str(value))
    return html.escape(f"{number:.4g}")


def write_page(
    out: Path, title: str, sections: Sequence[tuple[str, str]], figures: Mapping[str, Any]
) -> Path:
    """Write ``out/index.html`` with ``sections`` (heading, HTML) and plotly ``figures``
    (``{div id: {"data": [...], "layout": {...}}}``); with figures, plotly's bundle beside it."""
    plotting = ""
    if figures:
        import plotly

        bundle = Path(plotly.__file__).parent / "package_data" / PLOTLY_FILE
        shutil.copyfile(bundle, out / PLOTLY_FILE)
        plots = "".join(
            f"Plotly.newPlot({_json(div)}, {_json(fig['data'])}, {_json(fig['layout'])}, "
            '{"responsive": true});\n'
            for div, fig in figures.items()
        )
        plotting = f"{_MISSING_JS}if (typeof Plotly !== 'undefined') {{\n{plots}}}\n"
    body = "".join(f"<h2>{html.escape(h)}</h2>\n{content}\n" for h, content in sections)
    head = f'<script src="{PLOTLY_FILE}"></script>' if figures else ""
    page = (
        f'<!doctype html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{html.escape(title)}</title><style>{_STYLE}</style>{head}</head>\n"
        f"<body><h1>{html.escape(title)}</h1>\n{body}"
        f"<script>{plotting}{_SORT_JS}</script></body></html>\n"
    )
    path = out / "index.html"
    path.write_text(page)
    return path


def _div(name: str) -> str:
    return f'<div id="{name}" class="figure"></div>'


def _steps_columns(path: Path, *names: str) -> NDArray[np.float64]:
    """``(T, len(names))`` the named columns of a run's ``steps.csv``, found by its header."""
    with path.open() as f:
        header = f.readline().strip().split(",")
    columns = tuple(header.index(name) for name in names)
    return np.loadtxt(path, delimiter=",", skiprows=1, usecols=columns, ndmin=2)


def _read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def _map_step(grid: OccupancyGrid) -> int:
    """Cells of ``grid`` per drawn cell, so a map is at most :data:`MAX_MAP_CELLS` wide."""
    return max(1, math.ceil(max(grid.shape) / MAX_MAP_CELLS))


def _heatmap(grid: OccupancyGrid, step: int, z: NDArray[np.float64], **style: Any) -> dict:
    """A plotly heatmap of ``z``, one value per ``step`` x ``step`` block of ``grid``'s
    cells, placed on the grid's cells in world metres."""
    res = grid.resolution_m * step
    ox, oy = grid.origin[:2]
    return {"type": "heatmap", "z": z.tolist(), "x0": ox + res / 2, "dx": res,
            "y0": oy + res / 2, "dy": res, **style}  # fmt: skip


def _map_figure(grid: OccupancyGrid, cost: NDArray[np.float64], pairs: Sequence[PairPaths]) -> dict:
    """The cost over the free cells (block means; unknown and walls left out, over grey),
    and every pair's paths on top."""
    step = _map_step(grid)
    h, w = (s // step * step for s in grid.shape)
    free = grid.free[:h, :w].reshape(h // step, step, w // step, step)
    values = np.where(grid.free, cost, 0.0)[:h, :w].reshape(free.shape)
    counts = free.sum(axis=(1, 3))
    shown = np.where(counts > 0, values.sum(axis=(1, 3)) / np.maximum(counts, 1), np.nan)
    data: list[dict] = [
        _heatmap(
            grid,
            step,
            np.round(shown, 3),
            colorscale="Reds",
            zmin=0.0,
            zmax=1.0,
            colorbar={"title": {"text": "cost"}},
            hovertemplate="x %{x:.1f} m, y %{y:.1f} m<br>cost %{z:.2f}<extra></extra>",
        )
    ]
    for name, points, symbol in (
        ("starts", [s for s, _, _ in pairs], "circle"),
        ("goals", [g for _, g, _ in pairs], "star"),
    ):
        data.append(
            {
                "type": "scatter",
                "mode": "markers+text",
                "x": [float(p[0]) for p in points],
                "y": [float(p[1]) for p in points],
                "text": [str(i) for i in range(len(points))] if name == "starts" else None,
                "textposition": "top right",
                "marker": {
                    "symbol": symbol,
                    "size": 9,
                    "color": "green" if name == "starts" else "black",
                },
                "hovertemplate": f"{name[:-1]} of pair %{{pointNumber}}<extra></extra>",
            }
        )
    for i, (_, _, paths) in enumerate(pairs):
        for kind, xy in paths.items():
            data.append(
                {
                    "type": "scatter",
                    "mode": "lines",
                    "x": np.round(xy[:, 0], 3).tolist(),
                    "y": np.round(xy[:, 1], 3).tolist(),
                    "name": f"pair {i} {kind}",
                    "line": {"color": PLANNER_COLOURS.get(kind, "black"), "width": 2},
                    "hovertemplate": f"pair {i}: {kind}<extra></extra>",
                }
            )
    layout = {
        "title": {"text": "paths over the cost map (grey: walls and unknown space)"},
        "plot_bgcolor": "#9e9e9e",
        "xaxis": {"title": {"text": "x (m)"}, "showgrid": False},
        "yaxis": {"title": {"text": "y (m)"}, "scaleanchor": "x", "showgrid": False},
        "showlegend": False,
        "height": 640,
    }
    return {"data": data, "layout": layout}


def write_compare_page(
    folder: str | Path, grid: OccupancyGrid, cost: NDArray[np.float64], pairs: Sequence[PairPaths]
) -> Path:
    """``index.html`` of a comparison's results folder (see the module docstring)."""
    out = Path(folder)
    rows = _read_csv(out / "summary.csv")
    for row in rows:
        row["run"] = f"runs/{row['pair'].replace('->', '-to-')}-{row['planner']}-seed{row['seed']}"
    by_planner: dict[str, list[dict[str, str]]] = {}
    for row in rows:
        by_planner.setdefault(row["planner"], []).append(row)
    pair_names = list(dict.fromkeys(r["pair"] for r in rows))
    offsets = {kind: 0.3 * (k - (len(by_planner) - 1) / 2) for k, kind in enumerate(by_planner)}
    ape = {
        "data": [
            {
                "type": "scatter",
                "mode": "markers",
                "name": kind,
                "x": [
                    pair_names.index(r["pair"]) + offsets[kind] + 0.04 * (int(r["seed"]) % 5 - 2)
                    for r in group
                ],
                "y": [_number(r["ape_rmse_m"]) for r in group],
                "marker": {"color": PLANNER_COLOURS.get(kind, "black"), "size": 8},
                "text": [
                    f"{r['pair']}, {kind}, seed {r['seed']}"
                    f"<br>APE rmse {_format(r['ape_rmse_m'])} m, max {_format(r['ape_max_m'])} m"
                    f"<br>length {_format(r['path_length_m'])} m, {r['outcome']}"
                    for r in group
                ],
                "hoverinfo": "text",
            }
            for kind, group in by_planner.items()
        ],
        "layout": {
            "title": {"text": "APE rmse per run"},
            "hovermode": "closest",
            "xaxis": {
                "tickvals": list(range(len(pair_names))),
                "ticktext": pair_names,
                "tickangle": -30,
            },
            "yaxis": {"title": {"text": "APE rmse (m)"}, "rangemode": "tozero"},
            "height": 460,
        },
    }
    series = []
    for row in rows:
        steps = out / row["run"] / "steps.csv"
        if not steps.is_file():
            continue
        t, error = _steps_columns(steps, "t_s", "error_m").T
        every = max(1, math.ceil(len(t) / MAX_SERIES_POINTS))
        series.append(
            {
                "type": "scatter",
                "mode": "lines",
                "x": np.round(t[::every], 2).tolist(),
                "y": np.round(error[::every], 4).tolist(),
                "name": f"{row['pair']} {row['planner']} seed {row['seed']}",
                "line": {"color": PLANNER_COLOURS.get(row["planner"], "black"), "width": 1},
                "opacity": 0.6,
            }
        )
    errors = {
        "data": series,
        "layout": {
            "title": {"text": "localisation error over time, every run"},
            "xaxis": {"title": {"text": "t (s)"}},
            "yaxis": {"title": {"text": "error (m)"}},
            "showlegend": False,
            "height": 460,
        },
    }
    return write_page(
        out,
        f"Comparison: {out.name}",
        [
            ("Paths", _div("paths")),
            ("APE per run", _div("ape")),
            ("Error over time", _div("errors")),
            ("Runs (summary.csv; click a header to sort)", table(rows, {"run": "run"})),
            ("Files", file_list(out)),
        ],
        {"paths": _map_figure(grid, cost, pairs), "ape": ape, "errors": errors},
    )


def write_sweep_page(folder: str | Path, sweep: str) -> Path:
    """``index.html`` of a sweep report's folder, from its ``pareto.csv`` and ``groups.csv``."""
    out = Path(folder)
    front = _read_csv(out / "pareto.csv")
    groups = _read_csv(out / "groups.csv")
    curves: dict[tuple[str, str], list[dict[str, str]]] = {}
    for p in front:
        curves.setdefault((p["world"], p["lidar_range_m"]), []).append(p)
    data = [
        {
            "type": "scatter",
            "mode": "lines+markers",
            "name": f"{world}, lidar {_format(lidar)} m",
            "x": [100 * float(p["length_overhead"]) for p in points],
            "y": [float(p["ape_rmse_m"]) for p in points],
            "marker": {
                "size": [11 if p["on_front"] == "True" else 6 for p in points],
                "symbol": ["circle" if p["on_front"] == "True" else "circle-open" for p in points],
            },
            "text": [
                f"world {world}<br>lidar.max_range_m {_format(lidar)}<br>"
                f"planner.weight {_format(p['weight'])}<br>APE rmse {_format(p['ape_rmse_m'])} m"
                f"<br>length overhead {100 * float(p['length_overhead']):+.1f} %"
                f"<br>{'on the front' if p['on_front'] == 'True' else 'dominated'}"
                for p in points
            ],
            "hoverinfo": "text",
        }
        for (world, lidar), points in curves.items()
    ]
    pareto = {
        "data": data,
        "layout": {
            "title": {"text": "mean APE rmse of the risk-aware runs against path-length overhead"},
            "xaxis": {"title": {"text": "length overhead over the shortest paths (%)"}},
            "yaxis": {"title": {"text": "APE rmse (m)"}},
            "height": 520,
        },
    }
    return write_page(
        out,
        f"Sweep: {sweep}",
        [
            ("Error against length, per risk weight (filled: on the front)", _div("pareto")),
            ("Groups (groups.csv; click a header to sort)", table(groups)),
            ("Files", file_list(out)),
        ],
        {"pareto": pareto},
    )


def file_list(out: Path) -> str:
    names = sorted(p.name for p in out.iterdir() if p.name not in {"index.html", PLOTLY_FILE})
    items = "".join(f'<li><a href="{html.escape(n)}">{html.escape(n)}</a></li>' for n in names)
    return f"<ul>{items}</ul>"


def _grid_figure_trace(grid: OccupancyGrid) -> dict:
    """The grid as a grey heatmap (white free, black occupied, grey unknown), block-sampled."""
    step = _map_step(grid)
    shade = np.select([grid.free, grid.occupied], [1.0, 0.0], 0.6)[::step, ::step]
    return _heatmap(
        grid, step, shade, colorscale="Greys", reversescale=True, zmin=0.0, zmax=1.0,
        showscale=False, hoverinfo="skip",
    )  # fmt: skip


def write_run_page(folder: str | Path, grid: OccupancyGrid) -> Path:
    """``index.html`` of one run's results folder: the true and estimated trajectories over
    the robot's map, with the time and error on hover; the error over time; the summary."""
    out = Path(folder)
    steps = _steps_columns(out / "steps.csv", "t_s", "x", "y", "x_est", "y_est", "error_m")
    steps = steps[:: max(1, math.ceil(len(steps) / (2 * MAX_SERIES_POINTS)))]
    t, x, y, x_est, y_est, error = np.round(steps, 4).T.tolist()
    summary = json.loads((out / "summary.json").read_text())
    hover = [f"t {a:.1f} s<br>error {e:.3f} m" for a, e in zip(t, error, strict=True)]
    track = {
        "data": [
            _grid_figure_trace(grid),
            {
                "type": "scatter",
                "mode": "lines",
                "name": "truth",
                "x": x,
                "y": y,
                "line": {"color": "black"},
                "text": hover,
                "hoverinfo": "text",
            },
            {
                "type": "scatter",
                "mode": "lines",
                "name": "estimate",
                "x": x_est,
                "y": y_est,
                "line": {"color": PLANNER_COLOURS["risk_aware"]},
                "text": hover,
                "hoverinfo": "text",
            },
        ],
        "layout": {
            "title": {"text": "true and estimated trajectories over the robot's map"},
            "hovermode": "closest",
            "xaxis": {"title": {"text": "x (m)"}, "showgrid": False},
            "yaxis": {"title": {"text": "y (m)"}, "scaleanchor": "x", "showgrid": False},
            "height": 600,
        },
    }
    errors = {
        "data": [
            {
                "type": "scatter",
                "mode": "lines",
                "x": t,
                "y": error,
                "name": "error",
                "text": hover,
                "hoverinfo": "text",
            }
        ],
        "layout": {
            "title": {"text": "localisation error over time"},
            "xaxis": {"title": {"text": "t (s)"}},
            "yaxis": {"title": {"text": "error (m)"}, "rangemode": "tozero"},
            "height": 380,
        },
    }
    rows = [{"metric": k, "value": "null" if v is None else v} for k, v in summary.items()]
    return write_page(
        out,
        f"Run: {out.name} ({summary.get('outcome', '')})",
        [
            ("Trajectory", _div("track")),
            ("Error over time", _div("errors")),
            ("Summary (summary.json)", table(rows)),
            ("Files", file_list(out)),
        ],
        {"track": track, "errors": errors},
    )
