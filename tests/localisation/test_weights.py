"""The compiled log-weight arithmetic equals numpy's, bit for bit."""

import math

import numpy as np
import pytest

from testbed.localisation.weights import (
    logsumexp,
    logsumexp_into,
    normalised,
    pairwise_sum,
    weigh,
)


@pytest.mark.parametrize("n", [1, 7, 8, 9, 127, 128, 129, 255, 1000, 2000, 2001, 40000])
def test_pairwise_sum_and_logsumexp_are_numpys_bit_for_bit(n: int) -> None:
    rng = np.random.default_rng(n)
    for scale in (1e-3, 1.0, 1e3):
        a = rng.normal(0.0, scale, n)
        assert pairwise_sum(a, 0, n) == np.sum(a)
        assert logsumexp_into(a, np.empty(n)) == logsumexp(a)
    # Equal values (a resampled filter's log-weights) take the shortcut, to numpy's value.
    for value in (-math.log(n), 0.0, -745.0, 700.0):
        a = np.full(n, value)
        assert logsumexp_into(a, np.empty(n)) == logsumexp(a)


@pytest.mark.parametrize("uniform", [False, True])
def test_weigh_is_the_numpy_update_bit_for_bit(uniform: bool) -> None:
    rng = np.random.default_rng(3)
    log_w = np.full(1500, -math.log(1500)) if uniform else np.log(rng.dirichlet(np.ones(1500)))
    log_lik = rng.normal(-200.0, 30.0, 1500)
    (prior, post, weights, log_norm), evidence, prior_sum = weigh(log_w + 0.3, log_lik, 2.0, True)
    want_prior = log_w + 0.3 - logsumexp(log_w + 0.3)
    want_post = want_prior + log_lik / 2.0
    np.testing.assert_array_equal(prior, want_prior)
    np.testing.assert_array_equal(post, want_post)
    assert evidence == logsumexp(want_post)
    assert prior_sum == logsumexp(want_prior)
    np.testing.assert_array_equal(log_norm, want_post - evidence)
    np.testing.assert_array_equal(weights, normalised(want_post - evidence))
    # Without the prior's sum (no recovery) the rest is the same.
    rows, evidence_again, no_sum = weigh(log_w + 0.3, log_lik, 2.0, False)
    assert math.isnan(no_sum) and evidence_again == evidence
    np.testing.assert_array_equal(rows, [prior, post, weights, log_norm])
