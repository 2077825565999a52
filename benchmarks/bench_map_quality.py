"""Map-quality VAE and mapping-defect detector on CPU: training and whole-map scoring time.

The map is 1000 x 1000 cells: the Intel Research Lab map (``../shared/data/maps``) tiled
2 x 2 and cropped, so it has real structure everywhere. Baselines in the same process:

* inference: one network call per patch and a per-patch slice-add into the map (the
  textbook loop), against batched reconstruction and one ``index_add_`` scatter;
* the mapping-defect detector (:mod:`quality.maps.detector`, untrained weights: its cost
  does not depend on them) scoring the whole map in one forward pass, against the same
  loop and against the batched VAE, timed in turns with it;
* accumulation alone: the per-patch slice-add loop against the scatter, same losses.

Run with ``make bench``. torch runs on one CPU thread, as in training and scoring
(:func:`quality.maps.vae_net.torch_session`).
"""

import argparse
import time
from pathlib import Path

import numpy as np
import torch
from rich.console import Console
from rich.table import Table
from timing import best_seconds, median_ratio, median_seconds, rounds_of

from quality.maps.detector import DefectDetector, DefectNet, DetectorConfig
from quality.maps.vae import train_vae
from quality.maps.vae_net import VAEConfig, cell_losses, remap_cells, scored_origins, torch_session
from worlds.catalog import resolve_grid
from worlds.grid import OccupancyGrid

# Read with the data README's thresholds (resolve_grid's table): >= 250 free, <= 215 occupied.
INTEL = Path(__file__).resolve().parents[2] / "shared/data/maps/ipa_coverage_planning/intel_map.png"
SIDE_CELLS = 1000
EPOCHS = 2
# Patches pushed through the per-patch loop (its time is scaled to the whole map).
LOOP_PATCHES = 400
BATCH = VAEConfig().batch_size


def tiled_intel() -> OccupancyGrid:
    _, grid = resolve_grid(str(INTEL), 0.05)
    cells = np.tile(grid.cells, (2, 2))[:SIDE_CELLS, :SIDE_CELLS]
    return OccupancyGrid(cells, grid.resolution_m)


def per_patch_loop(model, grid, origins):
    """One forward pass and one slice-add per patch."""
    n = model.config.patch_size
    values = remap_cells(grid)
    total = np.zeros(grid.shape)
    count = np.zeros(grid.shape)
    with torch_session(0, torch.device("cpu")), torch.no_grad():
        for r, c in origins:
            x = torch.from_numpy(values[r : r + n, c : c + n].copy())[None, None]
            err = cell_losses(model.network(x)[0], x)[0, 0].double().numpy()
            total[r : r + n, c : c + n] += err
            count[r : r + n, c : c + n] += 1
    return np.where(count > 0, total / np.maximum(count, 1), 0.0)


def slice_add_loop(shape, origins, errors, n):
    total = np.zeros(shape)
    for (r, c), e in zip(origins, errors, strict=True):
        total[r : r + n, c : c + n] += e
    return total


def scatter_add(shape, origins, errors, n, batch=BATCH):
    """What ``MapQualityModel.loss_map`` does: one ``index_add_`` per batch of patches."""
    offsets = (np.arange(n)[:, None] * shape[1] + np.arange(n)[None, :]).ravel()
    total = torch.zeros(shape[0] * shape[1], dtype=torch.float64)
    for start in range(0, len(origins), batch):
        chunk = origins[start : start + batch]
        index = (chunk[:, 0] * shape[1] + chunk[:, 1])[:, None] + offsets
        values = torch.from_numpy(errors[start : start + batch].reshape(-1))
        total.index_add_(0, torch.from_numpy(index.ravel()), values)
    return total.numpy().reshape(shape)


def main():
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()
    grid = tiled_intel()
    config = VAEConfig(epochs=EPOCHS, patience=EPOCHS)
    t0 = time.perf_counter()
    model = train_vae(grid, config)
    train_s = time.perf_counter() - t0
    epochs = len(model.history.train_loss)
    origins = scored_origins(grid, config)
    detector_config = DetectorConfig()
    with torch_session(0, torch.device("cpu")):
        detector = DefectDetector(detector_config, DefectNet(detector_config.channels).eval())
    # The VAE and the detector side by side, round after round: their ratio is not swayed
    # by a load that drifts.
    rounds = rounds_of([lambda: model.loss_map(grid), lambda: detector.score_map(grid)], 2, 1)
    batched_s, detector_s = median_seconds(rounds, 0), median_seconds(rounds, 1)
    vae_over_detector = median_ratio(rounds, 0, 1)

    # The per-patch loop on a spread-out subset of the patches, its time scaled up.
    rng = np.random.default_rng(0)
    subset = origins[np.sort(rng.choice(len(origins), LOOP_PATCHES, replace=False))]
    t0 = time.perf_counter()
    per_patch_loop(model, grid, subset)
    loop_s = (time.perf_counter() - t0) * len(origins) / LOOP_PATCHES

    n = config.patch_size
    errors = rng.random((len(origins), n, n))
    np.testing.assert_allclose(
        scatter_add(grid.shape, origins, errors, n),
        slice_add_loop(grid.shape, origins, errors, n),
        rtol=1e-12,
    )
    add_loop_s = best_seconds(lambda: slice_add_loop(grid.shape, origins, errors, n), 2)
    scatter_s = best_seconds(lambda: scatter_add(grid.shape, origins, errors, n), 3)

    h, w = grid.shape
    title = (
        f"map-quality VAE, {w} x {h} cells (Intel tiled), {model.history.patches} training "
        f"patches, {len(origins)} scored patches, 1 torch thread"
    )
    table = Table(title=title)
    for col in ("stage", "time", "rate", "speed-up vs loop"):
        table.add_column(col, justify="left" if col == "stage" else "right")
    table.add_row(
        "training, per epoch",
        f"{train_s / epochs:.2f} s",
        f"{model.history.patches / (train_s / epochs):.0f} patches/s",
        "",
    )
    table.add_row(
        "inference, per-patch loop (scaled)",
        f"{loop_s:.2f} s",
        f"{len(origins) / loop_s:.0f} patches/s",
        "1x",
    )
    table.add_row(
        "inference, batched + scatter (whole map)",
        f"{batched_s:.2f} s",
        f"{len(origins) / batched_s:.0f} patches/s",
        f"{loop_s / batched_s:.1f}x",
    )
    table.add_row(
        f"detector, whole map ({vae_over_detector:.1f}x faster than the batched VAE)",
        f"{detector_s:.2f} s",
        f"{h * w / detector_s / 1e6:.1f} M cells/s",
        f"{loop_s / detector_s:.1f}x",
    )
    table.add_row("accumulation, slice-add loop", f"{add_loop_s * 1e3:.0f} ms", "", "1x")
    table.add_row(
        "accumulation, index_add_ scatter",
        f"{scatter_s * 1e3:.0f} ms",
        "",
        f"{add_loop_s / scatter_s:.1f}x",
    )
    Console(width=120).print(table)


if __name__ == "__main__":
    main()
