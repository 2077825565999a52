"""``testbed map-quality``, ``map-quality-bench`` and ``map-build``: map quality from the shell.

``map-quality`` trains (``--train``) or loads (``--model``) the patch VAE of
:mod:`quality.maps.vae` and writes the three-panel figure of the source study (input
map, reconstruction loss, flagged cells in blue, top regions outlined), ``loss.npy``,
``flags.npy``, ``flags.png`` and the ranked regions (``regions.csv``, ``regions.json``).
``map-quality-bench`` trains on one map, injects defects into it and into held-out maps
(:mod:`quality.maps.defects`), builds the mapping defects of held-out CARMEN logs, and
writes ``scores.csv``, ``global_metrics.csv`` and figures. ``map-build`` builds the
occupancy grid of a CARMEN log, optionally with a registration or loop-closure defect
and its ground-truth mask (:mod:`testbed.studies.log_maps`).

A map is a ROS ``map_server`` YAML, a bare map image (PNG/PGM, read with the
``--resolution`` and threshold options) or any world spec (rasterised as a laser-built map
shows it: obstacle surfaces occupied, their interiors unknown): see
:func:`worlds.catalog.resolve_grid`. The benchmark is
:mod:`testbed.studies.map_quality`, the figures :mod:`testbed.figures.map_quality`.
Heavy imports (torch, matplotlib) happen inside the commands.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import numpy as np
import typer
from rich.table import Table

from testbed.terminal import console, friendly_errors, progress_bar

if TYPE_CHECKING:
    from quality.maps.vae import MapAssessment, MapQualityModel
    from quality.maps.vae_net import VAEConfig
    from testbed.studies.records import ScoreRow
    from worlds.grid import OccupancyGrid

SCORE_FIELDS = (
    "auroc",
    "average_precision",
    "iou",
    "region_precision",
    "region_recall",
    "precision_at_recall",
)
SCORE_COLUMNS = ("ROC-AUC", "AP", "IoU", "region P", "region R", "P@R0.8")
# Defaults of the detector's training: corrupted copies of each training log per defect,
# and optimiser steps.
DETECTOR_SEEDS = 12
DETECTOR_STEPS = 500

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


def register(app: typer.Typer) -> None:
    """Add ``map-quality``, ``map-quality-bench`` and ``map-build`` to the ``testbed`` app."""
    app.command("map-quality")(map_quality)
    app.command("map-quality-bench")(map_quality_bench)
    app.command("map-build")(map_build)


@friendly_errors
def map_build(
    log: Annotated[
        Path, typer.Argument(metavar="LOG", help="A CARMEN corrected log (.log or .log.gz).")
    ],
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("results/map-build"),
    defect: Annotated[
        str | None,
        typer.Option(
            help="Also build the map with a mapping defect: registration or loop_closure."
        ),
    ] = None,
    seed: Annotated[int, typer.Option(help="Seed of the defect (place, direction, size).")] = 0,
    resolution: Annotated[float, typer.Option(help="Cell size (m).")] = 0.05,
) -> None:
    """Build an occupancy grid from a laser log (ROS map YAML + PGM), optionally with a defect."""
    from quality.maps.build import MapBuildConfig
    from testbed.studies.log_maps import MapBuildRun, write_log_maps

    run = MapBuildRun(build=MapBuildConfig(resolution_m=resolution), seed=seed)
    with progress_bar("[bold]cast scans[/]", count=True, elapsed=True) as bar:
        task = bar.add_task("cast", total=None)
        maps, files = write_log_maps(
            log,
            out,
            defect,
            run,
            lambda done, total: bar.update(task, completed=done, total=total),
        )
    grid = maps.clean
    table = Table(title=f"map-build {maps.name}", show_header=False)
    table.add_row("map", f"{grid.shape[1]} x {grid.shape[0]} cells at {grid.resolution_m:g} m")
    table.add_row(
        "cells",
        f"{grid.occupied.mean():.1%} occupied, {grid.free.mean():.1%} free, "
        f"{grid.unknown.mean():.1%} unknown",
    )
    if maps.corruption is not None and maps.mask is not None:
        c = maps.corruption
        dx, dy, dyaw = c.error
        table.add_row(
            "defect",
            f"{c.defect}: scans {c.first_scan}-{c.last_scan}, error {np.hypot(dx, dy):.2f} m "
            f"{np.rad2deg(dyaw):+.1f} deg, {int(maps.mask.sum())} cells differ",
        )
    for f in files:
        table.add_row("wrote", str(f))
    console.print(table)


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
    per_map: Annotated[
        float | None,
        typer.Option(
            "--per-map",
            metavar="K",
            help="Set tau_L on this map: median + K MAD of the loss of its occupied cells "
            "(no labels, no clean map; the benchmark uses 2).",
        ),
    ] = None,
    detector: Annotated[
        Path | None,
        typer.Option(
            help="Score with this mapping-defect detector (detector.pt of map-quality-bench) "
            "instead of a VAE; threshold median + K MAD, K from --per-map [the bench's]."
        ),
    ] = None,
    patch_size: PatchOpt = None,
    epochs: EpochsOpt = None,
    latent: LatentOpt = None,
    seed: SeedOpt = 0,
    device: DeviceOpt = "cpu",
    resolution: ResolutionOpt = 0.05,
    free_thresh: FreeThreshOpt = None,
    occupied_thresh: OccupiedThreshOpt = None,
    solid_worlds: SolidWorldsOpt = False,
) -> None:
    """Flag suspicious cells of a map with a patch VAE (or the mapping-defect detector); write
    the figure, score, flags and ranked regions."""
    from quality.maps.detector import load_detector
    from quality.maps.vae import load_model
    from testbed.figures.map_quality import save_assessment
    from worlds.catalog import resolve_grid
    from worlds.errors import InputError

    name, grid = resolve_grid(map_path, resolution, free_thresh, occupied_thresh, solid_worlds)
    out = out if out is not None else Path("results/map-quality") / name
    if detector is not None:
        loaded = load_detector(detector, device=device)
        found = loaded.assess(grid) if per_map is None else loaded.assess(grid, per_map)
        files = save_assessment(grid, found, out, title=name, score_label="defect logit")
        console.print(_assessment_table(name, grid, found, detector, files))
        return
    if train:
        config = _vae_config(patch_size, epochs, latent, seed)
        trained = _train_with_bar(grid, config, device).calibrated(grid)
        model_path = trained.save(model if model is not None else out / "model.pt")
    elif model is not None:
        trained = load_model(model, patch_size=patch_size, device=device)
        model_path = model
    else:
        raise InputError(
            "no model to assess the map with",
            field="--model",
            hint="give --model FILE, or --train to train one on this map",
        )
    if threshold is not None:
        trained = trained.with_threshold(threshold)
    with progress_bar("[bold]reconstruct[/]", count=True, elapsed=True) as bar:
        task = bar.add_task("reconstruct", total=None)
        result = trained.assess(
            grid,
            lambda done, total: bar.update(task, completed=done, total=total),
            per_map_k=per_map,
        )
    files = save_assessment(grid, result, out, title=name)
    details = [("patches reconstructed", str(result.patches))]
    if trained.history is not None and train:
        h = trained.history
        details.append(
            (
                "training",
                f"{h.patches} patches, {len(h.val_loss)} epochs, best val loss "
                f"{h.val_loss[h.best_epoch]:.1f} (epoch {h.best_epoch + 1})",
            )
        )
    console.print(_assessment_table(name, grid, result, model_path, files, details))


def _assessment_table(
    name: str,
    grid: OccupancyGrid,
    result: MapAssessment,
    model_path: Path,
    files: Iterable[Path],
    details: Iterable[tuple[str, str]] = (),
) -> Table:
    """The summary of ``map-quality``: the map, ``details``, threshold, flags, regions, files."""
    table = Table(title=f"map quality {name}", show_header=False)
    table.add_row("map", f"{grid.shape[1]} x {grid.shape[0]} cells at {grid.resolution_m:g} m")
    for key, value in details:
        table.add_row(key, value)
    table.add_row("threshold", f"{result.threshold:.4f}")
    known = ~grid.unknown
    flagged_known = np.count_nonzero(result.flags & known)
    table.add_row(
        "flagged cells",
        f"{flagged_known} known ({flagged_known / max(known.sum(), 1):.2%} of known cells), "
        f"{np.count_nonzero(result.flags & ~known)} unknown (frontiers)",
    )
    top = ", ".join(
        f"#{r.rank} {r.area_cells} cells at rows {r.box[0]}-{r.box[2]} cols {r.box[1]}-{r.box[3]}"
        for r in result.regions[:3]
    )
    table.add_row("regions", f"{len(result.regions)}" + (f"; top: {top}" if top else ""))
    table.add_row("model", str(model_path))
    for f in files:
        table.add_row("wrote", str(f))
    return table


@friendly_errors
def map_quality_bench(
    train: Annotated[
        str,
        typer.Option(help="Map to train the VAE on (see MAP of map-quality), or a CARMEN log."),
    ],
    test: Annotated[
        list[str] | None,
        typer.Option(
            help="Held-out map to evaluate on, or a CARMEN log (its map and its registration "
            "and loop-closure defects); repeat for several."
        ),
    ] = None,
    out: Annotated[Path, typer.Option(help="Output folder.")] = Path("results/map-quality-bench"),
    model: Annotated[
        Path | None, typer.Option(help="Use this trained model instead of training one.")
    ] = None,
    detector_seeds: Annotated[
        int,
        typer.Option(
            help="With a training log (or --detector-log): train the mapping-defect detector "
            "on this many corrupted copies of each log per defect (0: no detector)."
        ),
    ] = DETECTOR_SEEDS,
    detector_steps: Annotated[
        int, typer.Option(help="Training steps of the detector (batches of 16 crops).")
    ] = DETECTOR_STEPS,
    detector: Annotated[
        Path | None, typer.Option(help="Use this trained detector instead of training one.")
    ] = None,
    detector_log: Annotated[
        list[str] | None,
        typer.Option(
            help="Train the detector on this CARMEN log's corrupted copies; repeat for "
            "several (default: the --train log, if it is one). Use logs of other places "
            "than the test maps."
        ),
    ] = None,
    patch_size: PatchOpt = None,
    epochs: EpochsOpt = None,
    latent: LatentOpt = None,
    seed: SeedOpt = 0,
    device: DeviceOpt = "cpu",
    resolution: ResolutionOpt = 0.05,
    free_thresh: FreeThreshOpt = None,
    occupied_thresh: OccupiedThreshOpt = None,
    solid_worlds: SolidWorldsOpt = False,
) -> None:
    """Inject defects into the training and held-out maps (and build the mapping defects of
    held-out laser logs); score the VAE, the scene-normalised score, the mapping-defect
    detector and the baselines."""
    from quality.maps.detector import DetectorConfig, load_detector
    from quality.maps.vae import load_model
    from testbed.io.carmen import is_log
    from testbed.studies.log_maps import MapBuildRun, log_maps
    from testbed.studies.map_quality import (
        bench_map,
        self_supervised_detector,
        training_seeds,
        unique_names,
        write_bench,
    )
    from worlds.catalog import resolve_grid

    def load_grid(spec: str) -> tuple[str, OccupancyGrid]:
        return resolve_grid(spec, resolution, free_thresh, occupied_thresh, solid_worlds)

    run = MapBuildRun(seed=seed)
    if is_log(train):
        built = log_maps(train, (), run)[0]
        train_map = (built.name, built.clean)
    else:
        train_map = load_grid(train)
    with progress_bar("[bold]build maps[/]", count=True, elapsed=True) as bar:
        bar.add_task("maps", total=None)
        tests = unique_names([train_map[0]], [bench_map(t, load_grid, run) for t in test or ()])
    out.mkdir(parents=True, exist_ok=True)
    if model is None:
        config = _vae_config(patch_size, epochs, latent, seed)
        trained = _train_with_bar(train_map[1], config, device).calibrated(train_map[1])
        trained.save(out / "model.pt")
    else:
        trained = load_model(model, patch_size=patch_size, device=device)
        if trained.threshold is None or trained.reference is None:
            trained = trained.calibrated(train_map[1])
    found = None
    if detector is not None:
        found = load_detector(detector, device=device)
    elif detector_seeds > 0 and (detector_log or is_log(train)):
        config = DetectorConfig(steps=detector_steps, seed=seed)
        with progress_bar("[bold]detector[/]", count=True, elapsed=True) as bar:
            task = bar.add_task("detector", total=None)
            found = self_supervised_detector(
                detector_log or [train],
                training_seeds(detector_seeds),
                run,
                config,
                lambda stage, done, total: bar.update(
                    task, description=stage, completed=done, total=total
                ),
            )
        found.save(out / "detector.pt")
    with progress_bar("[bold]defects[/]", count=True, elapsed=True) as bar:
        task = bar.add_task("defects", total=None)
        rows, files = write_bench(
            trained,
            train_map,
            tests,
            out,
            seed=seed,
            progress=lambda done, total: bar.update(task, completed=done, total=total),
            detector=found,
        )
    console.print(_summary_table(rows, train_map[0]))
    for f in files:
        console.print(f"wrote {f}", highlight=False)


def _vae_config(
    patch_size: int | None, epochs: int | None, latent: int | None, seed: int
) -> VAEConfig:
    """The VAE configuration: its defaults, with the options that were given."""
    from quality.maps.vae_net import VAEConfig

    given = {"patch_size": patch_size, "epochs": epochs, "latent_dim": latent}
    return VAEConfig(seed=seed, **{k: v for k, v in given.items() if v is not None})


def _train_with_bar(grid: OccupancyGrid, config: VAEConfig, device: str) -> MapQualityModel:
    from quality.maps.vae import train_vae

    with progress_bar("[bold]train (epochs)[/]", count=True, elapsed=True) as bar:
        task = bar.add_task("train", total=config.epochs)
        return train_vae(
            grid, config, device, lambda done, _total: bar.update(task, completed=done)
        )


def _summary_table(rows: Iterable[ScoreRow], train_name: str) -> Table:
    """Mean per-cell and region scores per defect and method over the held-out maps."""
    held = [r for r in rows if r.held_out]
    table = Table(title=f"held-out maps, trained on {train_name}: means over maps")
    for col in ("defect", "method", *SCORE_COLUMNS):
        table.add_column(col, justify="left" if col in ("defect", "method") else "right")
    methods = list(dict.fromkeys(r.method for r in held))
    for defect in dict.fromkeys(r.defect for r in held):
        for method in methods:
            sel = [r for r in held if r.defect == defect and r.method == method]
            means = (_mean([getattr(r, k) for r in sel]) for k in SCORE_FIELDS)
            first = method == methods[0]
            table.add_row(defect if first else "", method, *(f"{m:.3f}" for m in means))
        table.add_section()
    return table


def _mean(values: list[float]) -> float:
    """Mean of the non-NaN values; NaN if there are none (a score undefined everywhere)."""
    finite = [v for v in values if not np.isnan(v)]
    return float(np.mean(finite)) if finite else float("nan")
