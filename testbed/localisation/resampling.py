"""Resampling: the four resamplers and KLD-sampling's sample count.

:func:`draw_indices` draws particle indices with any of ``MCLConfig.resampler``'s four;
:func:`kld_count` is the shortest prefix of a candidate set that KLD-sampling (Fox 2003)
accepts. The systematic, stratified and multinomial resamplers are filterpy 2.0's
(``filterpy.monte_carlo``), written here as one ``searchsorted`` each instead of its
Python loop over particles (which cost more than the whole sensor update): they take
their uniforms from a legacy ``RandomState`` seeded from our generator, exactly as the
filterpy functions took them from numpy's global one seeded the same way, and so return
the same indices for the same generator state (``tests/localisation/test_resampling.py``
checks it against filterpy).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from testbed.localisation.config import MCLConfig

# Added to the last weight before a cumulative-sum resampler: filterpy's loop walked the
# cumulative sum until ``position < cumsum[j]`` and ran off the end when rounding left
# cumsum[-1] a hair below 1 while the last position rounded to 1. 1e-12 is far above the
# ~N * 1e-16 rounding of a cumulative sum and far below any weight that matters.
_CUMSUM_GUARD = 1e-12

# Legacy numpy seeds are 32-bit.
_LEGACY_SEED_LIMIT = 2**32

# The legacy generator the filterpy-equivalent resamplers draw from; reseeded from the
# caller's generator before every draw, so it carries nothing from one call to the next
# (making a RandomState costs 50 times more than reseeding one).
_LEGACY = np.random.RandomState()  # noqa: NPY002

# Bin indices of KLD-sampling fit one int64 key when the product of their spans does.
_KEY_LIMIT = 2**62


def _legacy_uniforms(rng: np.random.Generator, size: int | None) -> NDArray[np.float64] | float:
    """filterpy's ``numpy.random.random(size)`` after ``numpy.random.seed(rng draw)``."""
    _LEGACY.seed(int(rng.integers(_LEGACY_SEED_LIMIT)))
    return _LEGACY.random_sample(size)


def _systematic(weights: NDArray[np.float64], rng: np.random.Generator) -> NDArray[np.intp]:
    """filterpy's ``systematic_resample``: one offset, ``N`` evenly spaced positions."""
    n = len(weights)
    positions = (_legacy_uniforms(rng, None) + np.arange(n)) / n
    # filterpy's loop gives each position the first j with position < cumsum[j].
    return np.searchsorted(np.cumsum(weights), positions, side="right")


def _stratified(weights: NDArray[np.float64], rng: np.random.Generator) -> NDArray[np.intp]:
    """filterpy's ``stratified_resample``: one uniform position in each of ``N`` strata."""
    n = len(weights)
    positions = (_legacy_uniforms(rng, n) + np.arange(n)) / n
    return np.searchsorted(np.cumsum(weights), positions, side="right")


def _multinomial(weights: NDArray[np.float64], rng: np.random.Generator) -> NDArray[np.intp]:
    """filterpy's ``multinomial_resample``: ``N`` independent uniform positions."""
    cumulative_sum = np.cumsum(weights)
    cumulative_sum[-1] = 1.0
    return np.searchsorted(cumulative_sum, _legacy_uniforms(rng, len(weights)))


def residual_resample(
    weights: NDArray[np.float64], m: int, rng: np.random.Generator
) -> NDArray[np.intp]:
    """Residual resampling (Liu and Chen 1998): ``floor(m w)`` copies, the rest multinomial.

    Args:
        weights: ``(N,)`` normalised weights.
        m: Number of indices to draw.
        rng: Draws the multinomial remainder.

    Returns:
        ``(m,)`` indices into ``weights``, sorted.
    """
    expected = m * weights
    copies = np.floor(expected).astype(np.int64)
    fixed = np.repeat(np.arange(len(weights)), copies)
    rest = m - len(fixed)
    if rest == 0:
        return fixed
    residual = expected - copies
    cdf = np.cumsum(residual)
    drawn = np.searchsorted(cdf, rng.random(rest) * cdf[-1], side="right")
    drawn = np.minimum(drawn, len(weights) - 1)
    return np.sort(np.concatenate([fixed, drawn]))


def kld_limit(k: NDArray[np.int64], config: MCLConfig) -> NDArray[np.int64]:
    """Fox's KLD-sampling bound on the sample count for ``k`` occupied bins, clamped.

    ``n = (k - 1) / (2 eps) * (1 - 2 / (9 (k - 1)) + sqrt(2 / (9 (k - 1))) z)^3``, rounded
    up and clamped to ``[min_particles, max_particles]``. One bin gives ``min_particles``
    (the KL divergence of a one-bin histogram is zero); nav2 returns ``max_particles``
    there, which keeps a filter whose cloud fits one 0.5 m x 10 deg bin at its maximum.
    """
    km1 = np.maximum(np.asarray(k, dtype=float) - 1.0, 1.0)
    b = 2.0 / (9.0 * km1)
    n = km1 / (2.0 * config.pf_err) * (1.0 - b + np.sqrt(b) * config.pf_z) ** 3
    n = np.where(np.asarray(k) <= 1, config.min_particles, np.ceil(n))
    return np.clip(n, config.min_particles, config.max_particles).astype(np.int64)


def kld_count(candidates: NDArray[np.float64], config: MCLConfig) -> int:
    """The shortest prefix of ``(M, 3)`` ``candidates`` that KLD-sampling accepts (Fox 2003)."""
    bins = np.column_stack(
        [
            np.floor(candidates[:, 0] / config.kld_bin_xy_m),
            np.floor(candidates[:, 1] / config.kld_bin_xy_m),
            np.floor(candidates[:, 2] / config.kld_bin_yaw_rad),
        ]
    ).astype(np.int64)
    bins -= bins.min(axis=0)
    span = bins.max(axis=0) + 1
    if float(span[0]) * float(span[1]) * float(span[2]) < _KEY_LIMIT:
        # One int64 per bin: a 1-D sort instead of np.unique's row sort (10x faster).
        keys = (bins[:, 0] * span[1] + bins[:, 1]) * span[2] + bins[:, 2]
        _, first = np.unique(keys, return_index=True)
    else:
        _, first = np.unique(bins, axis=0, return_index=True)
    is_new = np.zeros(len(candidates), dtype=bool)
    is_new[first] = True
    k = np.cumsum(is_new)  # occupied bins in each prefix
    counts = np.arange(1, len(candidates) + 1)
    enough = np.flatnonzero(counts >= kld_limit(k, config))
    return int(enough[0] + 1) if len(enough) else len(candidates)


def draw_indices(
    weights: NDArray[np.float64], m: int, resampler: str, rng: np.random.Generator
) -> NDArray[np.intp]:
    """``m`` particle indices drawn from ``(N,)`` normalised ``weights`` (``N <= m``)."""
    if resampler == "residual":
        return residual_resample(weights, m, rng)
    resample = _RESAMPLERS[resampler]
    # filterpy draws its count from len(weights); leading zero weights make it draw m
    # from our n <= m particles (a zero weight is never picked: the cumulative sum does
    # not rise there), and the guard keeps every position below the last cumulative sum.
    pad = m - len(weights)
    padded = np.concatenate([np.zeros(pad), weights])
    padded[-1] += _CUMSUM_GUARD
    idx = resample(padded, rng) - pad
    # multinomial's searchsorted could return a padding slot for a draw of exactly 0.
    return np.clip(idx, 0, len(weights) - 1)


_RESAMPLERS = {"systematic": _systematic, "stratified": _stratified, "multinomial": _multinomial}
