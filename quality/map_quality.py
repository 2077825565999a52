"""Reference-free map quality: a variational autoencoder over occupancy-grid patches.

The method (see ``../shared/research/planning-mapquality.md``, section 3):

1. Remap the cells to three values: unknown 1, occupied 0.25, free 0.
2. Cut the map into ``N x N`` patches (N = 28) at a stride; keep for training only patches
   with at least 5% occupied and at most 45% unknown cells.
3. Train a convolutional VAE on them, each batch in a random one of the 8 rotations and
   reflections of the square (one map is enough; it transfers to maps of similar
   structure, whatever the orientation of their walls).
4. Reconstruct every non-uniform patch of a map, and average each cell's reconstruction
   loss over the patches that cover it: the loss map L.
5. Flag the cells with L above a threshold tau_L, given or calibrated as a percentile of L
   over the known cells of a clean map.

The decoder gives each cell a distribution over its three classes (free, occupied,
unknown) and the per-cell loss is the negative log-likelihood of the cell's class. A
regression on the remapped values would be ill-posed here: a reconstruction blurred
between free (0) and unknown (1) passes through the occupied value (0.25), so every ragged
frontier cost as much as a missed or invented wall, and on maps with much unexplored
border (Intel) frontier cells outranked the doubled and thickened walls.

torch is imported here only. Training and inference run inside :func:`torch_session`,
which seeds torch, pins the thread count and turns on deterministic algorithms, then
restores all three: the same seed gives the same model and the same loss map.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import math
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from quality.map_defects import (
    DEFECTS,
    DefectConfig,
    DefectedMap,
    FilatovMetrics,
    evaluation_domain,
    filatov_metrics,
    inject_defect,
    local_corner_density,
    local_occupied_proportion,
    percentile_threshold,
    score_cells,
    window_sums,
)
from worlds.errors import InputError
from worlds.grid import OccupancyGrid

# The remapping of the source study: unknown is the "loudest" value, occupied in between.
UNKNOWN_VALUE = 1.0
OCCUPIED_VALUE = 0.25
FREE_VALUE = 0.0

# Two stride-2 convolutions halve the patch twice, so N must be a multiple of this.
PATCH_MULTIPLE = 4
# Decoder output classes per cell, in this order (see :func:`patch_classes`).
CLASSES = ("free", "occupied", "unknown")
# The dihedral group of the square: 4 rotations, each with and without a reflection.
SYMMETRIES = 8
CHECKPOINT_FORMAT = "map-quality-vae"
CHECKPOINT_VERSION = 2

# Progress callback: ``progress(done, total)`` after each epoch or inference batch.
Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class VAEConfig:
    """Patches, network and training of the map-quality VAE.

    Args:
        patch_size: Patch side N in cells (a multiple of 4).
        stride: Step between patches (cells) when building the loss map.
        train_stride: Step between training patches (cells).
        min_occupied: tau_o, the least fraction of occupied cells of a training patch.
        max_unknown: tau_u, the largest fraction of unknown cells of a training patch.
        latent_dim: Size of the latent code.
        channels: Channels of the two convolution stages.
        beta: Weight of the KL term of the evidence lower bound.
        epochs: Most training epochs.
        batch_size: Patches per optimiser step and per inference batch.
        learning_rate: Adam step size.
        val_fraction: Fraction of training patches held out for early stopping.
        patience: Epochs without a better validation loss before training stops. On
            small maps (about 1000 patches, 20 batches an epoch) the validation loss
            wanders for the first few epochs: with 4, Freiburg 79 stopped at epoch 6 with
            a validation loss of 487, where 50 epochs reach 158.
        augment: Train on a random rotation / reflection of each batch (the validation
            patches are held out in all 8 of them).
        seed: Seeds weights, split, shuffling, augmentation and the sampling noise.
        threads: torch CPU threads (results are reproducible for a fixed count). One by
            default: on a shared 2-core machine two threads ran up to 10 times slower
            than one (oversubscribed OpenMP threads spin), and one thread keeps the
            numbers independent of the machine's core count.
        threshold_percentile: Percentile of the clean map's per-cell loss that
            calibrates tau_L.
    """

    patch_size: int = 28
    stride: int = 4
    train_stride: int = 7
    min_occupied: float = 0.05
    max_unknown: float = 0.45
    latent_dim: int = 16
    channels: tuple[int, int] = (16, 32)
    beta: float = 1.0
    epochs: int = 50
    batch_size: int = 256
    learning_rate: float = 3e-3
    val_fraction: float = 0.1
    patience: int = 10
    augment: bool = True
    seed: int = 0
    threads: int = 1
    threshold_percentile: float = 99.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "channels", tuple(int(c) for c in self.channels))
        if self.patch_size < PATCH_MULTIPLE or self.patch_size % PATCH_MULTIPLE:
            raise InputError(
                f"must be a positive multiple of {PATCH_MULTIPLE}, got {self.patch_size!r}",
                field="patch_size",
                hint="the source study uses 28",
            )
        counts = {
            "stride": self.stride,
            "train_stride": self.train_stride,
            "latent_dim": self.latent_dim,
            "epochs": self.epochs,
            "batch_size": self.batch_size,
            "patience": self.patience,
            "threads": self.threads,
        }
        if len(self.channels) != 2:
            raise InputError(f"need two channel counts, got {self.channels!r}", field="channels")
        counts.update({"channels": min(self.channels)})
        for name, value in counts.items():
            if not value >= 1:
                raise InputError(f"must be >= 1, got {value!r}", field=name)
        fractions = {"min_occupied": self.min_occupied, "max_unknown": self.max_unknown}
        for name, value in fractions.items():
            if not 0.0 <= value <= 1.0:
                raise InputError(f"must be a fraction in [0, 1], got {value!r}", field=name)
        if not 0.0 < self.val_fraction < 1.0:
            raise InputError(f"must be in (0, 1), got {self.val_fraction!r}", field="val_fraction")
        for name, value in (("beta", self.beta), ("learning_rate", self.learning_rate)):
            if not (math.isfinite(value) and value > 0.0):
                raise InputError(f"must be positive, got {value!r}", field=name)
        if not 0.0 <= self.threshold_percentile <= 100.0:
            raise InputError(
                f"must be in [0, 100], got {self.threshold_percentile!r}",
                field="threshold_percentile",
            )


def remap_cells(grid: OccupancyGrid) -> NDArray[np.float32]:
    """``(H, W)`` float32 cell values: unknown 1, occupied 0.25, free 0."""
    values = np.full(grid.shape, FREE_VALUE, np.float32)
    values[grid.occupied] = OCCUPIED_VALUE
    values[grid.unknown] = UNKNOWN_VALUE
    return values


def patch_origins(shape: tuple[int, int], size: int, stride: int) -> NDArray[np.int64]:
    """``(P, 2)`` ``(row, col)`` lower-left corners of patches that cover every cell.

    Patches start every ``stride`` cells; one more row and column of patches is aligned
    with the top and right edges when the stride does not land there.

    Raises:
        InputError: The map is smaller than one patch.
    """
    h, w = shape
    if h < size or w < size:
        raise InputError(
            f"map of {w} x {h} cells is smaller than one {size} x {size} patch",
            field="map",
            hint=f"use a map of at least {size} x {size} cells or a smaller patch_size",
        )
    rows = np.union1d(np.arange(0, h - size + 1, stride), [h - size])
    cols = np.union1d(np.arange(0, w - size + 1, stride), [w - size])
    r, c = np.meshgrid(rows, cols, indexing="ij")
    return np.stack([r.ravel(), c.ravel()], axis=1)


def gather_patches(values: NDArray, origins: NDArray[np.int64], size: int) -> NDArray:
    """``(P, size, size)`` copies of the patches of ``values`` at ``(P, 2)`` origins."""
    windows = np.lib.stride_tricks.sliding_window_view(values, (size, size))
    return np.ascontiguousarray(windows[origins[:, 0], origins[:, 1]])


def training_origins(grid: OccupancyGrid, config: VAEConfig) -> NDArray[np.int64]:
    """``(P, 2)`` origins of the patches that pass the tau_o / tau_u filter.

    Raises:
        InputError: The map is smaller than one patch or no patch passes the filter.
    """
    n = config.patch_size
    origins = patch_origins(grid.shape, n, config.train_stride)
    occupied = window_sums(grid.occupied, origins[:, 0], origins[:, 1], n) / n**2
    unknown = window_sums(grid.unknown, origins[:, 0], origins[:, 1], n) / n**2
    keep = (occupied >= config.min_occupied) & (unknown <= config.max_unknown)
    if np.count_nonzero(keep) < 2:
        raise InputError(
            f"{np.count_nonzero(keep)} patch(es) of the map have >= {config.min_occupied:.0%} "
            f"occupied and <= {config.max_unknown:.0%} unknown cells; training needs 2 or more",
            field="map",
            hint="train on a map with explored walls (an all-unknown map has none), "
            "or lower min_occupied / raise max_unknown",
        )
    return origins[keep]


def scored_origins(grid: OccupancyGrid, config: VAEConfig) -> NDArray[np.int64]:
    """``(P, 2)`` origins of the non-uniform patches, the ones the loss map is built from.

    A patch that is all free, all occupied or all unknown is skipped: there is nothing to
    judge in it.

    Raises:
        InputError: The map is smaller than one patch or has no non-uniform patch (it is
            all unknown, say).
    """
    n = config.patch_size
    origins = patch_origins(grid.shape, n, config.stride)
    occupied = window_sums(grid.occupied, origins[:, 0], origins[:, 1], n)
    unknown = window_sums(grid.unknown, origins[:, 0], origins[:, 1], n)
    uniform = (occupied == n * n) | (unknown == n * n) | (occupied + unknown == 0)
    if uniform.all():
        kind = "unknown" if grid.unknown.all() else "uniform"
        raise InputError(
            f"the map is all {kind}: every patch is uniform, there is nothing to assess",
            field="map",
            hint="give a map with explored free space and walls",
        )
    return origins[~uniform]


class MapVAE(nn.Module):
    """Convolutional VAE over ``(B, 1, N, N)`` patches of remapped cell values in [0, 1].

    Encoder: two 3x3 stride-2 convolutions (N -> N/2 -> N/4) and linear heads for the
    mean and log-variance of a diagonal Gaussian posterior. Decoder: a linear layer back to
    the feature map and two 4x4 stride-2 transposed convolutions to ``(B, 3, N, N)``
    logits of the cell classes :data:`CLASSES`.
    """

    def __init__(self, patch_size: int, latent_dim: int, channels: tuple[int, int]) -> None:
        super().__init__()
        c1, c2 = channels
        side = patch_size // PATCH_MULTIPLE
        features = c2 * side * side
        self.encoder = nn.Sequential(
            nn.Conv2d(1, c1, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(c1, c2, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.Flatten(),
        )
        self.to_mean = nn.Linear(features, latent_dim)
        self.to_log_var = nn.Linear(features, latent_dim)
        self.decoder = nn.Sequential(
            nn.Linear(latent_dim, features),
            nn.ReLU(),
            nn.Unflatten(1, (c2, side, side)),
            nn.ConvTranspose2d(c2, c1, 4, stride=2, padding=1),
            nn.ReLU(),
            nn.ConvTranspose2d(c1, len(CLASSES), 4, stride=2, padding=1),
        )

    def forward(
        self, x: torch.Tensor, noise: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Reconstruct ``x``; ``noise`` ``(B, latent)`` samples the posterior, None uses its mean.

        Returns:
            The reconstruction, class logits ``(B, 3, N, N)``; the posterior mean and
            log-variance ``(B, latent)``.
        """
        h = self.encoder(x)
        mean, log_var = self.to_mean(h), self.to_log_var(h)
        z = mean if noise is None else mean + torch.exp(0.5 * log_var) * noise
        return self.decoder(z), mean, log_var


def patch_classes(x: torch.Tensor) -> torch.Tensor:
    """Class indices (free 0, occupied 1, unknown 2) of remapped cell values, same shape."""
    return (x > FREE_VALUE).long() + (x == UNKNOWN_VALUE).long()


def cell_losses(logits: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """``(B, 1, N, N)`` per-cell loss: -log of the probability given to the cell's class.

    Args:
        logits: ``(B, 3, N, N)`` decoder output.
        x: ``(B, 1, N, N)`` the remapped patches (the targets).
    """
    target = patch_classes(x[:, 0])
    return nn.functional.cross_entropy(logits, target, reduction="none")[:, None]


def symmetry(x: torch.Tensor, k: int) -> torch.Tensor:
    """Symmetry ``k`` (0-7) of the square on the last two axes of ``(..., N, N)``.

    Reflect (flip the columns) if ``k >= 4``, then rotate by ``k mod 4`` quarter turns.
    """
    return torch.rot90(x.flip(-1) if k >= 4 else x, k % 4, dims=(-2, -1))


@contextlib.contextmanager
def torch_session(seed: int, threads: int, device: torch.device) -> Iterator[None]:
    """Seed torch, pin its threads and force deterministic kernels; restore all on exit."""
    threads_before = torch.get_num_threads()
    deterministic_before = torch.are_deterministic_algorithms_enabled()
    cuda = [device.index or 0] if device.type == "cuda" else []
    with torch.random.fork_rng(devices=cuda):
        torch.manual_seed(seed)
        torch.set_num_threads(min(threads, os.cpu_count() or threads))
        torch.use_deterministic_algorithms(True, warn_only=device.type != "cpu")
        try:
            yield
        finally:
            torch.set_num_threads(threads_before)
            torch.use_deterministic_algorithms(deterministic_before)


@dataclass(frozen=True)
class TrainingHistory:
    """Mean per-patch loss (negative ELBO) per epoch, and the epoch whose weights were kept."""

    train_loss: tuple[float, ...]
    val_loss: tuple[float, ...]
    best_epoch: int
    patches: int


@dataclass(frozen=True)
class MapAssessment:
    """The verdict on one map.

    Args:
        loss: ``(H, W)`` float32 mean per-cell reconstruction loss (0 off scored patches).
        flags: ``(H, W)`` bool, ``loss > threshold``.
        threshold: tau_L.
        patches: Number of patches reconstructed.
    """

    loss: NDArray[np.float32]
    flags: NDArray[np.bool_]
    threshold: float
    patches: int


@dataclass(frozen=True, eq=False)
class MapQualityModel:
    """A trained VAE with its configuration and (once calibrated) its threshold tau_L.

    Args:
        config: How it was trained (the patch size is checked on load).
        network: The VAE, in eval mode.
        threshold: tau_L, or ``None`` before calibration.
        history: Training losses, if it was trained in this process or saved with them.
        device: Where inference runs.
    """

    config: VAEConfig
    network: MapVAE
    threshold: float | None = None
    history: TrainingHistory | None = None
    device: str = "cpu"

    def loss_map(self, grid: OccupancyGrid, progress: Progress | None = None) -> NDArray:
        """``(H, W)`` float32 per-cell loss averaged over the scored patches covering it.

        Each batch of patches is reconstructed from its posterior mean (no sampling, so it
        is deterministic) and its per-cell losses are scattered into the map with one
        ``index_add_`` over flat cell indices: the fold of overlapping patches, done
        without a loop over cells or patches.
        """
        n = self.config.patch_size
        origins = scored_origins(grid, self.config)
        values = remap_cells(grid)
        h, w = grid.shape
        # Flat index of every cell of a patch relative to its origin, (N * N,).
        offsets = (np.arange(n)[:, None] * w + np.arange(n)[None, :]).ravel()
        total = torch.zeros(h * w, dtype=torch.float64)
        device = torch.device(self.device)
        batch = self.config.batch_size
        self.network.eval()
        with torch_session(self.config.seed, self.config.threads, device), torch.no_grad():
            for start in range(0, len(origins), batch):
                chunk = origins[start : start + batch]
                x = torch.from_numpy(gather_patches(values, chunk, n)).to(device)[:, None]
                recon, _, _ = self.network(x)
                err = cell_losses(recon, x).reshape(len(chunk), -1).cpu().double()
                index = torch.from_numpy((chunk[:, 0] * w + chunk[:, 1])[:, None] + offsets)
                total.index_add_(0, index.ravel(), err.ravel())
                if progress is not None:
                    progress(min(start + batch, len(origins)), len(origins))
        cover = coverage(grid.shape, origins, n)
        loss = np.where(cover > 0, total.numpy().reshape(h, w) / np.maximum(cover, 1), 0.0)
        return loss.astype(np.float32)

    def calibrated(self, clean: OccupancyGrid, percentile: float | None = None) -> MapQualityModel:
        """A copy whose tau_L is the ``percentile`` of the loss over a clean map's known cells."""
        pct = self.config.threshold_percentile if percentile is None else percentile
        loss = self.loss_map(clean)
        return dataclasses.replace(self, threshold=percentile_threshold(loss, ~clean.unknown, pct))

    def with_threshold(self, threshold: float) -> MapQualityModel:
        """A copy with a given tau_L."""
        if not (math.isfinite(threshold) and threshold >= 0.0):
            raise InputError(f"must be a loss >= 0, got {threshold!r}", field="threshold")
        return dataclasses.replace(self, threshold=float(threshold))

    def assess(self, grid: OccupancyGrid, progress: Progress | None = None) -> MapAssessment:
        """Loss map and flagged cells of ``grid`` (the model must have a threshold)."""
        if self.threshold is None:
            raise InputError(
                "the model has no threshold tau_L",
                field="threshold",
                hint="calibrate it on a clean map or give one",
            )
        loss = self.loss_map(grid, progress)
        n_patches = len(scored_origins(grid, self.config))
        return MapAssessment(loss, loss > self.threshold, self.threshold, n_patches)

    def save(self, path: str | Path) -> Path:
        """Write the weights, configuration, threshold and history to one checkpoint."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        history = None if self.history is None else dataclasses.asdict(self.history)
        state = {k: v.detach().cpu() for k, v in self.network.state_dict().items()}
        torch.save(
            {
                "format": CHECKPOINT_FORMAT,
                "version": CHECKPOINT_VERSION,
                "config": dataclasses.asdict(self.config),
                "threshold": self.threshold,
                "history": history,
                "state_dict": state,
            },
            path,
        )
        return path


def coverage(shape: tuple[int, int], origins: NDArray[np.int64], size: int) -> NDArray[np.int64]:
    """``(H, W)`` number of ``size`` patches at ``(P, 2)`` origins that cover each cell.

    A 2-D difference array (+1/-1 at the four corners of each patch) and two cumulative
    sums: O(P + H W).
    """
    marks = np.zeros((shape[0] + 1, shape[1] + 1), np.int64)
    r, c = origins[:, 0], origins[:, 1]
    np.add.at(marks, (r, c), 1)
    np.add.at(marks, (r, c + size), -1)
    np.add.at(marks, (r + size, c), -1)
    np.add.at(marks, (r + size, c + size), 1)
    return marks.cumsum(axis=0).cumsum(axis=1)[:-1, :-1]


def train_vae(
    grids: OccupancyGrid | Sequence[OccupancyGrid],
    config: VAEConfig | None = None,
    device: str = "cpu",
    progress: Progress | None = None,
) -> MapQualityModel:
    """Train the VAE on the filtered patches of one or more clean maps.

    A seeded ``val_fraction`` of the patches is held out; training minimises the negative
    ELBO (summed per-patch cross-entropy plus ``beta`` x KL) with Adam, and stops after
    ``patience`` epochs without a better validation loss, keeping the best weights. With
    ``config.augment`` each batch is seen in a random symmetry of the square and the
    validation loss is the mean over all 8 symmetries of the held-out patches.

    Args:
        grids: The training map(s).
        config: Patches, network and schedule; the defaults are the source study's.
        device: torch device, ``"cpu"`` by default.
        progress: ``progress(epoch, config.epochs)`` after each epoch.

    Returns:
        The trained model without a threshold (see :meth:`MapQualityModel.calibrated`).

    Raises:
        InputError: A map smaller than one patch, or no patch passing the filter.
    """
    config = config or VAEConfig()
    grids = [grids] if isinstance(grids, OccupancyGrid) else list(grids)
    n = config.patch_size
    patches = np.concatenate(
        [gather_patches(remap_cells(g), training_origins(g, config), n) for g in grids]
    )
    dev = torch.device(device)
    with torch_session(config.seed, config.threads, dev):
        generator = torch.Generator(device=dev).manual_seed(config.seed)
        data = torch.from_numpy(patches)[:, None].to(dev)
        order = torch.randperm(len(data), generator=generator, device=dev)
        n_val = max(1, round(config.val_fraction * len(data)))
        val, train = data[order[:n_val]], data[order[n_val:]]
        if config.augment:
            val = torch.cat([symmetry(val, k) for k in range(SYMMETRIES)])
        network = MapVAE(n, config.latent_dim, config.channels).to(dev)
        optimiser = torch.optim.Adam(network.parameters(), lr=config.learning_rate)
        best = (math.inf, -1, copy.deepcopy(network.state_dict()))
        train_curve: list[float] = []
        val_curve: list[float] = []
        for epoch in range(config.epochs):
            network.train()
            total = 0.0
            for idx in torch.randperm(len(train), generator=generator, device=dev).split(
                config.batch_size
            ):
                x = train[idx]
                if config.augment:
                    k = torch.randint(SYMMETRIES, (1,), generator=generator, device=dev)
                    x = symmetry(x, int(k))
                noise = torch.randn((len(idx), config.latent_dim), generator=generator, device=dev)
                loss = _negative_elbo(network, x, config.beta, noise).mean()
                optimiser.zero_grad()
                loss.backward()
                optimiser.step()
                total += loss.item() * len(idx)
            train_curve.append(total / len(train))
            network.eval()
            with torch.no_grad():
                val_sum = sum(
                    _negative_elbo(network, x, config.beta).sum().item()
                    for x in val.split(config.batch_size)
                )
            val_curve.append(val_sum / len(val))
            if progress is not None:
                progress(epoch + 1, config.epochs)
            if val_curve[-1] < best[0]:
                best = (val_curve[-1], epoch, copy.deepcopy(network.state_dict()))
            elif epoch - best[1] >= config.patience:
                break
        network.load_state_dict(best[2])
    network.eval()
    history = TrainingHistory(tuple(train_curve), tuple(val_curve), best[1], len(patches))
    return MapQualityModel(config, network, None, history, device)


def _negative_elbo(
    network: MapVAE, x: torch.Tensor, beta: float, noise: torch.Tensor | None = None
) -> torch.Tensor:
    """``(B,)`` per-patch summed cell loss plus ``beta`` x KL(q(z|x) || N(0, I)).

    ``noise`` samples the posterior (training); ``None`` uses its mean (validation).
    """
    recon, mean, log_var = network(x, noise)
    rec = cell_losses(recon, x).flatten(1).sum(1)
    kl = 0.5 * (mean.pow(2) + log_var.exp() - 1.0 - log_var).sum(1)
    return rec + beta * kl


def load_model(
    path: str | Path,
    patch_size: int | None = None,
    device: str = "cpu",
    threads: int | None = None,
) -> MapQualityModel:
    """Read a checkpoint written by :meth:`MapQualityModel.save`.

    Args:
        path: The checkpoint file.
        patch_size: The N the caller expects; a model trained with another N is refused.
        device: Where to put the network.
        threads: torch CPU threads for inference; ``None`` keeps the trained value.

    Raises:
        InputError: Missing, unreadable or foreign file, or a patch-size mismatch.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError("model file not found", source=path, hint="train one with --train")
    try:
        doc = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a damaged file
        raise InputError(
            f"cannot read the model file ({type(exc).__name__})",
            source=path,
            hint="the file is damaged or not a map-quality model; train a new one",
        ) from None
    if not isinstance(doc, dict) or doc.get("format") != CHECKPOINT_FORMAT:
        raise InputError(
            "not a map-quality model checkpoint",
            source=path,
            field="format",
            hint="give a file written by testbed map-quality --train",
        )
    if doc.get("version") != CHECKPOINT_VERSION:
        raise InputError(
            f"checkpoint version {doc.get('version')!r} is not {CHECKPOINT_VERSION}",
            source=path,
            field="version",
            hint="retrain the model",
        )
    try:
        config = VAEConfig(**doc["config"])
        if threads is not None:
            config = dataclasses.replace(config, threads=threads)
    except (TypeError, KeyError) as exc:
        raise InputError(f"bad configuration: {exc}", source=path, field="config") from None
    except InputError as exc:
        raise exc.within(path) from None
    if patch_size is not None and config.patch_size != patch_size:
        raise InputError(
            f"the model was trained on {config.patch_size} x {config.patch_size} patches, "
            f"not {patch_size} x {patch_size}",
            source=path,
            field="config.patch_size",
            hint=f"use patch size {config.patch_size} or train a new model",
        )
    network = MapVAE(config.patch_size, config.latent_dim, config.channels)
    try:
        network.load_state_dict(doc["state_dict"])
    except (RuntimeError, KeyError) as exc:
        raise InputError(
            f"weights do not match the configuration: {str(exc).splitlines()[0]}",
            source=path,
            field="state_dict",
            hint="the file is damaged; train a new model",
        ) from None
    network.to(torch.device(device)).eval()
    history = None if doc.get("history") is None else _history_from_dict(doc["history"])
    threshold = doc.get("threshold")
    return MapQualityModel(
        config, network, None if threshold is None else float(threshold), history, device
    )


def _history_from_dict(values: dict[str, Any]) -> TrainingHistory:
    return TrainingHistory(
        tuple(values["train_loss"]),
        tuple(values["val_loss"]),
        int(values["best_epoch"]),
        int(values["patches"]),
    )


# --- The quantitative benchmark: injected defects, per-cell scores, baselines -------------

METHODS = ("vae_loss", "local_occupied", "local_corners")


@dataclass(frozen=True)
class ScoreRow:
    """One line of ``scores.csv``: one method on one defect of one map."""

    map: str
    defect: str
    method: str
    auroc: float
    average_precision: float
    iou: float
    held_out: bool


@dataclass(frozen=True, eq=False)
class BenchCase:
    """Everything about one damaged map, for its scores and its figure.

    Args:
        map: Name of the clean map.
        held_out: False for the training map.
        damaged: The map with its injected defect and ground truth.
        scores: ``(H, W)`` score map per method of :data:`METHODS`.
        flags: ``(H, W)`` flagged cells per method.
        rows: The per-method scores.
        clean_metrics: Filatov metrics of the clean map.
        metrics: Filatov metrics of the damaged map.
    """

    map: str
    held_out: bool
    damaged: DefectedMap
    scores: dict[str, NDArray[np.float32]]
    flags: dict[str, NDArray[np.bool_]]
    rows: tuple[ScoreRow, ...]
    clean_metrics: FilatovMetrics
    metrics: FilatovMetrics


def baseline_scores(grid: OccupancyGrid, window_cells: int) -> dict[str, NDArray[np.float32]]:
    """The two local baselines of a map, keyed like :data:`METHODS`."""
    return {
        "local_occupied": local_occupied_proportion(grid, window_cells).astype(np.float32),
        "local_corners": local_corner_density(grid, window_cells).astype(np.float32),
    }


def bench_cases(
    model: MapQualityModel,
    train: tuple[str, OccupancyGrid],
    tests: Sequence[tuple[str, OccupancyGrid]],
    defect_config: DefectConfig | None = None,
    seed: int = 0,
    defects: Sequence[str] = DEFECTS,
) -> Iterator[BenchCase]:
    """Score the VAE and the baselines on every defect of every map, one case at a time.

    A generator, so that a caller can write each case's figure and drop its arrays.
    Thresholds: tau_L is the model's (calibrate it on the clean training map); each
    baseline gets its own threshold at the same percentile of its score on the clean
    training map, so the IoUs compare like with like.

    Args:
        model: A calibrated model.
        train: ``(name, grid)`` of the training map; it is scored too (``held_out`` false).
        tests: ``(name, grid)`` of the held-out maps.
        defect_config: Sizes and strengths of the defects.
        seed: Seeds the injections; each map (by position) and defect gets its own stream.
        defects: Which defects to inject.

    Yields:
        One :class:`BenchCase` per map and defect, maps in order (training map first).
    """
    if model.threshold is None:
        raise InputError(
            "the model has no threshold tau_L", field="threshold", hint="calibrate it first"
        )
    for defect in defects:
        if defect not in DEFECTS:
            raise InputError(
                f"unknown defect {defect!r}",
                field="defects",
                hint=f"use some of {', '.join(DEFECTS)}",
            )
    n = model.config.patch_size
    pct = model.config.threshold_percentile
    train_grid = train[1]
    thresholds = {
        "vae_loss": model.threshold,
        **{
            name: percentile_threshold(score, ~train_grid.unknown, pct)
            for name, score in baseline_scores(train_grid, n).items()
        },
    }
    maps = [(train[0], train_grid, False), *((name, g, True) for name, g in tests)]
    for i, (name, clean, held_out) in enumerate(maps):
        clean_metrics = filatov_metrics(clean)
        for defect in defects:
            # One stream per (seed, map, defect): a case does not depend on the others run.
            rng = np.random.default_rng([seed, i, DEFECTS.index(defect)])
            damaged = inject_defect(clean, defect, rng, defect_config)
            scores = {"vae_loss": model.loss_map(damaged.grid), **baseline_scores(damaged.grid, n)}
            flags = {k: s > thresholds[k] for k, s in scores.items()}
            domain = evaluation_domain(clean, damaged.grid)
            rows = []
            for method, score in scores.items():  # a loop over the three methods
                c = score_cells(score, damaged.mask, domain, flags[method])
                rows.append(
                    ScoreRow(name, defect, method, c.auroc, c.average_precision, c.iou, held_out)
                )
            yield BenchCase(
                name,
                held_out,
                damaged,
                scores,
                flags,
                tuple(rows),
                clean_metrics,
                filatov_metrics(damaged.grid),
            )
