"""Resampling: residual copies, KLD-sampling's bound, every resampler's index range.

The comparisons with filterpy, numpy's legacy generator and the numpy KLD prefix are of
discrete outcomes (indices, counts, gathered rows, generator states) from the same
inputs, through integer arithmetic, comparisons and the same cumulative sums (additions
in one order, correctly rounded on every CPU): exact, bit for bit (tests/README.md)."""

import numpy as np
import pytest

from testbed.localisation.config import MCLConfig
from testbed.localisation.resampling import (
    draw_indices,
    kld_count,
    kld_limit,
    residual_resample,
)


def test_residual_resampling_keeps_the_whole_copies():
    w = np.array([0.5, 0.3, 0.2])
    idx = residual_resample(w, 10, np.random.default_rng(0))
    assert np.bincount(idx, minlength=3).tolist() == [5, 3, 2]  # m w is whole: no remainder


def test_kld_bound_grows_with_the_bins_and_is_clamped():
    config = MCLConfig(min_particles=10, max_particles=5000)
    n = kld_limit(np.array([1, 2, 10, 100, 10_000]), config)
    assert n[0] == 10 and n[-1] == 5000
    assert np.all(np.diff(n) >= 0)
    # Fox's formula at k = 100 bins, eps 0.05, z 0.99: 990 * 1.04466^3 = 1128.6 -> 1129.
    assert n[3] == 1129


def test_kld_count_of_one_bin_is_the_minimum():
    config = MCLConfig(min_particles=20, max_particles=200)
    assert kld_count(np.zeros((200, 3)), config) == 20


@pytest.mark.parametrize("resampler", ["systematic", "stratified", "residual", "multinomial"])
def test_every_resampler_draws_m_valid_indices_from_fewer_particles(resampler):
    w = np.full(7, 1.0 / 7.0)
    idx = draw_indices(w, 50, resampler, np.random.default_rng(3))
    assert len(idx) == 50 and idx.min() >= 0 and idx.max() <= 6


def _filterpy_draw(weights, m, resampler, rng):
    """What draw_indices did with filterpy 2.0's loops and numpy's global RNG."""
    from filterpy.monte_carlo import (
        multinomial_resample,
        stratified_resample,
        systematic_resample,
    )

    resample = {
        "systematic": systematic_resample,
        "stratified": stratified_resample,
        "multinomial": multinomial_resample,
    }[resampler]
    pad = m - len(weights)
    padded = np.concatenate([np.zeros(pad), weights])
    padded[-1] += 1e-12
    np.random.seed(int(rng.integers(2**32)))  # noqa: NPY002
    return np.clip(np.asarray(resample(padded), dtype=np.intp) - pad, 0, len(weights) - 1)


@pytest.mark.numerics
@pytest.mark.parametrize("resampler", ["systematic", "stratified", "multinomial"])
@pytest.mark.parametrize(("n", "m"), [(300, 300), (120, 500), (1, 40)])
def test_resamplers_draw_filterpys_indices_from_the_same_generator(resampler, n, m):
    rng_weights = np.random.default_rng(n + m)
    for _ in range(5):
        w = rng_weights.gamma(0.3, size=n)
        w /= w.sum()
        ours, theirs = np.random.default_rng(7), np.random.default_rng(7)
        got = draw_indices(w, m, resampler, ours)
        np.testing.assert_array_equal(got, _filterpy_draw(w, m, resampler, theirs))
        assert ours.integers(1000) == theirs.integers(1000)  # the same draws were taken


def _kld_reference(candidates, config):
    bins = np.floor(candidates / [config.kld_bin_xy_m, config.kld_bin_xy_m, config.kld_bin_yaw_rad])
    _, first = np.unique(bins.astype(np.int64), axis=0, return_index=True)
    is_new = np.zeros(len(candidates), dtype=bool)
    is_new[first] = True
    enough = np.flatnonzero(
        np.arange(1, len(candidates) + 1) >= kld_limit(np.cumsum(is_new), config)
    )
    return int(enough[0] + 1) if len(enough) else len(candidates)


@pytest.mark.numerics
@pytest.mark.parametrize("bin_xy_m", [0.5, 0.3])  # a power of two (its exact inverse) or not
@pytest.mark.parametrize("spread_m", [0.3, 3.0, 40.0])
def test_kld_count_is_the_shortest_accepted_prefix(spread_m, bin_xy_m, monkeypatch):
    config = MCLConfig(min_particles=50, max_particles=3000, kld_bin_xy_m=bin_xy_m)
    rng = np.random.default_rng(int(spread_m * 10))
    candidates = np.column_stack(
        [rng.normal(0, spread_m, (3000, 2)), rng.uniform(-np.pi, np.pi, 3000)]
    )
    want = _kld_reference(candidates, config)
    assert kld_count(candidates, config) == want
    # Bins too spread for the dense bitmap take the sorting path, to the same answer.
    monkeypatch.setattr("testbed.localisation.resampling._DENSE_BINS_LIMIT", 8)
    assert kld_count(candidates, config) == want


@pytest.mark.numerics
@pytest.mark.parametrize("bit_generator", ["PCG64", "MT19937", "Philox", "SFC64"])
def test_compiled_draws_are_numpys_bit_for_bit(bit_generator):
    """The legacy uniforms are ``RandomState(integers(2**32)).random_sample(size)`` and the
    shuffled gather indexes with ``permutation(m)``, with the generator left in the same
    state, whatever its bit generator and however many 32-bit halves it holds."""
    from testbed.localisation.resampling import _legacy_uniforms, shuffled_gather

    make = getattr(np.random, bit_generator)
    for seed in range(6):
        for size in (1, 2, 311, 312, 313, 624, 2000):  # MT19937 twists every 312 doubles
            ours, theirs = np.random.Generator(make(seed)), np.random.Generator(make(seed))
            for g in (ours, theirs):
                g.integers(2**32, size=seed % 2)  # an odd count leaves half a word buffered
            want = np.random.RandomState(int(theirs.integers(2**32))).random_sample(size)
            np.testing.assert_array_equal(_legacy_uniforms(ours, size), want)
            particles = np.random.default_rng(size).normal(size=(size, 3))
            drawn = np.random.default_rng(seed).integers(size, size=size)
            want = particles[drawn[theirs.permutation(size)]]
            np.testing.assert_array_equal(shuffled_gather(particles, drawn, ours), want)
            # Distinct rows in index order: the rows are the permutation itself.
            want = particles[theirs.permutation(size)]
            np.testing.assert_array_equal(shuffled_gather(particles, np.arange(size), ours), want)
            # The same state: the same next draws, the buffered half word included.
            after = [np.r_[g.integers(2**32, size=3), g.random(3)] for g in (ours, theirs)]
            np.testing.assert_array_equal(*after)


@pytest.mark.numerics
@pytest.mark.parametrize("resampler", ["systematic", "stratified", "residual", "multinomial"])
def test_resample_shuffled_is_the_draw_then_the_shuffled_gather(resampler):
    from testbed.localisation.resampling import resample_shuffled, shuffled_gather

    rng_weights = np.random.default_rng(9)
    for n, m in [(300, 300), (120, 500), (1, 40)]:
        w = rng_weights.gamma(0.3, size=n)
        w /= w.sum()
        particles = rng_weights.normal(size=(n, 3))
        ours, theirs = np.random.default_rng(n), np.random.default_rng(n)
        want = shuffled_gather(particles, draw_indices(w, m, resampler, theirs), theirs)
        np.testing.assert_array_equal(resample_shuffled(particles, w, m, resampler, ours), want)
        assert ours.integers(2**32) == theirs.integers(2**32)  # the same draws were taken


@pytest.mark.numerics
def test_power_of_two_bins_multiply_to_the_quotients_floor():
    from testbed.localisation.resampling import bin_of, exact_inverse

    rng = np.random.default_rng(2)
    x = np.concatenate([rng.normal(0, 50, 100_000), rng.normal(0, 1e-310, 1000), [0.0, -0.0]])
    for size in (0.5, 0.25, 2.0, 1.0, 0.3, 0.1):
        want = np.floor(x / size).astype(np.int64)
        got = [bin_of(v, size, exact_inverse(size)) for v in x]
        np.testing.assert_array_equal(got, want)
    assert exact_inverse(0.3) == 0.0 and exact_inverse(0.5) == 2.0
