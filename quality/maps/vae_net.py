"""The map-quality VAE's parts: remapped cells, patches, the network and a torch session.

What :mod:`quality.maps.vae` trains and scores with (see it for the method): the
three-value remapping of the cells, the patch grids (every patch for the loss map, the
filtered ones for training) and how many patches cover each cell, the convolutional VAE
over ``N x N`` patches with per-cell class logits and its per-cell loss, the 8 symmetries
of the square, and :func:`torch_session`, which seeds torch, runs it on one CPU thread and
turns on deterministic kernels, then restores all three.

One thread, always: torch's CPU kernels (oneDNN convolutions in particular) split their
sums differently for different thread counts, so the same seed gave other weights and other
scores with two threads than with one (measured on the mapping-defect detector: its score
map after the same training differs in the last bits at 1 and 2 threads, and ten training
steps give other weights). A thread count that changes the numbers would break "one seed,
one result, on any machine", so it is not a setting (one thread was the default before,
and on a shared 2-core machine two threads ran up to 10 times slower than one).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Annotated

import numpy as np
import torch
from numpy.typing import NDArray
from pydantic import Field, field_validator
from torch import nn

from quality.maps.defects import window_sums
from worlds.config import (
    Count,
    Flag,
    Integer,
    PositiveFloat,
    Probability,
    Real,
    stage,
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


@stage("vae")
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
        threshold_percentile: Percentile of the clean map's per-cell loss that
            calibrates tau_L.
    """

    patch_size: Count = 28
    stride: Count = 4
    train_stride: Count = 7
    min_occupied: Probability = 0.05
    max_unknown: Probability = 0.45
    latent_dim: Count = 16
    channels: tuple[Count, Count] = (16, 32)
    beta: PositiveFloat = 1.0
    epochs: Count = 50
    batch_size: Count = 256
    learning_rate: PositiveFloat = 3e-3
    val_fraction: Annotated[Real, Field(gt=0.0, lt=1.0)] = 0.1
    patience: Count = 10
    augment: Flag = True
    seed: Integer = 0
    threshold_percentile: Annotated[Real, Field(ge=0.0, le=100.0)] = 99.0

    @field_validator("patch_size")
    @classmethod
    def _patch_multiple(cls, value: int) -> int:
        if value % PATCH_MULTIPLE:
            raise ValueError(
                f"must be a positive multiple of {PATCH_MULTIPLE} (the source study uses 28)"
            )
        return value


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
def torch_session(seed: int, device: torch.device) -> Iterator[None]:
    """Seed torch, run it on one CPU thread and force deterministic kernels; restore all on
    exit (the module doc says why one thread)."""
    threads_before = torch.get_num_threads()
    deterministic_before = torch.are_deterministic_algorithms_enabled()
    cuda = [device.index or 0] if device.type == "cuda" else []
    with torch.random.fork_rng(devices=cuda):
        torch.manual_seed(seed)
        torch.set_num_threads(1)
        torch.use_deterministic_algorithms(True, warn_only=device.type != "cpu")
        try:
            yield
        finally:
            torch.set_num_threads(threads_before)
            torch.use_deterministic_algorithms(deterministic_before)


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
