"""Resampling: the four resamplers, KLD-sampling's sample count, and the seeding of filterpy.

:func:`draw_indices` draws particle indices with any of ``MCLConfig.resampler``'s four;
:func:`kld_count` is the shortest prefix of a candidate set that KLD-sampling (Fox 2003)
accepts. filterpy's resamplers draw from numpy's global RNG: they are called through
:func:`_with_legacy_seed`, which seeds it from our generator and restores it afterwards.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from filterpy.monte_carlo import multinomial_resample, stratified_resample, systematic_resample
from numpy.typing import NDArray

from testbed.localisation.config import MCLConfig

# Added to the last weight before a filterpy resampler: its loop walks the cumulative sum
# until ``position < cumsum[j]`` and runs off the end (IndexError) when rounding leaves
# cumsum[-1] a hair below 1 while the last position rounds to 1. 1e-12 is far above the
# ~N * 1e-16 rounding of a cumulative sum and far below any weight that matters.
_CUMSUM_GUARD = 1e-12

# Legacy numpy seeds are 32-bit.
_LEGACY_SEED_LIMIT = 2**32

_FILTERPY_RESAMPLERS: dict[str, Callable[[NDArray[np.float64]], NDArray[np.intp]]] = {
    "systematic": systematic_resample,
    "stratified": stratified_resample,
    "multinomial": multinomial_resample,
}


def _with_legacy_seed(
    rng: np.random.Generator,
    resample: Callable[[NDArray[np.float64]], NDArray[np.intp]],
    weights: NDArray[np.float64],
) -> NDArray[np.intp]:
    """Call a filterpy resampler with its randomness taken from ``rng``.

    filterpy draws from numpy's legacy global RNG (``from numpy.random import random``).
    To keep "randomness only through our Generator" and leave everyone else's global
    stream alone, seed the global RNG from ``rng`` for the call and put the caller's
    global state back afterwards, even if the call raises.
    """
    saved = np.random.get_state()  # noqa: NPY002 (restored below)
    try:
        np.random.seed(int(rng.integers(_LEGACY_SEED_LIMIT)))  # noqa: NPY002
        return np.asarray(resample(weights), dtype=np.intp)
    finally:
        np.random.set_state(saved)  # noqa: NPY002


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
    resample = _FILTERPY_RESAMPLERS[resampler]
    # filterpy draws its count from len(weights); leading zero weights make it draw m
    # from our n <= m particles (a zero weight is never picked: the cumulative sum does
    # not rise there), and the guard keeps its loop inside the array.
    pad = m - len(weights)
    padded = np.concatenate([np.zeros(pad), weights])
    padded[-1] += _CUMSUM_GUARD
    idx = _with_legacy_seed(rng, resample, padded) - pad
    # multinomial's searchsorted could return a padding slot for a draw of exactly 0.
    return np.clip(idx, 0, len(weights) - 1)
