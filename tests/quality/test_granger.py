"""Granger tests and per-pose predictive scores on series with known causal structure."""

import numpy as np
import pytest

from quality.granger import (
    GrangerConfig,
    granger_test,
    predictive_scores,
    resample_series,
)
from worlds import InputError

N = 600
# Time resampling on the native 0.1 s grid, without the median filter: the known lags
# of the synthetic series stay intact.
RAW = GrangerConfig(resample="time", step=0.1, median_window_s=0.0, max_lag=8)


def _series(seed: int, lag: int = 3, coupling: float = 0.8):
    """A stationary AR(1) cause and an effect that follows it ``lag`` steps later."""
    rng = np.random.default_rng(seed)
    x = np.zeros(N)
    for k in range(1, N):
        x[k] = 0.6 * x[k - 1] + rng.normal()
    y = coupling * np.r_[np.zeros(lag), x[:-lag]] + rng.normal(size=N)
    return x, y, 0.1 * np.arange(N)


def test_a_lagged_driver_granger_causes_its_follower_and_not_the_reverse():
    x, y, t = _series(seed=1)
    result = granger_test(x, y, t, config=RAW)
    assert result.causes and result.p_value < 1e-6
    assert result.reverse_p_value > 0.05
    assert result.lag >= 3  # the information criterion finds at least the true lag
    assert result.p_values[:2].min() > result.p_values[2]  # lags below 3 see less
    assert result.differences_cause == result.differences_effect == 0
    assert result.lags.tolist() == list(range(1, len(result.p_values) + 1))


def test_independent_series_are_rejected_about_as_often_as_the_level_says():
    rejected = []
    for seed in range(20):
        x, _, t = _series(seed=100 + seed)
        _, y, _ = _series(seed=200 + seed)
        rejected.append(granger_test(x, y, t, config=RAW).causes)
    # Under no causality the test rejects with probability ~alpha = 0.05.
    assert np.mean(rejected) <= 0.2


def test_random_walks_are_differenced_before_testing():
    rng = np.random.default_rng(4)
    walk = np.cumsum(rng.normal(size=N))
    follower = np.r_[np.zeros(2), walk[:-2]] + 0.3 * rng.normal(size=N)
    result = granger_test(walk, follower, 0.1 * np.arange(N), config=RAW)
    assert result.adf_p_cause > 0.05 and result.differences_cause >= 1
    assert result.causes


def test_the_same_series_give_the_same_result():
    x, y, t = _series(seed=5)
    a, b = granger_test(x, y, t, config=RAW), granger_test(x, y, t, config=RAW)
    assert np.array_equal(a.p_values, b.p_values) and a.lag == b.lag


def test_resampling_by_distance_ignores_standing_still():
    t = 0.1 * np.arange(40)
    dist = np.r_[np.linspace(0, 1, 10), np.ones(20), np.linspace(1, 3, 11)[1:]]
    x = np.r_[np.zeros(10), np.full(20, 5.0), np.zeros(10)]
    config = GrangerConfig(step=0.1, median_window_s=0.0)
    xs, ys, window = resample_series(x, x, t, dist, config)
    assert len(xs) == 30  # 3 m in 0.1 m steps
    assert window == 1.0
    # Twenty steps of standing still at 5.0 collapse into the single last one.
    assert np.count_nonzero(xs == 5.0) <= 1
    np.testing.assert_array_equal(xs, ys)


def test_median_window_is_converted_with_the_mean_speed():
    t = 0.1 * np.arange(200)
    dist = 0.05 * np.arange(200)  # 0.5 m/s
    _, _, window = resample_series(t, t, t, dist, GrangerConfig(step=0.25, median_window_s=6.0))
    assert window == 13.0  # 6 s * 0.5 m/s / 0.25 m = 12, made odd


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ((np.ones(5), np.ones(4), np.arange(5.0)), "equal length"),
        ((np.r_[1.0, np.nan, 1, 1], np.ones(4), np.arange(4.0)), "NaN"),
        ((np.ones(4), np.ones(4), np.r_[0.0, 1, 1, 2]), "increase"),
    ],
)
def test_bad_series_are_clear_errors(args, message):
    with pytest.raises(InputError, match=message):
        granger_test(*args, config=RAW)


def test_distance_resampling_needs_a_distance():
    x, y, t = _series(seed=6)
    with pytest.raises(InputError, match="distance"):
        granger_test(x, y, t, config=GrangerConfig())


def test_constant_or_short_series_cannot_be_tested():
    t = 0.1 * np.arange(N)
    with pytest.raises(InputError, match="constant"):
        granger_test(np.ones(N), np.random.default_rng(0).normal(size=N), t, config=RAW)
    x, y, _ = _series(seed=7)
    with pytest.raises(InputError, match="too few"):
        granger_test(x[:30], y[:30], t[:30], config=RAW)


def test_predictive_scores_of_a_perfect_and_of_an_inverted_metric():
    rng = np.random.default_rng(8)
    error = np.abs(rng.normal(0.2, 0.15, 400))
    alpha = 1.0 / (1.0 + error)  # high alignability, low error
    good = predictive_scores(alpha, error, higher_is_better=True, threshold_m=0.3)
    assert good.auroc == pytest.approx(1.0) and good.spearman_rho == pytest.approx(1.0)
    wrong = predictive_scores(alpha, error, higher_is_better=False, threshold_m=0.3)
    assert wrong.auroc == pytest.approx(0.0) and wrong.spearman_rho == pytest.approx(-1.0)
    assert good.n_positive == int((error > 0.3).sum())


def test_horizon_labels_a_step_by_the_errors_ahead_of_it():
    error = np.zeros(50)
    error[30] = 1.0
    metric = np.zeros(50)
    metric[27:31] = 1.0  # a std that rises just before the failure
    now = predictive_scores(metric, error, higher_is_better=False, horizon_steps=0)
    ahead = predictive_scores(metric, error, higher_is_better=False, horizon_steps=3)
    assert now.n_positive == 1 and ahead.n_positive == 4
    assert ahead.auroc == pytest.approx(1.0)
    none = predictive_scores(metric, np.zeros(50), higher_is_better=False)
    assert np.isnan(none.auroc)


def test_bad_granger_config_names_the_field():
    with pytest.raises(InputError, match=r"granger\.resample"):
        GrangerConfig(resample="space")
    with pytest.raises(InputError, match=r"granger\.max_lag"):
        GrangerConfig(max_lag=0)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [({"lag_criterion": "aicc"}, "lag_criterion"), ({"alpha": 1.0}, "alpha"),
     ({"adf_alpha": 0.0}, "adf_alpha"), ({"step": float("nan")}, "step"),
     ({"max_lag": 2.5}, "max_lag"), ({"max_differences": -1}, "max_differences")],
)  # fmt: skip
def test_granger_config_rules_name_the_field(kwargs, name):
    with pytest.raises(InputError, match=rf"granger\.{name}"):
        GrangerConfig(**kwargs)
