"""A mapping-defect detector learned on corrupted copies of training maps.

What a registration mistake or a missed loop closure does to an occupancy grid is not an
odd-looking patch (the VAE's cue) but a pattern over metres: the later part of the
trajectory is rigidly moved, so its walls appear shifted, doubled or frayed where they
meet the earlier part, and its beams clear fans of free cells through and beyond the
clean walls. Most of a defect's cells (70-80 % on the shared logs) are such unknown ->
free cells, locally ordinary corridor; only the wider context says they are wrong.

The detector is a small fully convolutional network that maps a grid to a per-cell
defect logit. It is trained self-supervised on the training maps only (one or several
logs of other places than the test maps): each training log's poses are corrupted by the
same generators as the benchmark's defects (:func:`quality.maps.build.corrupt_poses`) at
many seeds, each corrupted map is rebuilt on the clean map's frame, and the target is its
defect mask (cells that differ from the clean map). No test map is seen. The network is

* a full-resolution stage: two 3 x 3 convolutions (cell-level texture: doubled and frayed
  walls, speckle);
* a context stage at half resolution: 2 x 2 average pooling and five 3 x 3 convolutions
  dilated 1, 2, 4, 8, 16, a receptive field of about 130 cells (6.5 m at 0.05 m), enough
  to see a wall and the free fan 0.3-1 m beyond it;
* a head on both (the context upsampled): a 3 x 3 convolution and a 1 x 1 to the logit.

Inputs are the one-hot cell classes (free, occupied, unknown); training takes random
crops in a random one of the 8 symmetries of the square and minimises the binary
cross-entropy over the evaluation domain (cells known in the clean or the damaged map).
Scoring runs the whole map at once. Training and scoring run inside
:func:`~quality.maps.vae_net.torch_session` (seeded, one CPU thread, deterministic kernels):
the same seed gives the same detector and the same score map.

Frames: grids follow :class:`~worlds.grid.OccupancyGrid` (row 0 at the bottom); the score
is map-shaped. torch is imported here, in :mod:`quality.maps.vae_net` and in
:mod:`quality.maps.vae` only.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import torch
from numpy.typing import NDArray
from pydantic import Field
from torch import nn

from quality.maps.checkpoints import checkpoint_config, load_weights, read_checkpoint
from quality.maps.defects import window_sums
from quality.maps.observability import kind_prior_rates, kind_prior_score, kind_rates_array
from quality.maps.regions import RegionConfig, flag_regions
from quality.maps.vae import MapAssessment, per_map_threshold
from quality.maps.vae_net import SYMMETRIES, symmetry, torch_session
from worlds.config import Count, Integer, PositiveFloat, Probability, stage
from worlds.errors import InputError
from worlds.grid import OccupancyGrid

CHECKPOINT_FORMAT = "map-defect-detector"
CHECKPOINT_VERSION = 1
# Input channels: one-hot free, occupied, unknown.
N_INPUTS = 3
# k of the detector's per-map threshold, median + k MAD of its score over the map's
# occupied cells (:func:`~quality.maps.vae.per_map_threshold`): picked on the mapping
# defects of the tuning log (ACES), not on a test map: of -1, -0.5, 0, ..., 3, k = -1 had
# the best region precision at recall 0.8 and then the best IoU there, both for a detector
# trained on Intel alone and for one trained on Intel, Acapulco, Edmonton and the Infinite
# Corridor (it flags 12-15 % of ACES's known cells, the defects cover 6-14 %). The
# occupied cells are mostly ordinary walls the detector scores low, so the threshold
# sits a little below their median logit.
PER_MAP_K = -1.0
# Row ``i`` is the one-hot input of class code ``i`` (:func:`cell_classes`).
ONE_HOT = np.eye(N_INPUTS, dtype=np.float32)
# Dilations of the context stage (at half resolution).
DILATIONS = (1, 2, 4, 8, 16)

Progress = Callable[[int, int], None]


@stage("detector")
class DetectorConfig:
    """Network and training of the mapping-defect detector.

    Args:
        channels: Feature channels of every convolution.
        steps: Optimiser steps (one batch of crops each).
        batch_size: Crops per step.
        crop_cells: Side of a training crop (cells); a multiple of 2.
        min_known: A crop needs at least this fraction of cells in the evaluation domain.
        learning_rate: Adam step size.
        seed: Seeds the weights, the crops and their symmetries.
    """

    channels: Count = 16
    steps: Count = 500
    batch_size: Count = 16
    crop_cells: Annotated[int, Field(ge=32, multiple_of=2)] = 160
    min_known: Probability = 0.2
    learning_rate: PositiveFloat = 3e-3
    seed: Integer = 0


@dataclass(frozen=True, eq=False)
class DefectExample:
    """One training map: a damaged grid and its defect mask.

    Args:
        grid: The map rebuilt from corrupted poses.
        mask: ``(H, W)`` bool cells that differ from the clean map.
        domain: ``(H, W)`` bool cells known in the clean or the damaged map (the loss
            counts these).
    """

    grid: OccupancyGrid
    mask: NDArray[np.bool_]
    domain: NDArray[np.bool_]


class DefectNet(nn.Module):
    """Fully convolutional ``(B, 3, H, W)`` one-hot cells -> ``(B, 1, H, W)`` defect logits.

    See the module doc for the stages. Any ``H, W`` works (odd sizes are padded by one
    cell for the pooling and cropped back).
    """

    def __init__(self, channels: int) -> None:
        super().__init__()
        c = channels
        self.full = nn.Sequential(
            nn.Conv2d(N_INPUTS, c, 3, padding=1),
            nn.ReLU(),
            nn.Conv2d(c, c, 3, padding=1),
            nn.ReLU(),
        )
        context: list[nn.Module] = [nn.AvgPool2d(2)]
        for d in DILATIONS:
            context += [nn.Conv2d(c, c, 3, padding=d, dilation=d), nn.ReLU()]
        self.context = nn.Sequential(*context)
        self.head = nn.Sequential(nn.Conv2d(2 * c, c, 3, padding=1), nn.ReLU(), nn.Conv2d(c, 1, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, w = x.shape[-2:]
        x = nn.functional.pad(x, (0, w % 2, 0, h % 2))
        fine = self.full(x)
        coarse = nn.functional.interpolate(self.context(fine), scale_factor=2, mode="nearest")
        return self.head(torch.cat([fine, coarse], 1))[..., :h, :w]


def cell_classes(grid: OccupancyGrid) -> NDArray[np.uint8]:
    """``(H, W)`` uint8 class code of every cell: 0 free, 1 occupied, 2 unknown."""
    return np.where(grid.free, 0, np.where(grid.occupied, 1, 2)).astype(np.uint8)


def detector_input(grid: OccupancyGrid) -> NDArray[np.float32]:
    """``(3, H, W)`` float32 one-hot cell classes: free, occupied, unknown."""
    return np.ascontiguousarray(ONE_HOT[cell_classes(grid)].transpose(2, 0, 1))


@dataclass(frozen=True, eq=False)
class DefectDetector:
    """A trained detector.

    Args:
        config: How it was trained.
        network: The network, in eval mode.
        train_loss: Mean loss of each tenth of the training steps.
        device: Where scoring runs.
        kind_rates: The kind prior of the same training maps
            (:func:`~quality.maps.observability.kind_prior_rates`): the baseline the
            network has to beat; ``None`` for a checkpoint saved without one.
    """

    config: DetectorConfig
    network: DefectNet
    train_loss: tuple[float, ...] = ()
    device: str = "cpu"
    kind_rates: NDArray[np.float64] | None = None

    def score_map(self, grid: OccupancyGrid) -> NDArray[np.float32]:
        """``(H, W)`` float32 defect logit of every cell (larger = more suspicious)."""
        device = torch.device(self.device)
        x = torch.from_numpy(detector_input(grid))[None].to(device)
        self.network.eval()
        with torch_session(self.config.seed, device), torch.no_grad():
            return self.network(x)[0, 0].cpu().numpy().astype(np.float32)

    def kind_prior(self, grid: OccupancyGrid) -> NDArray[np.float32] | None:
        """``(H, W)`` kind prior of the training maps on ``grid`` (``None`` without one)."""
        return None if self.kind_rates is None else kind_prior_score(grid, self.kind_rates)

    def assess(
        self,
        grid: OccupancyGrid,
        per_map_k: float = PER_MAP_K,
        regions: RegionConfig | None = None,
    ) -> MapAssessment:
        """Score map, flagged cells and ranked regions of ``grid``.

        The threshold is the per-map rule (:func:`~quality.maps.vae.per_map_threshold`,
        ``median + k MAD`` of the score over the map's occupied cells, k = ``per_map_k``):
        no labels. Only known cells are flagged: the network's logit is high over the
        unexplored sea around a map (never a defect cell of the training masks there, but
        never counted either), and nobody can check an unknown cell.

        Raises:
            InputError: A map without occupied cells.
        """
        score = self.score_map(grid)
        threshold = per_map_threshold(score, grid, per_map_k)
        flags = (score > threshold) & ~grid.unknown
        found, _ = flag_regions(score, flags, threshold, regions)
        return MapAssessment(score, flags, float(threshold), 0, tuple(found))

    def save(self, path: str | Path) -> Path:
        """Write the weights, configuration and training curve to one checkpoint."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        torch.save(
            {
                "format": CHECKPOINT_FORMAT,
                "version": CHECKPOINT_VERSION,
                "config": dataclasses.asdict(self.config),
                "train_loss": list(self.train_loss),
                "kind_rates": None if self.kind_rates is None else self.kind_rates.tolist(),
                "state_dict": {k: v.detach().cpu() for k, v in self.network.state_dict().items()},
            },
            path,
        )
        return path


def train_detector(
    examples: Sequence[DefectExample],
    config: DetectorConfig | None = None,
    device: str = "cpu",
    progress: Progress | None = None,
) -> DefectDetector:
    """Train the detector on damaged maps and their masks (see the module doc).

    Args:
        examples: The corrupted training maps.
        config: Network and schedule.
        device: torch device.
        progress: ``progress(step, config.steps)`` every tenth of the steps.

    Returns:
        The trained detector.

    Raises:
        InputError: No example, a map smaller than a crop, or no crop with enough known
            cells.
    """
    config = config or DetectorConfig()
    if not examples:
        raise InputError("no damaged maps to train the detector on", field="examples")
    s = config.crop_cells
    rng = np.random.default_rng(config.seed)
    origins = [_crop_origins(e, config) for e in examples]
    usable = [i for i, o in enumerate(origins) if len(o)]
    if not usable:
        raise InputError(
            f"no {s} x {s} crop of the training maps has {config.min_known:.0%} known cells",
            field="detector.crop_cells",
            hint="train on larger maps or use a smaller crop_cells",
        )
    # One byte per cell and map (class code, target, loss weight); a crop is expanded to
    # float32 when drawn, so large training maps fit in memory.
    codes = [cell_classes(e.grid) for e in examples]
    targets = [np.stack([e.mask, e.domain]) for e in examples]
    dev = torch.device(device)
    with torch_session(config.seed, dev):
        network = DefectNet(config.channels).to(dev)
        optimiser = torch.optim.Adam(network.parameters(), lr=config.learning_rate)
        network.train()
        losses: list[float] = []
        tenth = max(config.steps // 10, 1)
        for step in range(config.steps):
            which = rng.choice(usable, size=config.batch_size)
            picks = [origins[i][rng.integers(len(origins[i]))] for i in which]
            crops = list(zip(which, picks, strict=True))
            x = ONE_HOT[np.stack([codes[i][r : r + s, c : c + s] for i, (r, c) in crops])]
            x = np.ascontiguousarray(x.transpose(0, 3, 1, 2))
            y = np.stack([targets[i][:, r : r + s, c : c + s] for i, (r, c) in crops])
            y = y.astype(np.float32)
            k = int(rng.integers(SYMMETRIES))
            xt = symmetry(torch.from_numpy(x), k).to(dev)
            yt = symmetry(torch.from_numpy(y), k).to(dev)
            target, weight = yt[:, :1], yt[:, 1:]
            loss = (
                nn.functional.binary_cross_entropy_with_logits(
                    network(xt), target, reduction="none"
                )
                * weight
            ).sum() / weight.sum().clamp(min=1.0)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            losses.append(loss.item())
            if progress is not None and ((step + 1) % tenth == 0 or step + 1 == config.steps):
                progress(step + 1, config.steps)
    network.eval()
    curve = tuple(float(np.mean(c)) for c in np.array_split(losses, min(10, len(losses))))
    rates = kind_prior_rates((e.grid, e.mask, e.domain) for e in examples)
    return DefectDetector(config, network, curve, device, rates)


def load_detector(path: str | Path, device: str = "cpu") -> DefectDetector:
    """Load a detector saved by :meth:`DefectDetector.save`.

    Raises:
        InputError: A missing or unreadable file, another format or version, or weights
            that do not match the configuration.
    """
    path = Path(path)
    doc = read_checkpoint(path, CHECKPOINT_FORMAT, CHECKPOINT_VERSION, "detector", "detector")
    config = checkpoint_config(DetectorConfig, doc, path)
    network = load_weights(DefectNet(config.channels), doc, path, "detector", device)
    rates = doc.get("kind_rates")
    if rates is not None:
        try:
            rates = kind_rates_array(rates)
        except InputError as exc:
            raise exc.within(path) from None
    return DefectDetector(config, network, tuple(doc.get("train_loss", ())), device, rates)


def _crop_origins(example: DefectExample, config: DetectorConfig) -> NDArray[np.int64]:
    """``(P, 2)`` lower-left corners, every quarter crop, of crops with enough known cells."""
    s = config.crop_cells
    h, w = example.mask.shape
    if h < s or w < s:
        return np.zeros((0, 2), np.int64)
    step = max(s // 4, 1)
    rows = np.union1d(np.arange(0, h - s + 1, step), [h - s])
    cols = np.union1d(np.arange(0, w - s + 1, step), [w - s])
    r, c = (a.ravel() for a in np.meshgrid(rows, cols, indexing="ij"))
    known = window_sums(example.domain, r, c, s) / s**2
    keep = known >= config.min_known
    return np.stack([r[keep], c[keep]], axis=1)
