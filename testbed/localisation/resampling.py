"""Resampling: the four resamplers and KLD-sampling's sample count.

:func:`draw_indices` draws particle indices with any of ``MCLConfig.resampler``'s four;
:func:`kld_count` is the shortest prefix of a candidate set that KLD-sampling (Fox 2003)
accepts. The systematic, stratified and multinomial resamplers are filterpy 2.0's
(``filterpy.monte_carlo``), written here as one ``searchsorted`` each instead of its
Python loop over particles (which cost more than the whole sensor update): they take
their uniforms from a legacy ``RandomState`` (MT19937) seeded from our generator, exactly
as the filterpy functions took them from numpy's global one seeded the same way, and so
return the same indices for the same generator state (``tests/localisation/test_resampling.py``
checks it against filterpy). That MT19937 and the shuffle of :func:`shuffled_gather`
(``Generator.permutation``'s) run compiled, drawing from the generator through its C
interface: inside the filter's update, right after the sensor kernel, the Python-level
calls they replace cost 3-4 times their isolated time (25 us of a 560 us update).
"""

from __future__ import annotations

import ctypes
import functools
import math

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic
from numpy.typing import NDArray

from testbed.localisation.config import MCLConfig

# Added to the last weight before a cumulative-sum resampler: filterpy's loop walked the
# cumulative sum until ``position < cumsum[j]`` and ran off the end when rounding left
# cumsum[-1] a hair below 1 while the last position rounded to 1. 1e-12 is far above the
# ~N * 1e-16 rounding of a cumulative sum and far below any weight that matters.
_CUMSUM_GUARD = 1e-12

# MT19937, numpy's legacy generator (RandomState): state words, the twist's offset and
# masks, the tempering masks, and init_genrand's multiplier.
_MT_N = 624
_MT_M = 397
_MT_MATRIX_A = np.uint64(0x9908B0DF)
_MT_UPPER = np.uint64(0x80000000)
_MT_LOWER = np.uint64(0x7FFFFFFF)
_MT_TEMPER_B = np.uint64(0x9D2C5680)
_MT_TEMPER_C = np.uint64(0xEFC60000)
_MT_SEED_MULTIPLIER = np.uint64(1812433253)
_WORD = np.uint64(0xFFFFFFFF)

# KLD-sampling marks occupied bins in a dense bitmap over the candidates' bounding box of
# bins when it has at most this many (16 MB; a 40 x 34 m map at 0.5 m x 10 deg has 196k).
_DENSE_BINS_LIMIT = 2**24


def _legacy_uniforms(rng: np.random.Generator, size: int) -> NDArray[np.float64]:
    """filterpy's ``numpy.random.random(size)`` after ``numpy.random.seed(rng.integers(2**32))``,
    compiled: the seed is the generator's next 32-bit word, taken through its C interface
    (``integers(2**32)`` is that word), and MT19937 runs here, leaving numpy's global state
    alone (``tests/localisation/test_resampling.py`` checks both against numpy)."""
    bits = rng.bit_generator
    with bits.lock:
        return _mt19937_uniforms(*_next_uint32_of(bits), size)


@numba.njit(cache=True)
def _mt19937_uniforms(next_uint32, state, size):
    """``RandomState(seed).random_sample(size)`` with ``seed`` the bit generator's next 32-bit
    word (see :func:`_next_uint32_of`): MT19937 seeded by init_genrand, each double from two
    tempered words (27 and 26 bits).

    The first twist computes only the words that are read, and the seeding only the words
    that those read (the twist runs in index order, so a prefix of it is the same): one
    offset (the systematic resampler) needs 399 seeded words and two twisted ones."""
    first = min(_MT_N, 2 * size)
    key = np.empty(_MT_N, np.uint64)
    word = np.uint64(_call(next_uint32, state))
    for pos in range(min(_MT_N, first + _MT_M)):
        key[pos] = word
        word = (_MT_SEED_MULTIPLIER * (word ^ (word >> np.uint64(30))) + np.uint64(pos + 1)) & _WORD
    _mt19937_twist(key, first)
    out = np.empty(size)
    pos = 0
    for k in range(size):
        high, pos = _mt19937_word(key, pos)
        low, pos = _mt19937_word(key, pos)
        out[k] = ((high >> np.uint64(5)) * 67108864.0 + (low >> np.uint64(6))) / 9007199254740992.0
    return out


@numba.njit(cache=True)
def _mt19937_word(key, pos):
    """The tempered word at ``pos`` (twisting the state first when it is used up), and the
    next position."""
    if pos == _MT_N:
        _mt19937_twist(key, _MT_N)
        pos = 0
    y = key[pos]
    y ^= y >> np.uint64(11)
    y ^= (y << np.uint64(7)) & _MT_TEMPER_B
    y ^= (y << np.uint64(15)) & _MT_TEMPER_C
    return y ^ (y >> np.uint64(18)), pos + 1


@numba.njit(cache=True)
def _mt19937_twist(key, count):
    """The first ``count`` of MT19937's next 624 words in place, in index order (each from
    the words after it, updated or not, as the reference loop takes them)."""
    for i in range(count):
        y = (key[i] & _MT_UPPER) | (key[(i + 1) % _MT_N] & _MT_LOWER)
        odd = _MT_MATRIX_A if y & np.uint64(1) else np.uint64(0)
        key[i] = key[(i + _MT_M) % _MT_N] ^ (y >> np.uint64(1)) ^ odd


def _next_uint32_of(bits: np.random.BitGenerator) -> tuple[int, int]:
    """The addresses of a bit generator's ``next_uint32`` C function and of its state, for
    :func:`_call` (plain integers: numba dispatches on them in a fraction of the time a
    ctypes function object takes)."""
    interface = bits.ctypes
    # A ctypes function object's buffer is the function's address (ctypes.cast takes 4x longer).
    function = ctypes.c_void_p.from_buffer(interface.next_uint32).value
    return function, interface.state_address


@intrinsic
def _call(typingctx, function, state):
    """``function(state)`` for the address of a ``uint32_t (*)(void *)`` C function."""

    def codegen(context, builder, signature, args):
        pointer = ir.IntType(8).as_pointer()
        function_type = ir.FunctionType(ir.IntType(32), [pointer])
        target = builder.inttoptr(args[0], function_type.as_pointer())
        return builder.call(target, [builder.inttoptr(args[1], pointer)])

    return types.uint32(types.intp, types.intp), codegen


def resample_shuffled(
    particles: NDArray[np.float64],
    weights: NDArray[np.float64],
    m: int,
    resampler: str,
    rng: np.random.Generator,
) -> NDArray[np.float64]:
    """``shuffled_gather(particles, draw_indices(weights, m, resampler, rng), rng)`` bit for
    bit: ``m`` particles drawn from ``(N,)`` normalised ``weights`` (``N <= m``), in a random
    order. The systematic and stratified draws run in the same compiled call as the shuffle."""
    if resampler not in ("systematic", "stratified"):
        return shuffled_gather(particles, draw_indices(weights, m, resampler, rng), rng)
    bits = rng.bit_generator
    w = np.ascontiguousarray(weights, dtype=float)
    with bits.lock:
        return _drawn_shuffled(particles, w, m, resampler == "systematic", *_next_uint32_of(bits))


@numba.njit(cache=True)
def _drawn_shuffled(particles, weights, m, one_offset, next_uint32, state):
    """The systematic (one offset) or stratified draw of :func:`_walk_cumsum`, then the
    shuffled gather: :func:`resample_shuffled`'s compiled path."""
    uniforms = _mt19937_uniforms(next_uint32, state, 1 if one_offset else m)
    return _gather_shuffled(particles, _walk_cumsum(weights, m, uniforms), next_uint32, state)


def shuffled_gather(
    particles: NDArray[np.float64], drawn: NDArray[np.intp], rng: np.random.Generator
) -> NDArray[np.float64]:
    """``particles[drawn[rng.permutation(len(drawn))]]`` bit for bit, in one compiled call and
    one copy: the drawn particles in a random order."""
    bits = rng.bit_generator
    with bits.lock:
        return _gather_shuffled(particles, drawn, *_next_uint32_of(bits))


@numba.njit(cache=True)
def _gather_shuffled(particles, drawn, next_uint32, state):
    order = _shuffled_range(drawn.shape[0], next_uint32, state)
    out = np.empty((order.shape[0], 3))
    for i in range(order.shape[0]):
        j = drawn[order[i]]
        out[i, 0] = particles[j, 0]
        out[i, 1] = particles[j, 1]
        out[i, 2] = particles[j, 2]
    return out


@numba.njit(cache=True)
def _shuffled_range(m, next_uint32, state):
    """``permutation(m)`` of the generator whose ``next_uint32`` this is: numpy's Fisher-Yates
    shuffle of ``arange(m)``, each swap's partner drawn by its ``random_interval`` (a masked
    32-bit word, redrawn while above the bound)."""
    out = np.arange(m)
    mask = np.uint64(max(m - 1, 0))  # the smallest all-ones mask covering the bound
    for shift in (1, 2, 4, 8, 16, 32):
        mask |= mask >> np.uint64(shift)
    for i in range(m - 1, 0, -1):
        bound = np.uint64(i)
        while mask >> np.uint64(1) >= bound:  # the bound fell below half the mask
            mask >>= np.uint64(1)
        j = np.uint64(_call(next_uint32, state)) & mask
        while j > bound:
            j = np.uint64(_call(next_uint32, state)) & mask
        out[i], out[j] = out[j], out[i]
    return out


def _systematic(weights: NDArray[np.float64], m: int, rng: np.random.Generator) -> NDArray[np.intp]:
    """filterpy's ``systematic_resample``: one offset, ``m`` evenly spaced positions."""
    return _walk_cumsum(weights, m, _legacy_uniforms(rng, 1))


def _stratified(weights: NDArray[np.float64], m: int, rng: np.random.Generator) -> NDArray[np.intp]:
    """filterpy's ``stratified_resample``: one uniform position in each of ``m`` strata."""
    return _walk_cumsum(weights, m, _legacy_uniforms(rng, m))


@numba.njit(cache=True)
def _walk_cumsum(weights, m, uniforms):
    """Indices of the sorted positions ``(u_i + i) / m`` in the cumulative sum of ``weights``
    led by ``m - N`` zeros (filterpy's count) and ended by the guard: for each position the
    first ``j`` with ``position < cumsum[j]``, as filterpy's loop walks it, then shifted
    back past the zeros. ``u`` is one offset for all, or one per position."""
    n = weights.shape[0]
    cumsum = np.empty(n)
    total = 0.0  # the zeros add nothing: 0.0 + w is w
    for j in range(n):
        total += weights[j] + (_CUMSUM_GUARD if j == n - 1 else 0.0)
        cumsum[j] = total
    out = np.empty(m, np.intp)
    j = 0
    one_offset = uniforms.shape[0] == 1
    for i in range(m):
        position = ((uniforms[0] if one_offset else uniforms[i]) + i) / m
        # Positions below the first weight fall on a leading zero: clipped to particle 0.
        while j < n - 1 and cumsum[j] <= position:
            j += 1
        out[i] = j
    return out


def _multinomial(
    weights: NDArray[np.float64], m: int, rng: np.random.Generator
) -> NDArray[np.intp]:
    """filterpy's ``multinomial_resample``: ``m`` independent uniform positions."""
    # filterpy draws its count from len(weights): ``m - N`` leading zero weights make it
    # draw m from our N <= m particles (a zero weight is never picked: the cumulative sum
    # does not rise there), and the guard keeps every position below the last sum.
    pad = m - len(weights)
    padded = np.concatenate([np.zeros(pad), weights])
    padded[-1] += _CUMSUM_GUARD
    cumulative_sum = np.cumsum(padded)
    cumulative_sum[-1] = 1.0
    idx = np.searchsorted(cumulative_sum, _legacy_uniforms(rng, m)) - pad
    # A draw of exactly 0 could land on a padding slot.
    return np.clip(idx, 0, len(weights) - 1)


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
    """The shortest prefix of ``(M, 3)`` ``candidates`` that KLD-sampling accepts (Fox 2003).

    The prefix of length ``n`` is accepted when ``n >= kld_limit(k_n)``, ``k_n`` the number
    of histogram bins (``kld_bin_xy_m`` by ``kld_bin_yaw_rad``) its candidates occupy; the
    whole set when no prefix is.
    """
    n = _kld_prefix(
        np.ascontiguousarray(candidates, dtype=float),
        config.kld_bin_xy_m,
        exact_inverse(config.kld_bin_xy_m),
        config.kld_bin_yaw_rad,
        _kld_limits(config, len(candidates)),
        _DENSE_BINS_LIMIT,
    )
    if n >= 0:
        return n
    # Bins spread over more than _DENSE_BINS_LIMIT: find each bin's first candidate by sorting.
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


@functools.lru_cache(maxsize=16)
def _kld_limits(config: MCLConfig, m: int) -> NDArray[np.int64]:
    """``kld_limit(k)`` for ``k = 1 .. m`` (entry ``k - 1``): a prefix of ``m`` candidates
    occupies at most ``m`` bins. Elementwise, so the same values as computing it per prefix."""
    limits = kld_limit(np.arange(1, m + 1), config)
    limits.setflags(write=False)
    return limits


def exact_inverse(bin_size: float) -> float:
    """``1 / bin_size`` when it is a power of two, whose inverse is exact, so that ``x *
    inverse`` is ``x / bin_size`` bit for bit (both round the same real number); else 0."""
    return 1.0 / bin_size if math.frexp(bin_size)[0] == 0.5 else 0.0


@numba.njit(cache=True)
def bin_of(x, bin_size, inverse):
    """``floor(x / bin_size)`` as an integer, multiplying by its :func:`exact_inverse` when
    there is one (a multiplication is several times cheaper than a division)."""
    return math.floor(x * inverse) if inverse > 0.0 else math.floor(x / bin_size)


@numba.njit(cache=True)
def pose_bins(poses, bin_xy_m, inverse_xy, bin_yaw_rad, yaw_offset):
    """``(N,)`` int64 bins of ``(N, 3)`` poses: ``floor(x / bin_xy_m)`` and ``floor(y /
    bin_xy_m)`` (:func:`bin_of`, ``inverse_xy`` its :func:`exact_inverse`) and ``floor((yaw
    + yaw_offset) / bin_yaw_rad)``."""
    n = poses.shape[0]
    bx = np.empty(n, np.int64)
    by = np.empty(n, np.int64)
    bt = np.empty(n, np.int64)
    for i in range(n):
        bx[i] = bin_of(poses[i, 0], bin_xy_m, inverse_xy)
        by[i] = bin_of(poses[i, 1], bin_xy_m, inverse_xy)
        bt[i] = math.floor((poses[i, 2] + yaw_offset) / bin_yaw_rad)
    return bx, by, bt


@numba.njit(cache=True)
def _kld_prefix(candidates, bin_xy_m, inverse_xy, bin_yaw_rad, limits, dense_limit):
    """:func:`kld_count` in one pass over a dense bin bitmap; -1 if it would exceed
    ``dense_limit`` bins (the bins are ``floor(x / bin)``, as numpy computes them)."""
    m = candidates.shape[0]
    if m == 0:
        return 0
    bx, by, bt = pose_bins(candidates, bin_xy_m, inverse_xy, bin_yaw_rad, 0.0)
    x0, y0, t0 = bx.min(), by.min(), bt.min()
    nx, ny, nt = bx.max() - x0 + 1, by.max() - y0 + 1, bt.max() - t0 + 1
    if float(nx) * float(ny) * float(nt) > dense_limit:
        return -1
    seen = np.zeros(nx * ny * nt, np.bool_)
    k = 0
    for i in range(m):
        key = ((bx[i] - x0) * ny + (by[i] - y0)) * nt + (bt[i] - t0)
        if not seen[key]:
            seen[key] = True
            k += 1
        if i + 1 >= limits[k - 1]:
            return i + 1
    return m


def draw_indices(
    weights: NDArray[np.float64], m: int, resampler: str, rng: np.random.Generator
) -> NDArray[np.intp]:
    """``m`` particle indices drawn from ``(N,)`` normalised ``weights`` (``N <= m``)."""
    if resampler == "residual":
        return residual_resample(weights, m, rng)
    return _RESAMPLERS[resampler](np.ascontiguousarray(weights, dtype=float), m, rng)


_RESAMPLERS = {"systematic": _systematic, "stratified": _stratified, "multinomial": _multinomial}
