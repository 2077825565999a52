"""Map-quality figures: the three-panel assessment, the benchmark's crops and bars, transfer.

The assessment (input map, reconstruction loss, flagged cells in blue) is the figure of
the source study; :func:`save_assessment` writes it with the loss, the flags and the
ranked regions beside it, and marks the top regions on it.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from PIL import Image

from quality.maps.defects import DEFECTS
from testbed.figures.common import save_figure
from worlds.grid import OccupancyGrid

if TYPE_CHECKING:
    from quality.maps.regions import Region
    from quality.maps.vae import MapAssessment
    from testbed.studies.records import BenchCase, ScoreRow

# Display values of the map panels (gray colormap): free white, unknown grey, occupied black.
SHOW_FREE, SHOW_UNKNOWN, SHOW_OCCUPIED = 1.0, 0.7, 0.0
FLAG_RGB = (30, 90, 255)
TRUTH_RGB = (230, 30, 30)
# Crop margin (cells) around a defect region in the bench figures.
CROP_MARGIN_CELLS = 24
# Regions outlined and numbered on the assessment figure.
TOP_REGIONS = 10
REGION_FIELDS = ("rank", "mass", "peak", "area_cells", "row0", "col0", "row1", "col1")


def map_image(grid: OccupancyGrid) -> np.ndarray:
    """``(H, W)`` display values of a grid (free white, unknown grey, occupied black)."""
    show = np.full(grid.shape, SHOW_FREE)
    show[grid.unknown] = SHOW_UNKNOWN
    show[grid.occupied] = SHOW_OCCUPIED
    return show


def _overlay(grid: OccupancyGrid, mask: np.ndarray, rgb: tuple[int, int, int]) -> np.ndarray:
    """``(H, W, 3)`` uint8 map image with ``mask`` cells painted ``rgb``, row 0 at the bottom."""
    gray = (map_image(grid) * 255).astype(np.uint8)
    image = np.repeat(gray[..., None], 3, axis=2)
    image[mask] = rgb
    return image


def write_regions(regions: Sequence[Region], out: Path) -> list[Path]:
    """Write ``regions.csv`` and ``regions.json``: one region per row, best first.

    Fields :data:`REGION_FIELDS`: rank, mass, peak score, area (cells) and the half-open
    bounding box in grid cells (row 0 at the bottom).
    """
    rows = [
        dict(zip(REGION_FIELDS, (r.rank, r.mass, r.peak, r.area_cells, *r.box), strict=True))
        for r in regions
    ]
    csv_path, json_path = out / "regions.csv", out / "regions.json"
    with csv_path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(REGION_FIELDS))
        writer.writeheader()
        writer.writerows(rows)
    json_path.write_text(json.dumps([dataclasses.asdict(r) for r in regions], indent=1) + "\n")
    return [csv_path, json_path]


def mark_regions(ax, regions: Sequence[Region], top: int = TOP_REGIONS) -> None:
    """Outline and number the ``top`` regions on an image axis (origin lower)."""
    for r in regions[:top]:
        r0, c0, r1, c1 = r.box
        ax.add_patch(
            Rectangle((c0 - 0.5, r0 - 0.5), c1 - c0, r1 - r0, fill=False, ec="orange", lw=1.2)
        )
        ax.text(c1, r1, str(r.rank), color="orange", fontsize=7, ha="left", va="bottom")


def save_assessment(
    grid: OccupancyGrid,
    result: MapAssessment,
    out: Path,
    title: str = "",
    score_label: str = "reconstruction loss L",
) -> list[Path]:
    """Write ``map_quality.png`` (three panels), ``loss.npy``, ``flags.npy``, ``flags.png``
    and the ranked regions (``regions.csv``, ``regions.json``).

    ``loss.npy`` and ``flags.npy`` are map-shaped with row 0 at the bottom (the grid's
    convention); ``flags.png`` is one pixel per cell, top row first as in map images. The
    figure outlines and numbers the top :data:`TOP_REGIONS` regions. ``score_label`` names
    the score of the middle panel (the VAE loss, or the detector's defect logit, which
    ``loss.npy`` then holds).
    """
    out.mkdir(parents=True, exist_ok=True)
    loss_path, flags_path = out / "loss.npy", out / "flags.npy"
    np.save(loss_path, result.loss)
    np.save(flags_path, result.flags)
    overlay = _overlay(grid, result.flags, FLAG_RGB)
    png_path = out / "flags.png"
    Image.fromarray(overlay[::-1]).save(png_path)
    h, w = grid.shape
    fig = Figure(figsize=(15, 5.5 * h / w + 1.0), layout="constrained")
    axes = fig.subplots(1, 3)
    axes[0].imshow(map_image(grid), cmap="gray", vmin=0, vmax=1, origin="lower")
    axes[0].set_title("input map")
    known_loss = result.loss[~grid.unknown]
    low, vmax = np.percentile(known_loss, [0.5, 99.5]) if known_loss.size else (0.0, 1.0)
    vmin = min(0.0, float(low))
    im = axes[1].imshow(
        result.loss, cmap="magma", vmin=vmin, vmax=max(float(vmax), vmin + 1e-6), origin="lower"
    )
    axes[1].set_title(score_label)
    fig.colorbar(im, ax=axes[1], shrink=0.8)
    axes[2].imshow(overlay, origin="lower")
    mark_regions(axes[2], result.regions)
    axes[2].set_title(
        f"flagged cells (score > {result.threshold:.3f}) in blue, "
        f"top {min(TOP_REGIONS, len(result.regions))} of {len(result.regions)} regions"
    )
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    if title:
        fig.suptitle(title)
    fig_path = save_figure(fig, out / "map_quality.png")
    return [fig_path, loss_path, flags_path, png_path, *write_regions(result.regions, out)]


def plot_bench_map(cases: Sequence[BenchCase], path: Path) -> Path:
    """One row per defect of one map: damaged map with truth (red), then score and flags
    (blue) of the VAE loss and, if it was scored, the mapping-defect detector.

    Each row is cropped to the first damaged region and a margin.
    """
    shown = [m for m in ("vae_loss", "detector") if m in cases[0].scores]
    fig = Figure(figsize=(10 / 3 * (1 + 2 * len(shown)), 3.3 * len(cases)))
    axes = fig.subplots(len(cases), 1 + 2 * len(shown), squeeze=False)
    for row, case in zip(axes, cases, strict=True):
        d = case.damaged
        r0, c0, r1, c1 = d.regions[0]
        crop = (
            slice(max(r0 - CROP_MARGIN_CELLS, 0), r1 + CROP_MARGIN_CELLS),
            slice(max(c0 - CROP_MARGIN_CELLS, 0), c1 + CROP_MARGIN_CELLS),
        )
        row[0].imshow(_overlay(d.grid, d.mask, TRUTH_RGB)[crop], origin="lower")
        row[0].set_title(f"{d.defect} (truth in red)", fontsize=9)
        for k, method in enumerate(shown):
            scores = next(r for r in case.rows if r.method == method)
            score = case.scores[method][crop]
            vmin = min(0.0, float(score.min())) if score.size else 0.0
            row[1 + 2 * k].imshow(score, cmap="magma", vmin=vmin, origin="lower")
            row[1 + 2 * k].set_title(
                f"{method}, AUROC {scores.auroc:.3f} AP {scores.average_precision:.3f}",
                fontsize=9,
            )
            row[2 + 2 * k].imshow(
                _overlay(d.grid, case.flags[method], FLAG_RGB)[crop], origin="lower"
            )
            row[2 + 2 * k].set_title(f"flagged (blue), IoU {scores.iou:.3f}", fontsize=9)
        for ax in row:
            ax.set_xticks([])
            ax.set_yticks([])
    fig.suptitle(f"{cases[0].map}{'' if cases[0].held_out else ' (training map)'}")
    fig.tight_layout()
    return save_figure(fig, path)


def plot_bench_summary(rows: Sequence[ScoreRow], path: Path) -> Path:
    """Bars of mean per-cell AUROC per defect and method over the held-out maps."""
    held = [r for r in rows if r.held_out] or list(rows)
    defects = list(dict.fromkeys(r.defect for r in held))
    methods = list(dict.fromkeys(r.method for r in held))
    width = 0.8 / len(methods)
    fig = Figure(figsize=(9, 4))
    ax = fig.add_subplot()
    for k, m in enumerate(methods):
        means = [
            np.nanmean([r.auroc for r in held if r.defect == d and r.method == m] or [math.nan])
            for d in defects
        ]
        ax.bar(np.arange(len(defects)) + k * width, means, width, label=m)
    ax.axhline(0.5, color="grey", lw=0.8, ls=":")
    ax.set_xticks(np.arange(len(defects)) + 0.4 - width / 2, defects)
    ax.set_ylim(0, 1)
    ax.set_ylabel("per-cell ROC-AUC (mean over held-out maps)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_transfer(
    summary: Sequence[dict[str, object]], trained_on: Sequence[str], path: Path
) -> Path:
    """The VAE's mean held-out ROC-AUC on the real maps, one row per training map.

    Args:
        summary: ``transfer.csv`` rows (:func:`testbed.studies.map_quality.transfer_rows`
            of every training map).
        trained_on: The training maps, in row order.
        path: PNG to write.
    """
    vae = [r for r in summary if r["method"] == "vae_loss"]
    table = np.array([[r["auroc_real"] for r in vae if r["train"] == t] for t in trained_on])
    fig = Figure(figsize=(8, 3.8))
    ax = fig.add_subplot()
    im = ax.imshow(table, cmap="viridis", vmin=0.5, vmax=1.0)
    for (i, j), v in np.ndenumerate(table):
        ax.text(j, i, f"{v:.3f}", ha="center", va="center", color="w" if v < 0.8 else "k")
    ax.set_xticks(range(len(DEFECTS)), DEFECTS, rotation=20)
    ax.set_yticks(range(len(trained_on)), [f"train {t}" for t in trained_on])
    ax.set_title("VAE per-cell ROC-AUC, mean over the other real maps")
    fig.colorbar(im, ax=ax)
    fig.tight_layout()
    return save_figure(fig, path)
