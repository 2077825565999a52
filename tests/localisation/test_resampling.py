"""Resampling: residual copies, KLD-sampling's bound, every resampler's index range."""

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
