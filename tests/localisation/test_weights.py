"""The compiled log-weight arithmetic agrees with numpy's within a few ulps.

Compiled code calls the C library's exp and log; numpy may call its own SIMD kernels
(AVX-512 ones differ from libm in the last bit). Both are within 1 ulp of the exact
value, so one call's results differ by at most 2 ulps; the bounds below add what the
arithmetic after it can make of that (see tests/README.md)."""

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

pytestmark = pytest.mark.numerics


# Log-domain values near 0 (a normalised log-weight of the heaviest particle, the log of
# a sum of weights ~1) are compared absolutely: their rounding is that of the terms they
# came from (magnitudes up to ~300 here, ulp ~6e-14), not of themselves.
LOG_RTOL, LOG_ATOL = 1e-12, 1e-12
# Weights are exp of log-weights: a log-weight's absolute error becomes the weight's
# relative error. Weights below 1e-300 (exp of < -690) count as zero.
WEIGHT_RTOL, WEIGHT_ATOL = 1e-12, 1e-300


@pytest.mark.parametrize("n", [1, 7, 8, 9, 127, 128, 129, 255, 1000, 2000, 2001, 40000])
def test_pairwise_sum_is_numpys_bit_for_bit_and_logsumexp_within_rounding(n: int) -> None:
    rng = np.random.default_rng(n)
    for scale in (1e-3, 1.0, 1e3):
        a = rng.normal(0.0, scale, n)
        # Additions only, in numpy's fixed pairwise order: correctly rounded on every CPU,
        # so this one stays bit for bit (it is what pairwise_sum is for).
        assert pairwise_sum(a, 0, n) == np.sum(a)
        assert logsumexp_into(a, np.empty(n)) == pytest.approx(
            logsumexp(a), rel=LOG_RTOL, abs=LOG_ATOL
        )
    # Equal values (a resampled filter's log-weights) take the shortcut, to numpy's value.
    for value in (-math.log(n), 0.0, -745.0, 700.0):
        a = np.full(n, value)
        assert logsumexp_into(a, np.empty(n)) == pytest.approx(
            logsumexp(a), rel=LOG_RTOL, abs=LOG_ATOL
        )


@pytest.mark.parametrize("uniform", [False, True])
def test_weigh_is_the_numpy_update_within_ulps(uniform: bool) -> None:
    rng = np.random.default_rng(3)
    log_w = np.full(1500, -math.log(1500)) if uniform else np.log(rng.dirichlet(np.ones(1500)))
    log_lik = rng.normal(-200.0, 30.0, 1500)
    (prior, post, weights, log_norm), evidence, prior_sum = weigh(log_w + 0.3, log_lik, 2.0, True)
    want_prior = log_w + 0.3 - logsumexp(log_w + 0.3)
    want_post = want_prior + log_lik / 2.0
    # The prior and posterior log-weights (magnitudes >= 3 here) and the evidence (~ -100)
    # are well scaled: logsumexp's exp and log move the 0.3 it subtracts by a few ulps of
    # 0.3, under one ulp of these values; 4 ulps leave room for the additions' rounding.
    np.testing.assert_array_max_ulp(prior, want_prior, maxulp=4)
    np.testing.assert_array_max_ulp(post, want_post, maxulp=4)
    np.testing.assert_array_max_ulp(evidence, logsumexp(want_post), maxulp=4)
    # The log of a sum of normalised weights (~0) and the normalised log-weights (the
    # heaviest near 0): absolute bounds.
    assert prior_sum == pytest.approx(logsumexp(want_prior), rel=LOG_RTOL, abs=LOG_ATOL)
    np.testing.assert_allclose(log_norm, want_post - evidence, rtol=LOG_RTOL, atol=LOG_ATOL)
    want_weights = normalised(want_post - evidence)
    np.testing.assert_allclose(weights, want_weights, rtol=WEIGHT_RTOL, atol=WEIGHT_ATOL)
    # Without the prior's sum (no recovery) the rest is the same: one code path, bit for bit.
    rows, evidence_again, no_sum = weigh(log_w + 0.3, log_lik, 2.0, False)
    assert math.isnan(no_sum) and evidence_again == evidence
    np.testing.assert_array_equal(rows, [prior, post, weights, log_norm])
