"""What a map's cells usually look like up close: the reference of the scene-normalised score.

The VAE's per-cell loss is high wherever a map is hard to predict, and every wall edge is
(the exact cell a wall starts in is uncertain), so raw loss lights up ordinary walls. The
scene-normalised score compares the VAE with a simpler model of the same cell, as CorAl
compares the joint entropy of two scans with their separate entropies: a cell is
suspicious when the VAE, which sees a 28-cell patch, finds it much less likely than a
model that sees only its 3 x 3 neighbourhood.

The reference is a context model fitted on the training map (counts with add-one
smoothing): the probability of a cell's class (free, occupied, unknown) given how many
of its 8 neighbours are occupied and how many unknown (45 contexts). Its loss
``-log p_ref(class | context)`` is as high on a wall edge as the VAE's, so the log
likelihood ratio

    score = L_VAE - L_ref = log p_ref(class | context) - log p_VAE(class | patch)

is about zero on ordinary structure and large where the cell is locally plausible but
wrong in its wider context: a second wall beside a wall, a wall across a corridor.

Cells beyond the map's border count as unknown neighbours. Pure numpy/scipy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from worlds.grid import OccupancyGrid

# Cell classes, in the order of :data:`quality.maps.vae_net.CLASSES`.
N_CLASSES = 3
# Occupied and unknown neighbour counts (0..8 each): 9 x 9 slots, 45 of them possible.
N_CONTEXTS = 81
NEIGHBOURS = np.array([[1, 1, 1], [1, 0, 1], [1, 1, 1]])


@dataclass(frozen=True)
class ContextModel:
    """``log p(class | context)`` of a cell given its 8-neighbourhood.

    Args:
        log_prob: ``(N_CONTEXTS, 3)`` log-probabilities; context ``9 * occupied + unknown``
            neighbours, classes free, occupied, unknown.
    """

    log_prob: NDArray[np.float64]

    def loss(self, grid: OccupancyGrid) -> NDArray[np.float32]:
        """``(H, W)`` float32 ``-log p_ref`` of each cell's class given its neighbours."""
        return (-self.log_prob[contexts(grid), classes(grid)]).astype(np.float32)


def classes(grid: OccupancyGrid) -> NDArray[np.int64]:
    """``(H, W)`` class index of each cell: free 0, occupied 1, unknown 2."""
    return grid.occupied.astype(np.int64) + 2 * grid.unknown.astype(np.int64)


def contexts(grid: OccupancyGrid) -> NDArray[np.int64]:
    """``(H, W)`` context index ``9 * occupied + unknown`` of each cell's 8 neighbours."""
    occupied = ndimage.convolve(grid.occupied.astype(np.int64), NEIGHBOURS, mode="constant")
    unknown = ndimage.convolve(grid.unknown.astype(np.int64), NEIGHBOURS, mode="constant", cval=1)
    return 9 * occupied + unknown


def fit_context_model(grids: OccupancyGrid | list[OccupancyGrid]) -> ContextModel:
    """Count classes per context over the cells of the training map(s), add-one smoothed."""
    grids = [grids] if isinstance(grids, OccupancyGrid) else grids
    counts = np.ones((N_CONTEXTS, N_CLASSES))
    for g in grids:  # a loop over the one or few training maps
        np.add.at(counts, (contexts(g).ravel(), classes(g).ravel()), 1.0)
    log_prob = np.log(counts / counts.sum(axis=1, keepdims=True))
    return ContextModel(log_prob)


def robust_threshold(score: NDArray[np.floating], domain: NDArray[np.bool_], k: float) -> float:
    """``median + k * 1.4826 * MAD`` of ``score`` over ``domain``: a per-map threshold.

    The median and the median absolute deviation (scaled to a Gaussian's sigma) describe
    the bulk of the map's cells, ordinary structure; a defect is a tail the bulk does not
    move. No labels, no clean map: it is computed on the map being assessed.
    """
    values = np.asarray(score, float)[domain]
    median = float(np.median(values))
    mad = float(np.median(np.abs(values - median)))
    return median + k * 1.4826 * mad
