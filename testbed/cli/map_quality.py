"""``testbed map-quality`` and ``testbed map-quality-bench``: the map-quality VAE from the shell.

``map-quality`` trains (``--train``) or loads (``--model``) the patch VAE of
:mod:`quality.map_quality` and writes the three-panel figure of the source study (input
map, reconstruction loss, flagged cells in blue), ``loss.npy``, ``flags.npy`` and
``flags.png``. ``map-quality-bench`` trains on one map, injects defects into it and into
held-out maps (:mod:`quality.map_defects`) and writes ``scores.csv``,
``global_metrics.csv`` and figures.

A map is a ROS ``map_server`` YAML, a bare map image (PNG/PGM, read with the
``--resolution`` and threshold options) or any world spec (rasterised as a laser-built map
shows it: obstacle surfaces occupied, their interiors unknown). The figure
writers below are plain functions, so scripts can call them too. Heavy imports (torch,
matplotlib) happen inside the functions.
"""

from __future__ import annotations

import csv
import dataclasses
import itertools
import math
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import numpy as np
import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from testbed.cli.common import console, err_console, friendly_errors

if TYPE_CHECKING:
    from quality.map_defects import FilatovMetrics
    from quality.map_quality import (
        BenchCase,
        MapAssessment,
        MapQualityModel,
        ScoreRow,
        VAEConfig,
    )
    from worlds.grid import OccupancyGrid

IMAGE_SUFFIXES = (".png", ".pgm", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
# map_server thresholds (free, occupied) of a bare image: the ROS defaults, except for
# images whose grey levels are known not to be map_server levels. intel_map.png (the data
# README): >= 250 free, 216-249 unknown, <= 215 occupied.
ROS_THRESHOLDS = (0.196, 0.65)
IMAGE_THRESHOLDS = {"intel_map.png": (0.02, 0.155)}
# Display values of the map panels (gray colormap): free white, unknown grey, occupied black.
SHOW_FREE, SHOW_UNKNOWN, SHOW_OCCUPIED = 1.0, 0.7, 0.0
FLAG_RGB = (30, 90, 255)
TRUTH_RGB = (230, 30, 30)
SCORE_FIELDS = ("auroc", "average_precision", "iou")
# Crop margin (cells) around a defect region in the bench figures.
CROP_MARGIN_CELLS = 24

MapArg = Annotated[
    str,
    typer.Argument(
        metavar="MAP",
        help="A ROS map YAML, a map image (PNG/PGM) or a world spec (rasterised).",
    ),
]
ResolutionOpt = Annotated[
    float, typer.Option(help="Cell size (m) of a bare map image or a rasterised world.")
]
FreeThreshOpt = Annotated[
    float | None,
    typer.Option(
        help="map_server free_thresh for a bare map image [0.196; 0.02 for intel_map.png]."
    ),
]
OccupiedThreshOpt = Annotated[
    float | None,
    typer.Option(
        help="map_server occupied_thresh for a bare map image [0.65; 0.155 for intel_map.png]."
    ),
]
SolidWorldsOpt = Annotated[
    bool,
    typer.Option("--solid-worlds", help="Rasterise world specs with solid obstacles (no unknown)."),
]
EpochsOpt = Annotated[
    int | None, typer.Option(help="Most training epochs, early stopping may end sooner [50].")
]
LatentOpt = Annotated[int | None, typer.Option(help="Latent size of the VAE [16].")]
PatchOpt = Annotated[
    int | None, typer.Option(help="Patch side N in cells [28]; a loaded model must match.")
]
SeedOpt = Annotated[int, typer.Option(help="Seed of training (and of the defects).")]
DeviceOpt = Annotated[str, typer.Option(help="torch device: cpu (default), cuda, cuda:1...")]
ThreadsOpt = Annotated[
    int, typer.Option(help="torch CPU threads; results repeat exactly for the same count.")
]


def register(app: typer.Typer) -> None:
    """Add ``map-quality`` and ``map-quality-bench`` to the ``testbed`` app."""
    app.command("map-quality")(map_quality)
    app.command("map-quality-bench")(map_quality_bench)


@friendly_errors
def map_quality(
    map_path: MapArg,
    train: Annotated[
        bool, typer.Option("--train", help="Train a model on MAP and calibrate tau_L on it.")
    ] = False,
    model: Annotated[
        Path | None,
        typer.Option(
            help="Model file to load; with --train, where to save (default OUT/model.pt)."
        ),
    ] = None,
    out: Annotated[
        Path | None, typer.Option(help="Output folder (default results/map-quality/<map>).")
    ] = None,
    threshold: Annotated[
        float | None, typer.Option(help="tau_L to use instead of the model's calibrated one.")
    ] = None,
    patch_size: PatchOpt = None,
    epochs: EpochsOpt = None,
    latent: LatentOpt = None,
    seed: SeedOpt = 0,
    device: DeviceOpt = "cpu",
    threads: ThreadsOpt = 1,
    resolution: ResolutionOpt = 0.05,
    free_thresh: FreeThreshOpt = None,
    occupied_thresh: OccupiedThreshOpt = None,
    solid_worlds: SolidWorldsOpt = False,
) -> None:
    """Flag suspicious cells of a map with a patch VAE; write the figure, loss and flags."""
    from quality.map_quality import load_model
    from worlds.errors import InputError

    name, grid = load_grid(map_path, resolution, free_thresh, occupied_thresh, solid_worlds)
    out = out if out is not None else Path("results/map-quality") / name
    if train:
        config = _vae_config(patch_size, epochs, latent, seed, threads)
        trained = _train_with_bar(grid, config, device).calibrated(grid)
        model_path = trained.save(model if model is not None else out / "model.pt")
    elif model is not None:
        trained = load_model(model, patch_size=patch_size, device=device, threads=threads)
        model_path = model
    else:
        raise InputError(
            "no model to assess the map with",
            field="--model",
            hint="give --model FILE, or --train to train one on this map",
        )
    if threshold is not None:
        trained = trained.with_threshold(threshold)
    with _bar("reconstruct") as bar:
        task = bar.add_task("reconstruct", total=None)
        result = trained.assess(
            grid, lambda done, total: bar.update(task, completed=done, total=total)
        )
    files = save_assessment(grid, result, out, title=name)
    table = Table(title=f"map quality {name}", show_header=False)
    table.add_row("map", f"{grid.shape[1]} x {grid.shape[0]} cells at {grid.resolution_m:g} m")
    table.add_row("patches reconstructed", str(result.patches))
    if trained.history is not None and train:
        h = trained.history
        table.add_row(
            "training",
            f"{h.patches} patches, {len(h.val_loss)} epochs, best val loss "
            f"{h.val_loss[h.best_epoch]:.1f} (epoch {h.best_epoch + 1})",
        )
    table.add_row("threshold tau_L", f"{result.threshold:.4f}")
    known = ~grid.unknown
    flagged_known = np.count_nonzero(result.flags & known)
    table.add_row(
        "flagged cells",
        f"{flagged_known} known ({flagged_known / max(known.sum(), 1):.2%} of known cells), "
        f"{np.count_nonzero(result.flags & ~known)} unknown (frontiers)",
    )
    table.add_row("model", str(model_path))
    for f in files:
        table.add_row("wrote", str(f))
    console.print(table)


@friendly_errors
def map_quality_bench(
    train: Annotated[str, typer.Option(help="Map to train the VAE on (see MAP of map-quality).")],
    test: Annotated[
        list[str] | None,
        typer.Option(help="Held-out map to evaluate on; repeat for several."),
    ] = None,
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("results/map-quality-bench"),
    model: Annotated[
        Path | None, typer.Option(help="Use this trained model instead of training one.")
    ] = None,
    patch_size: PatchOpt = None,
    epochs: EpochsOpt = None,
    latent: LatentOpt = None,
    seed: SeedOpt = 0,
    device: DeviceOpt = "cpu",
    threads: ThreadsOpt = 1,
    resolution: ResolutionOpt = 0.05,
    free_thresh: FreeThreshOpt = None,
    occupied_thresh: OccupiedThreshOpt = None,
    solid_worlds: SolidWorldsOpt = False,
) -> None:
    """Inject defects into the training and held-out maps; score the VAE and the baselines."""
    from quality.map_quality import load_model

    train_map = load_grid(train, resolution, free_thresh, occupied_thresh, solid_worlds)
    tests = _unique_names(
        [train_map[0]],
        [load_grid(t, resolution, free_thresh, occupied_thresh, solid_worlds) for t in test or ()],
    )
    out.mkdir(parents=True, exist_ok=True)
    if model is None:
        config = _vae_config(patch_size, epochs, latent, seed, threads)
        trained = _train_with_bar(train_map[1], config, device).calibrated(train_map[1])
        trained.save(out / "model.pt")
    else:
        trained = load_model(model, patch_size=patch_size, device=device, threads=threads)
        if trained.threshold is None:
            trained = trained.calibrated(train_map[1])
    with _bar("defects") as bar:
        task = bar.add_task("defects", total=None)
        rows, files = write_bench(
            trained,
            train_map,
            tests,
            out,
            seed=seed,
            progress=lambda done, total: bar.update(task, completed=done, total=total),
        )
    console.print(_summary_table(rows, train_map[0]))
    for f in files:
        console.print(f"wrote {f}", highlight=False)


def write_bench(
    model: MapQualityModel,
    train: tuple[str, OccupancyGrid],
    tests: Sequence[tuple[str, OccupancyGrid]],
    out: Path,
    seed: int = 0,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[list[ScoreRow], list[Path]]:
    """Run :func:`quality.map_quality.bench_cases` and write its results under ``out``.

    Writes ``scores.csv`` (map, defect, method, auroc, average_precision, iou, held_out),
    ``global_metrics.csv`` (Filatov metrics of every clean and damaged map), one
    ``<map>_defects.png`` per map and ``auroc.png``.

    Returns:
        The score rows and the files written.
    """
    from quality.map_defects import DEFECTS
    from quality.map_quality import bench_cases

    rows: list[ScoreRow] = []
    metrics: list[dict[str, object]] = []
    files: list[Path] = []
    total = (1 + len(tests)) * len(DEFECTS)
    cases = bench_cases(model, train, tests, seed=seed)
    for name, group in itertools.groupby(cases, key=lambda case: case.map):
        per_map = []
        for case in group:
            if not per_map:
                metrics.append(_metrics_row(name, "clean", case.clean_metrics))
            metrics.append(_metrics_row(name, case.damaged.defect, case.metrics))
            rows.extend(case.rows)
            per_map.append(case)
            if progress is not None:
                progress(len(rows) // len(case.rows), total)
        files.append(plot_bench_map(per_map, out / f"{name}_defects.png"))
    files.insert(0, write_csv(out / "global_metrics.csv", metrics))
    files.insert(0, write_csv(out / "scores.csv", [dataclasses.asdict(r) for r in rows]))
    files.append(plot_bench_summary(rows, out / "auroc.png"))
    return rows, files


def load_grid(
    spec: str,
    resolution_m: float,
    free_thresh: float | None = None,
    occupied_thresh: float | None = None,
    solid_worlds: bool = False,
) -> tuple[str, OccupancyGrid]:
    """``(name, grid)`` of a ROS map YAML, a bare map image or a world spec (rasterised).

    Args:
        spec: The YAML or image path, or a world name / spec file.
        resolution_m: Cell size of a bare image or a rasterised world.
        free_thresh, occupied_thresh: Thresholds of a bare image; ``None`` takes the
            image's entry of :data:`IMAGE_THRESHOLDS`, else the ROS defaults.
        solid_worlds: Keep a rasterised world's obstacles solid; by default their interiors
            are unknown (:func:`quality.map_defects.surface_view`), as in a real map.
    """
    from quality.map_defects import surface_view
    from worlds.catalog import resolve_world
    from worlds.grid import OccupancyGrid, load_image, load_map
    from worlds.world import read_yaml

    path = Path(spec)
    suffix = path.suffix.lower()
    if suffix in (".yaml", ".yml"):
        doc = read_yaml(path)
        if isinstance(doc, dict) and "image" in doc:
            return path.stem, load_map(path)
    elif suffix in IMAGE_SUFFIXES:
        free, occupied = IMAGE_THRESHOLDS.get(path.name, ROS_THRESHOLDS)
        grid = load_image(
            path,
            resolution_m,
            free_thresh=free if free_thresh is None else free_thresh,
            occupied_thresh=occupied if occupied_thresh is None else occupied_thresh,
        )
        return path.stem, grid
    world = resolve_world(spec)
    name = path.stem if suffix in (".yaml", ".yml") else world.name
    grid = OccupancyGrid.from_world(world, resolution_m)
    return name, grid if solid_worlds else surface_view(grid)


def _vae_config(
    patch_size: int | None, epochs: int | None, latent: int | None, seed: int, threads: int
) -> VAEConfig:
    """The VAE configuration: its defaults, with the options that were given."""
    from quality.map_quality import VAEConfig

    given = {"patch_size": patch_size, "epochs": epochs, "latent_dim": latent}
    return VAEConfig(
        seed=seed, threads=threads, **{k: v for k, v in given.items() if v is not None}
    )


def _unique_names(
    taken: list[str], maps: Sequence[tuple[str, OccupancyGrid]]
) -> list[tuple[str, OccupancyGrid]]:
    """The maps with ``-2``, ``-3``... appended to names already used (the files use them)."""
    out = []
    for name, grid in maps:
        unique, k = name, 1
        while unique in taken:
            k += 1
            unique = f"{name}-{k}"
        taken.append(unique)
        out.append((unique, grid))
    return out


def _bar(label: str) -> Progress:
    return Progress(
        TextColumn(f"[bold]{label}[/]"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=err_console,
        transient=True,
    )


def _train_with_bar(grid: OccupancyGrid, config: VAEConfig, device: str) -> MapQualityModel:
    from quality.map_quality import train_vae

    with _bar("train (epochs)") as bar:
        task = bar.add_task("train", total=config.epochs)
        return train_vae(
            grid, config, device, lambda done, _total: bar.update(task, completed=done)
        )


def _metrics_row(name: str, defect: str, m: FilatovMetrics) -> dict[str, object]:
    return {"map": name, "defect": defect, **dataclasses.asdict(m)}


def write_csv(path: Path, rows: Sequence[dict[str, object]]) -> Path:
    """Write dict rows (same keys) as CSV; floats with repr precision, NaN as ``nan``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return path


def _summary_table(rows: Iterable[ScoreRow], train_name: str) -> Table:
    """Mean AUROC, AP and IoU per defect and method over the held-out maps."""
    held = [r for r in rows if r.held_out]
    table = Table(title=f"held-out maps, trained on {train_name}: means over maps")
    for col in ("defect", "method", "ROC-AUC", "AP", "IoU"):
        table.add_column(col, justify="left" if col in ("defect", "method") else "right")
    methods = list(dict.fromkeys(r.method for r in held))
    for defect in dict.fromkeys(r.defect for r in held):
        for method in methods:
            sel = [r for r in held if r.defect == defect and r.method == method]
            means = (np.nanmean([getattr(r, k) for r in sel]) for k in SCORE_FIELDS)
            first = method == methods[0]
            table.add_row(defect if first else "", method, *(f"{m:.3f}" for m in means))
        table.add_section()
    return table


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


def save_assessment(
    grid: OccupancyGrid, result: MapAssessment, out: Path, title: str = ""
) -> list[Path]:
    """Write ``map_quality.png`` (three panels), ``loss.npy``, ``flags.npy`` and ``flags.png``.

    ``loss.npy`` and ``flags.npy`` are map-shaped with row 0 at the bottom (the grid's
    convention); ``flags.png`` is one pixel per cell, top row first as in map images.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    out.mkdir(parents=True, exist_ok=True)
    loss_path, flags_path = out / "loss.npy", out / "flags.npy"
    np.save(loss_path, result.loss)
    np.save(flags_path, result.flags)
    overlay = _overlay(grid, result.flags, FLAG_RGB)
    png_path = out / "flags.png"
    Image.fromarray(overlay[::-1]).save(png_path)
    h, w = grid.shape
    fig, axes = plt.subplots(1, 3, figsize=(15, 5.5 * h / w + 1.0), constrained_layout=True)
    axes[0].imshow(map_image(grid), cmap="gray", vmin=0, vmax=1, origin="lower")
    axes[0].set_title("input map")
    known_loss = result.loss[~grid.unknown]
    vmax = float(np.percentile(known_loss, 99.5)) if known_loss.size else 1.0
    im = axes[1].imshow(result.loss, cmap="magma", vmin=0, vmax=max(vmax, 1e-6), origin="lower")
    axes[1].set_title("reconstruction loss L")
    fig.colorbar(im, ax=axes[1], shrink=0.8)
    axes[2].imshow(overlay, origin="lower")
    axes[2].set_title(f"flagged cells (L > {result.threshold:.3f}) in blue")
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    if title:
        fig.suptitle(title)
    fig_path = out / "map_quality.png"
    fig.savefig(fig_path, dpi=120)
    plt.close(fig)
    return [fig_path, loss_path, flags_path, png_path]


def plot_bench_map(cases: Sequence[BenchCase], path: Path) -> Path:
    """One row per defect of one map: damaged map with truth (red), VAE loss, VAE flags (blue).

    Each row is cropped to the first damaged region and a margin.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(cases), 3, figsize=(10, 3.3 * len(cases)), squeeze=False)
    for row, case in zip(axes, cases, strict=True):
        d = case.damaged
        r0, c0, r1, c1 = d.regions[0]
        crop = (
            slice(max(r0 - CROP_MARGIN_CELLS, 0), r1 + CROP_MARGIN_CELLS),
            slice(max(c0 - CROP_MARGIN_CELLS, 0), c1 + CROP_MARGIN_CELLS),
        )
        vae = next(r for r in case.rows if r.method == "vae_loss")
        row[0].imshow(_overlay(d.grid, d.mask, TRUTH_RGB)[crop], origin="lower")
        row[0].set_title(f"{d.defect} (truth in red)", fontsize=9)
        loss = case.scores["vae_loss"]
        row[1].imshow(loss[crop], cmap="magma", vmin=0, origin="lower")
        row[1].set_title(
            f"VAE loss, AUROC {vae.auroc:.3f} AP {vae.average_precision:.3f}", fontsize=9
        )
        row[2].imshow(_overlay(d.grid, case.flags["vae_loss"], FLAG_RGB)[crop], origin="lower")
        row[2].set_title(f"flagged (blue), IoU {vae.iou:.3f}", fontsize=9)
        for ax in row:
            ax.set_xticks([])
            ax.set_yticks([])
    fig.suptitle(f"{cases[0].map}{'' if cases[0].held_out else ' (training map)'}")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_bench_summary(rows: Sequence[ScoreRow], path: Path) -> Path:
    """Bars of mean per-cell AUROC per defect and method over the held-out maps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    held = [r for r in rows if r.held_out] or list(rows)
    defects = list(dict.fromkeys(r.defect for r in held))
    methods = list(dict.fromkeys(r.method for r in held))
    width = 0.8 / len(methods)
    fig, ax = plt.subplots(figsize=(9, 4))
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
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
