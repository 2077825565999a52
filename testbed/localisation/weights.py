"""The particle filter's log-weight arithmetic, compiled, equal to numpy's to rounding.

:func:`weigh` does one MCL update's weight bookkeeping (normalised prior, posterior,
evidence, normalised weights) in a single pass. Its sums reproduce numpy's pairwise
summation exactly (:func:`pairwise_sum`); its ``exp`` and ``log`` are libm's, which differ
from numpy's SIMD kernels (AVX-512 ones on CPUs that have it) in the last bit, so its
numbers are numpy's within a few ulps (``tests/README.md``). :func:`logsumexp` and
:func:`normalised` are the numpy reference forms it is tested against.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

# numpy's pairwise summation sums blocks of up to this many values in order (PW_BLOCKSIZE).
PAIRWISE_BLOCK = 128


@numba.njit(cache=True)
def weigh(log_w, log_lik, squash, prior_sum):
    """The update's weight arithmetic, numpy's numbers to a few ulps.

    ``log_prior = log_w - logsumexp(log_w)``, ``log_post = log_prior + log_lik / squash``
    and the normalised ``log_post - logsumexp(log_post)`` with its weights (as
    :func:`normalised` makes them), through :func:`logsumexp_into` and :func:`pairwise_sum`.
    ``logsumexp(log_prior)`` (augmented MCL's likelihood average needs it) only when
    ``prior_sum`` is true, nan otherwise.

    Returns:
        ``(4, N)`` rows ``log_prior``, ``log_post``, the normalised weights and log-weights
        (one array: one object to hand back to Python, not four), ``logsumexp(log_post)``
        and ``logsumexp(log_prior)``.
    """
    n = log_w.shape[0]
    scratch = np.empty(n)
    top = logsumexp_into(log_w, scratch)
    rows = np.empty((4, n))
    log_prior, log_post, weights, log_norm = rows[0], rows[1], rows[2], rows[3]
    for i in range(n):
        log_prior[i] = log_w[i] - top
        log_post[i] = log_prior[i] + log_lik[i] / squash
    post_terms = np.empty(n)
    log_evidence = logsumexp_into(log_post, post_terms)
    post_top = array_max(log_post)
    log_prior_sum = logsumexp_into(log_prior, scratch) if prior_sum else math.nan
    for i in range(n):
        log_norm[i] = log_post[i] - log_evidence
    top = array_max(log_norm)
    reuse = math.isfinite(post_top)  # post_terms holds exp(log_post - post_top)
    for i in range(n):
        # Mostly exp of the evidence's own argument (subtracting the evidence and then the
        # new max is exact for every log-weight within a factor 2 of the evidence): reused.
        x = log_norm[i] - top
        weights[i] = post_terms[i] if reuse and x == log_post[i] - post_top else math.exp(x)
    total = pairwise_sum(weights, 0, n)
    for i in range(n):
        weights[i] /= total
    return rows, log_evidence, log_prior_sum


@numba.njit(cache=True)
def array_max(a):
    """``np.max``: nan when any value is."""
    top = a[0]
    for i in range(1, a.shape[0]):
        if a[i] > top or a[i] != a[i]:
            top = a[i]
            if top != top:
                return top
    return top


@numba.njit(cache=True)
def is_constant(a):
    """Whether every value equals the first (a resampled filter's equal log-weights)."""
    i = 1
    while i < a.shape[0] and a[i] == a[0]:
        i += 1
    return i >= a.shape[0]


@numba.njit(cache=True)
def logsumexp_into(a, scratch):
    """:func:`logsumexp`, its terms ``exp(a - max(a))`` left in ``scratch`` (when the max is
    finite)."""
    top = array_max(a)
    if not math.isfinite(top):
        return top
    n = a.shape[0]
    if is_constant(a):  # every term is exp(0) = 1
        scratch[:n] = 1.0
    else:
        for i in range(n):
            scratch[i] = math.exp(a[i] - top)
    return top + math.log(pairwise_sum(scratch, 0, n))


@numba.njit(cache=True)
def pairwise_sum(a, lo, n):
    """``np.sum(a[lo:lo + n])`` bit for bit: numpy's pairwise summation, the sum of the
    sums of two halves (split at a multiple of eight) down to blocks of at most 128
    (:func:`block_sum`). The halves wait on a stack: numba's cache can crash on a
    recursive function."""
    # Frames (start, length, halves done); at most three per halving, 64 halvings.
    f_lo = np.empty(256, np.int64)
    f_n = np.empty(256, np.int64)
    f_done = np.zeros(256, np.bool_)
    sums = np.empty(128)
    f_lo[0], f_n[0], frames, done = lo, n, 1, 0
    while frames > 0:
        frames -= 1
        b_lo, b_n = f_lo[frames], f_n[frames]
        if b_n <= PAIRWISE_BLOCK:
            sums[done] = block_sum(a, b_lo, b_n)
            done += 1
        elif f_done[frames]:
            done -= 1
            sums[done - 1] = sums[done - 1] + sums[done]  # first half + second half
        else:
            half = b_n // 2
            half -= half % 8
            f_done[frames] = True  # this frame again, after both halves
            f_lo[frames + 1], f_n[frames + 1], f_done[frames + 1] = b_lo + half, b_n - half, False
            f_lo[frames + 2], f_n[frames + 2], f_done[frames + 2] = b_lo, half, False
            frames += 3
    return sums[0]


@numba.njit(cache=True)
def block_sum(a, lo, n):
    """numpy's sum of at most 128 values: in order below eight, else eight running sums
    combined pairwise, then the rest in order."""
    if n < 8:
        total = 0.0
        for i in range(n):
            total += a[lo + i]
        return total
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - n % 8:
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    total = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        total += a[lo + i]
        i += 1
    return total


def logsumexp(a: NDArray[np.float64]) -> float:
    """``log(sum(exp(a)))`` without overflow, numpy's sum; ``max(a)`` when it is not finite."""
    top = float(np.max(a))
    if not math.isfinite(top):
        return top
    return top + math.log(float(np.sum(np.exp(a - top))))


def normalised(log_w: NDArray[np.float64]) -> NDArray[np.float64]:
    """Weights from log-weights: subtract the max, exponentiate, divide by the sum."""
    w = np.exp(log_w - np.max(log_w))
    return w / w.sum()
