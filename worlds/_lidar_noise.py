"""The compiled pass of :meth:`worlds.lidar.LidarSpec.corrupt`, apart so that importing
:mod:`worlds` does not import numba (the CLI's help stays light)."""

import math

import numba


@numba.njit(cache=True)
def corrupt_kernel(r, noisy, dropout_draws, min_range_m, max_range_m, dropout_prob):
    """:meth:`LidarSpec.corrupt` in one pass, in place on ``noisy`` (the beams' noise on
    entry): ``r + noise``, ``inf`` outside the range limits and for no hit, ``nan`` where
    the dropout draw falls below the probability."""
    for i in range(r.size):
        if dropout_draws[i] < dropout_prob:
            noisy[i] = math.nan
        elif not math.isfinite(r[i]):
            noisy[i] = math.inf
        else:
            value = r[i] + noisy[i]
            noisy[i] = math.inf if value < min_range_m or value > max_range_m else value
