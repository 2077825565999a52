"""Does low alignability precede localisation error? Granger tests on two aligned series.

:func:`granger_test` follows the validation of the source study: both series (an
alignability metric sampled along a run, and the localisation error per step) are
resampled onto a uniform grid of time or travelled distance, filtered by a moving median
(6 s window), made stationary (each series is differenced until the ADF test rejects a
unit root, then both are trimmed to stay aligned), standardised, and tested with statsmodels'
``grangercausalitytests``. The lag comes from the joint VAR's information criterion;
the chi-square SSR test's p-value at that lag decides, at 0.05, whether "the metric
does not Granger-cause the error" is rejected. The reverse direction (error -> metric)
is tested on the same series for contrast.

:func:`predictive_scores` gives the per-pose view: Spearman's rank correlation and the
ROC-AUC of the metric for "the error exceeds a threshold within the next steps".
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field
from scipy.ndimage import median_filter

from worlds.config import Count, NonNegativeFloat, NonNegativeInt, PositiveFloat, Real, stage
from worlds.errors import InputError

# The statsmodels test whose p-values are reported (chi-square form of the SSR test).
GRANGER_TEST = "ssr_chi2test"
# Fewest resampled points per estimated VAR coefficient before a lag is considered.
MIN_POINTS_PER_COEFFICIENT = 10
# A significance level: strictly between 0 and 1.
SignificanceLevel = Annotated[Real, Field(gt=0.0, lt=1.0)]


@stage("granger")
class GrangerConfig:
    """Parameters of :func:`granger_test`.

    Args:
        resample: ``distance`` (uniform in travelled metres: stops do not count) or
            ``time`` (uniform in seconds).
        step: Resampling step (m for ``distance``, s for ``time``).
        median_window_s: Moving-median window (s); for ``distance`` it is converted with
            the run's mean speed. 0 turns the filter off.
        max_lag: Largest lag tested (resampling steps).
        lag_criterion: Information criterion of the VAR lag order (``aic``, ``bic``,
            ``hqic``, ``fpe``).
        adf_alpha: A series whose ADF p-value is at or above this is differenced.
        max_differences: Most differencing steps.
        alpha: Significance level of the causality test.
    """

    resample: Literal["distance", "time"] = "distance"
    step: PositiveFloat = 0.25
    median_window_s: NonNegativeFloat = 6.0
    max_lag: Count = 20
    lag_criterion: Literal["aic", "bic", "hqic", "fpe"] = "aic"
    adf_alpha: SignificanceLevel = 0.05
    max_differences: NonNegativeInt = 2
    alpha: SignificanceLevel = 0.05


@dataclass(frozen=True)
class GrangerResult:
    """Granger tests in both directions on the prepared series.

    Args:
        lags: ``(L,)`` lags tested, 1..L.
        p_values: ``(L,)`` p-values of "cause does not Granger-cause effect" per lag.
        reverse_p_values: ``(L,)`` the same for effect -> cause.
        lag: The lag chosen by the information criterion.
        differences_cause, differences_effect: How often each series was differenced.
        adf_p_cause, adf_p_effect: ADF p-values of the filtered series before differencing.
        n_samples: Points of the prepared series.
        alpha: The significance level.
    """

    lags: NDArray[np.int64]
    p_values: NDArray[np.float64]
    reverse_p_values: NDArray[np.float64]
    lag: int
    differences_cause: int
    differences_effect: int
    adf_p_cause: float
    adf_p_effect: float
    n_samples: int
    alpha: float

    @property
    def p_value(self) -> float:
        """p-value at the chosen lag, cause -> effect."""
        return float(self.p_values[self.lag - 1])

    @property
    def reverse_p_value(self) -> float:
        """p-value at the chosen lag, effect -> cause."""
        return float(self.reverse_p_values[self.lag - 1])

    @property
    def causes(self) -> bool:
        """Whether "no causality" is rejected at ``alpha`` (cause -> effect)."""
        return self.p_value < self.alpha


def resample_series(
    cause: ArrayLike,
    effect: ArrayLike,
    t_s: ArrayLike,
    distance_m: ArrayLike | None,
    config: GrangerConfig,
) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """Both series on a uniform grid, moving-median filtered.

    Args:
        cause, effect: ``(T,)`` values per step (finite).
        t_s: ``(T,)`` increasing time stamps (s).
        distance_m: ``(T,)`` travelled distance per step (m), needed for ``distance``.
        config: Grid and filter.

    Returns:
        ``cause``, ``effect`` resampled ``(N,)``, and the filter window in samples.
    """
    x = np.asarray(cause, dtype=float).reshape(-1)
    y = np.asarray(effect, dtype=float).reshape(-1)
    t = np.asarray(t_s, dtype=float).reshape(-1)
    if not (len(x) == len(y) == len(t)) or len(t) < 2:
        raise InputError(
            f"need two aligned series of equal length >= 2, got {len(x)}, {len(y)}, {len(t)}",
            field="series",
        )
    if not (np.isfinite(x).all() and np.isfinite(y).all() and np.isfinite(t).all()):
        raise InputError("the series contain NaN or infinite values", field="series")
    if np.any(np.diff(t) <= 0.0):
        raise InputError("time stamps must increase strictly", field="t_s")
    if config.resample == "distance":
        if distance_m is None:
            raise InputError(
                "resampling by distance needs the travelled distance per step",
                field="distance_m",
                hint="pass distance_m, or use resample='time'",
            )
        axis = np.maximum.accumulate(np.asarray(distance_m, dtype=float).reshape(-1))
        if axis.shape != t.shape or not np.isfinite(axis).all():
            raise InputError("distance_m must be finite and aligned with t_s", field="distance_m")
        # Standing still adds no samples: keep the last step of every run of equal distance.
        keep = np.r_[np.diff(axis) > 0.0, True]
        axis, x, y, t = axis[keep], x[keep], y[keep], t[keep]
        speed = (axis[-1] - axis[0]) / max(t[-1] - t[0], np.finfo(float).tiny)
        window = config.median_window_s * speed / config.step
    else:
        axis = t
        window = config.median_window_s / config.step
    if axis[-1] - axis[0] < config.step * 2:
        raise InputError(
            "the series span less than two resampling steps", field="series", hint="drive longer"
        )
    grid = np.arange(axis[0], axis[-1], config.step)
    xs, ys = np.interp(grid, axis, x), np.interp(grid, axis, y)
    size = round(float(window)) | 1  # odd, so the window is centred
    if size > 1:
        xs = median_filter(xs, size=size, mode="nearest")
        ys = median_filter(ys, size=size, mode="nearest")
    return xs, ys, float(size)


def _adf_pvalue(series: NDArray[np.float64], max_lag: int) -> float:
    """ADF p-value with the augmentation lag chosen by AIC up to ``max_lag``."""
    from statsmodels.tsa.stattools import adfuller

    if np.ptp(series) == 0.0:
        return 1.0
    lags = max(0, min(max_lag, len(series) // 4))
    return float(adfuller(series, maxlag=lags, result_object=True).pvalue)


def _stationary(
    series: NDArray[np.float64], adf_p: float, config: GrangerConfig
) -> tuple[NDArray[np.float64], int]:
    """Difference a series until the ADF test rejects a unit root (or the limit is hit)."""
    d = 0
    while d < config.max_differences and adf_p >= config.adf_alpha:
        series = np.diff(series)
        d += 1
        adf_p = _adf_pvalue(series, config.max_lag)
    return series, d


def _standardise(a: NDArray[np.float64]) -> NDArray[np.float64]:
    std = a.std()
    return (a - a.mean()) / (std if std > 0.0 else 1.0)


def granger_test(
    cause: ArrayLike,
    effect: ArrayLike,
    t_s: ArrayLike,
    distance_m: ArrayLike | None = None,
    config: GrangerConfig | None = None,
) -> GrangerResult:
    """Test whether ``cause`` Granger-causes ``effect`` (and the reverse).

    Args:
        cause: ``(T,)`` e.g. an alignability metric at the true pose per step. Its sign
            does not matter to the test (low alpha and high std both work).
        effect: ``(T,)`` e.g. the position error per step (m).
        t_s: ``(T,)`` time stamps (s).
        distance_m: ``(T,)`` travelled distance (m), for ``resample='distance'``.
        config: Resampling, filtering, lags and levels.

    Raises:
        InputError: Misaligned or non-finite series, too short a series for one lag,
            or a constant series (nothing to test).
    """
    from statsmodels.tsa.api import VAR
    from statsmodels.tsa.stattools import grangercausalitytests

    config = config or GrangerConfig()
    xs, ys, _ = resample_series(cause, effect, t_s, distance_m, config)
    if np.ptp(xs) == 0.0 or np.ptp(ys) == 0.0:
        raise InputError(
            "a series is constant after filtering, so nothing can cause or be caused",
            field="series",
            hint="drive where the metric or the error varies, or shorten median_window_s",
        )
    adf_x, adf_y = _adf_pvalue(xs, config.max_lag), _adf_pvalue(ys, config.max_lag)
    xs, dx = _stationary(xs, adf_x, config)
    ys, dy = _stationary(ys, adf_y, config)
    # Differencing drops leading samples; keep the two series aligned in time.
    n = min(len(xs), len(ys))
    xs, ys = _standardise(xs[-n:]), _standardise(ys[-n:])
    # Each direction's unrestricted regression has 2 * lag + 1 coefficients.
    max_lag = min(config.max_lag, (len(xs) // MIN_POINTS_PER_COEFFICIENT - 1) // 2)
    if max_lag < 1:
        raise InputError(
            f"{len(xs)} resampled points are too few for a Granger test",
            field="series",
            hint="drive longer or resample with a smaller step",
        )
    data = np.column_stack([ys, xs])
    lag = int(VAR(data).select_order(max_lag).selected_orders[config.lag_criterion])
    lag = min(max(lag, 1), max_lag)
    forward = grangercausalitytests(data, maxlag=max_lag)
    reverse = grangercausalitytests(data[:, ::-1], maxlag=max_lag)
    lags = np.arange(1, max_lag + 1)
    return GrangerResult(
        lags=lags,
        p_values=np.array([forward[k][0][GRANGER_TEST][1] for k in lags]),
        reverse_p_values=np.array([reverse[k][0][GRANGER_TEST][1] for k in lags]),
        lag=lag,
        differences_cause=dx,
        differences_effect=dy,
        adf_p_cause=adf_x,
        adf_p_effect=adf_y,
        n_samples=len(xs),
        alpha=config.alpha,
    )


def auroc(positive: ArrayLike, score: ArrayLike) -> float:
    """ROC-AUC of ``score`` for the boolean labels ``positive``; NaN unless both occur."""
    from sklearn.metrics import roc_auc_score

    y = np.asarray(positive, dtype=bool).reshape(-1)
    if y.all() or not y.any():
        return math.nan
    return float(roc_auc_score(y, np.asarray(score, dtype=float).reshape(-1)))


@dataclass(frozen=True)
class PredictiveScores:
    """How well a metric ranks poses by their localisation error.

    Args:
        spearman_rho: Rank correlation of the badness (metric, negated where higher is
            better) with the error; positive when poor alignability goes with high error.
        spearman_p: Its two-sided p-value.
        auroc: ROC-AUC of the badness for "the error exceeds the threshold within the
            horizon"; NaN when only one class occurs.
        n_positive: Poses of the positive class.
    """

    spearman_rho: float
    spearman_p: float
    auroc: float
    n_positive: int


def predictive_scores(
    metric: ArrayLike,
    error_m: ArrayLike,
    higher_is_better: bool,
    threshold_m: float = 0.3,
    horizon_steps: int = 0,
) -> PredictiveScores:
    """Spearman correlation and ahead-of-time ROC-AUC of a metric against the error.

    Args:
        metric: ``(T,)`` metric per step.
        error_m: ``(T,)`` position error per step (m).
        higher_is_better: True for alpha and overlap, False for stds.
        threshold_m: Error above which a step counts as a failure (m).
        horizon_steps: The label of step ``k`` is whether the error exceeds the threshold
            at any step ``k .. k + horizon``: the metric predicts ahead of time.
    """
    from scipy.stats import spearmanr

    m = np.asarray(metric, dtype=float).reshape(-1)
    e = np.asarray(error_m, dtype=float).reshape(-1)
    if m.shape != e.shape or len(m) < 3 or not (np.isfinite(m).all() and np.isfinite(e).all()):
        raise InputError("need two aligned finite series of 3 or more steps", field="series")
    if horizon_steps < 0:
        raise InputError("must be >= 0", field="horizon_steps")
    badness = -m if higher_is_better else m
    over = e > threshold_m
    if horizon_steps:
        padded = np.r_[over, np.zeros(horizon_steps, bool)]
        windows = np.lib.stride_tricks.sliding_window_view(padded, horizon_steps + 1)
        over = windows.any(axis=1)
    constant = np.ptp(badness) == 0.0 or np.ptp(e) == 0.0
    rho, p = (math.nan, math.nan) if constant else spearmanr(badness, e)
    return PredictiveScores(float(rho), float(p), auroc(over, badness), int(over.sum()))
