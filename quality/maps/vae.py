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
   over the known cells of a clean map, or set per map by a rule that needs no labels
   (:func:`~quality.maps.context.robust_threshold`, ``median + k MAD`` of the map's
   occupied cells).
6. Group the flagged cells into regions ranked by score (:mod:`quality.maps.regions`).

The scene-normalised score (:meth:`MapQualityModel.normalised_map`) is the log likelihood
ratio of a 3 x 3 context model fitted on the training map against the VAE
(:mod:`quality.maps.context`): ordinary wall edges, which both find hard, score about zero.

The decoder gives each cell a distribution over its three classes (free, occupied,
unknown) and the per-cell loss is the negative log-likelihood of the cell's class. A
regression on the remapped values would be ill-posed here: a reconstruction blurred
between free (0) and unknown (1) passes through the occupied value (0.25), so every ragged
frontier cost as much as a missed or invented wall, and on maps with much unexplored
border (Intel) frontier cells outranked the doubled and thickened walls.

The cells, patches and network are in :mod:`quality.maps.vae_net`; torch is imported there and
here only. Training and inference run inside :func:`~quality.maps.vae_net.torch_session`,
which seeds torch, pins the thread count and turns on deterministic algorithms, then
restores all three: the same seed gives the same model and the same loss map.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from quality.maps.checkpoints import checkpoint_config, load_weights, read_checkpoint
from quality.maps.context import ContextModel, fit_context_model, robust_threshold
from quality.maps.defects import percentile_threshold
from quality.maps.regions import Region, RegionConfig, flag_regions
from quality.maps.vae_net import (
    SYMMETRIES,
    MapVAE,
    VAEConfig,
    cell_losses,
    coverage,
    gather_patches,
    remap_cells,
    scored_origins,
    symmetry,
    torch_session,
    training_origins,
)
from worlds.errors import InputError
from worlds.grid import OccupancyGrid

CHECKPOINT_FORMAT = "map-quality-vae"
CHECKPOINT_VERSION = 2

# Progress callback: ``progress(done, total)`` after each epoch or inference batch.
Progress = Callable[[int, int], None]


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
        regions: The flagged cells grouped into regions, best first
            (:func:`quality.maps.regions.flag_regions` of the loss).
    """

    loss: NDArray[np.float32]
    flags: NDArray[np.bool_]
    threshold: float
    patches: int
    regions: tuple[Region, ...] = ()


@dataclass(frozen=True, eq=False)
class MapQualityModel:
    """A trained VAE with its configuration and (once calibrated) its threshold tau_L.

    Args:
        config: How it was trained (the patch size is checked on load).
        network: The VAE, in eval mode.
        threshold: tau_L, or ``None`` before calibration.
        history: Training losses, if it was trained in this process or saved with them.
        device: Where inference runs.
        reference: The 3 x 3 context model of the clean map it was calibrated on (the
            reference of :meth:`normalised_map`), or ``None`` before calibration.
    """

    config: VAEConfig
    network: MapVAE
    threshold: float | None = None
    history: TrainingHistory | None = None
    device: str = "cpu"
    reference: ContextModel | None = None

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
        with torch_session(self.config.seed, device), torch.no_grad():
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

    def normalised_map(
        self, grid: OccupancyGrid, loss: NDArray[np.float32] | None = None
    ) -> NDArray[np.float32]:
        """``(H, W)`` float32 scene-normalised score ``L - L_ref`` (:mod:`quality.maps.context`).

        Args:
            grid: The map.
            loss: Its :meth:`loss_map`, if already computed.

        Raises:
            InputError: The model has no reference (calibrate it on a clean map).
        """
        if self.reference is None:
            raise InputError(
                "the model has no reference context model",
                field="reference",
                hint="calibrate it on a clean map (the training map)",
            )
        loss = self.loss_map(grid) if loss is None else loss
        return (np.asarray(loss, np.float64) - self.reference.loss(grid)).astype(np.float32)

    def calibrated(self, clean: OccupancyGrid, percentile: float | None = None) -> MapQualityModel:
        """A copy whose tau_L is the ``percentile`` of the loss over a clean map's known
        cells, with the context model of that map as its reference."""
        pct = self.config.threshold_percentile if percentile is None else percentile
        loss = self.loss_map(clean)
        return dataclasses.replace(
            self,
            threshold=percentile_threshold(loss, ~clean.unknown, pct),
            reference=fit_context_model(clean),
        )

    def with_threshold(self, threshold: float) -> MapQualityModel:
        """A copy with a given tau_L."""
        if not (math.isfinite(threshold) and threshold >= 0.0):
            raise InputError(f"must be a loss >= 0, got {threshold!r}", field="threshold")
        return dataclasses.replace(self, threshold=float(threshold))

    def assess(
        self,
        grid: OccupancyGrid,
        progress: Progress | None = None,
        per_map_k: float | None = None,
        regions: RegionConfig | None = None,
    ) -> MapAssessment:
        """Loss map, flagged cells and their regions of ``grid``.

        Args:
            grid: The map.
            progress: ``progress(done, total)`` patches.
            per_map_k: Set tau_L on this map by :func:`~quality.maps.context.robust_threshold`
                (``median + k MAD`` of the loss of its occupied cells) instead of using the
                model's threshold.
            regions: How flagged cells are grouped.

        Raises:
            InputError: No threshold (neither the model's nor ``per_map_k``), or a map
                without occupied cells for the per-map rule.
        """
        if self.threshold is None and per_map_k is None:
            raise InputError(
                "the model has no threshold tau_L",
                field="threshold",
                hint="calibrate it on a clean map, give one, or use the per-map rule",
            )
        loss = self.loss_map(grid, progress)
        threshold = (
            self.threshold if per_map_k is None else per_map_threshold(loss, grid, per_map_k)
        )
        n_patches = len(scored_origins(grid, self.config))
        flags = loss > threshold
        found, _ = flag_regions(loss, flags, threshold, regions)
        return MapAssessment(loss, flags, float(threshold), n_patches, tuple(found))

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
                "reference": None
                if self.reference is None
                else torch.from_numpy(self.reference.log_prob),
                "state_dict": state,
            },
            path,
        )
        return path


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
    with torch_session(config.seed, dev):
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
) -> MapQualityModel:
    """Read a checkpoint written by :meth:`MapQualityModel.save`.

    Args:
        path: The checkpoint file.
        patch_size: The N the caller expects; a model trained with another N is refused.
        device: Where to put the network.

    Raises:
        InputError: Missing, unreadable or foreign file, or a patch-size mismatch.
    """
    path = Path(path)
    doc = read_checkpoint(path, CHECKPOINT_FORMAT, CHECKPOINT_VERSION, "model", "map-quality model")
    config = checkpoint_config(VAEConfig, doc, path)
    if patch_size is not None and config.patch_size != patch_size:
        raise InputError(
            f"the model was trained on {config.patch_size} x {config.patch_size} patches, "
            f"not {patch_size} x {patch_size}",
            source=path,
            field="config.patch_size",
            hint=f"use patch size {config.patch_size} or train a new model",
        )
    network = load_weights(
        MapVAE(config.patch_size, config.latent_dim, config.channels), doc, path, "model", device
    )
    history = None if doc.get("history") is None else _history_from_dict(doc["history"])
    threshold = doc.get("threshold")
    reference = doc.get("reference")
    return MapQualityModel(
        config,
        network,
        None if threshold is None else float(threshold),
        history,
        device,
        None if reference is None else ContextModel(reference.double().numpy()),
    )


def per_map_threshold(score: NDArray[np.floating], grid: OccupancyGrid, k: float) -> float:
    """The per-map rule: ``median + k * 1.4826 * MAD`` of ``score`` over the occupied cells.

    Ordinary walls are most of a map's occupied cells and set the bulk; a defect is a tail
    that does not move the median. Needs no labels and no clean map.

    Raises:
        InputError: The map has no occupied cell.
    """
    if not grid.occupied.any():
        raise InputError(
            "the map has no occupied cell to set a per-map threshold on",
            field="map",
            hint="give a map with walls, or a fixed threshold",
        )
    return robust_threshold(score, grid.occupied, k)


def _history_from_dict(values: dict[str, Any]) -> TrainingHistory:
    return TrainingHistory(
        tuple(values["train_loss"]),
        tuple(values["val_loss"]),
        int(values["best_epoch"]),
        int(values["patches"]),
    )
