"""The flow model of a cell: a semi-wrapped Gaussian mixture over (heading, speed), CLiFF-style.

Kucner et al. (RA-L 2017) fit, per location, a mixture of Gaussians over ``(theta, rho)``
whose heading axis is wrapped onto the circle: ``p(theta, rho) = sum_k pi_k sum_w
N((theta + 2 pi w, rho); mu_k, Sigma_k)`` over windings ``w`` (their ``wind`` of 1: ``w`` in
``{-1, 0, 1}``). The number of components comes from mean shift, then EM fits them. Here,
for every cell at once (arrays over samples, a loop over EM iterations, components and
windings only):

1. **Modes** (:func:`heading_modes`): mean shift on the heading's kernel density, binned:
   the duration-weighted heading histogram of each cell on :data:`MODE_BINS` bins,
   smoothed by a wrapped Gaussian kernel of :data:`MODE_BANDWIDTH_RAD`; its local maxima
   holding at least :data:`MIN_MODE_SHARE` of the cell are the fixed points mean shift
   climbs to (to a bin's width), at most ``max_components`` of them, strongest first.
   Binned mean shift is the textbook shortcut to per-sample mean shift (whose cost grows
   with the square of a busy cell's samples); it looks for modes in heading only, so two
   flows in one direction at different speeds start as one component.
2. **EM** (:func:`fit_mixture`): each mode seeds a component (its heading, the mean speed of
   the samples within a bandwidth of it); :data:`EM_ITERATIONS` rounds of wrapped EM with
   samples weighted by the time they stand for; covariances floored at
   :data:`MIN_HEADING_STD_RAD` / :data:`MIN_SPEED_STD_MPS` so a perfectly regular lane
   stays a proper density; components whose weight falls below :data:`MIN_WEIGHT` drop out.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

# Heading bins of the binned mean shift: 10 degrees, fine against the kernel below.
MODE_BINS = 36
# Kernel bandwidth of the heading density (rad): about 20 degrees, so walkers weaving
# around a lane's direction make one mode and a crossing at 45 degrees makes two.
MODE_BANDWIDTH_RAD = math.radians(20.0)
# A mode holding less of the cell's time than this is noise, not a flow.
MIN_MODE_SHARE = 0.1
# Wrapped EM rounds; the seeds start near the optimum, so few are needed.
EM_ITERATIONS = 20
# Windings summed in the wrapped density (CLiFF's wind = 1).
WINDINGS = (-1, 0, 1)
# Floors of the component spread: a lane of identical walkers is still a density.
MIN_HEADING_STD_RAD = 0.05
MIN_SPEED_STD_MPS = 0.05
# Components lighter than this after EM are dropped (their weight goes to the others).
MIN_WEIGHT = 0.05
TWO_PI = 2.0 * math.pi


def wrap(angle: NDArray) -> NDArray:
    """Angles to ``[-pi, pi)``."""
    return (np.asarray(angle) + math.pi) % TWO_PI - math.pi


def heading_modes(
    cell: NDArray[np.int64],
    heading_rad: NDArray[np.float64],
    weight: NDArray[np.float64],
    n_cells: int,
    max_components: int,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Heading modes of each cell's samples (binned mean shift, see the module docstring).

    Args:
        cell: ``(S,)`` cell index of each sample in ``[0, n_cells)``.
        heading_rad: ``(S,)`` headings.
        weight: ``(S,)`` sample weights (durations, s).
        n_cells: Number of cells.
        max_components: Most modes kept per cell.

    Returns:
        ``(n_cells, max_components)`` mode headings, strongest first, and which are set.
    """
    width = TWO_PI / MODE_BINS
    b = np.floor((wrap(heading_rad) + math.pi) / width).astype(np.int64) % MODE_BINS
    hist = np.bincount(cell * MODE_BINS + b, weight, n_cells * MODE_BINS).reshape(
        n_cells, MODE_BINS
    )
    offsets = np.arange(MODE_BINS) - MODE_BINS // 2
    kernel = np.exp(-0.5 * (offsets * width / MODE_BANDWIDTH_RAD) ** 2)
    # Circular convolution over the bins, all cells at once.
    density = np.real(
        np.fft.ifft(np.fft.fft(hist, axis=1) * np.fft.fft(np.roll(kernel, -MODE_BINS // 2)))
    )
    left, right = np.roll(density, 1, axis=1), np.roll(density, -1, axis=1)
    share = hist.sum(axis=1, keepdims=True)
    # A mode's share: the cell's time within one bandwidth of it.
    near = np.abs(offsets) * width <= MODE_BANDWIDTH_RAD
    mass = np.real(
        np.fft.ifft(np.fft.fft(hist, axis=1) * np.fft.fft(np.roll(near * 1.0, -MODE_BINS // 2)))
    )
    peak = (density > left) & (density >= right) & (mass >= MIN_MODE_SHARE * share)
    score = np.where(peak, density, -np.inf)
    order = np.argsort(-score, axis=1, kind="stable")[:, :max_components]
    found = np.take_along_axis(score, order, axis=1) > -np.inf
    centres = -math.pi + (order + 0.5) * width
    return centres, found


def fit_mixture(
    cell: NDArray[np.int64],
    heading_rad: NDArray[np.float64],
    speed_mps: NDArray[np.float64],
    weight: NDArray[np.float64],
    n_cells: int,
    max_components: int,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Semi-wrapped Gaussian mixtures over (heading, speed), one per cell, fitted together.

    Args:
        cell: ``(S,)`` cell index of each sample in ``[0, n_cells)``.
        heading_rad: ``(S,)`` headings.
        speed_mps: ``(S,)`` speeds (m/s).
        weight: ``(S,)`` sample weights (durations, s), ``> 0``.
        n_cells: Number of cells.
        max_components: Most components per cell.

    Returns:
        ``weights (n_cells, K)`` (rows sum to 1 where a cell has components, else 0),
        ``means (n_cells, K, 2)`` as ``(heading in [-pi, pi), speed)`` and
        ``covs (n_cells, K, 2, 2)``; unused components have weight 0, strongest first.
    """
    k_max = max_components
    modes, found = heading_modes(cell, heading_rad, weight, n_cells, k_max)
    mean = np.zeros((n_cells, k_max, 2))
    mean[..., 0] = modes
    total = np.bincount(cell, weight, n_cells)
    for k in range(k_max):
        near = np.abs(wrap(heading_rad - modes[cell, k])) <= MODE_BANDWIDTH_RAD
        w = weight * near
        n = np.bincount(cell, w, n_cells)
        mean[:, k, 1] = np.bincount(cell, w * speed_mps, n_cells) / np.maximum(n, 1e-300)
    pi = np.where(found, 1.0, 0.0)
    pi /= np.maximum(pi.sum(axis=1, keepdims=True), 1e-300)
    cov = np.zeros((n_cells, k_max, 2, 2))
    cov[..., 0, 0] = (MODE_BANDWIDTH_RAD) ** 2
    cov[..., 1, 1] = 0.25**2
    floor = np.diag([MIN_HEADING_STD_RAD**2, MIN_SPEED_STD_MPS**2])
    for _ in range(EM_ITERATIONS):
        resp, dev = _responsibilities(cell, heading_rad, speed_mps, pi, mean, cov)
        r_w = resp * weight[:, None, None]
        n = np.stack([np.bincount(cell, r_w[:, k].sum(axis=1), n_cells) for k in range(k_max)], 1)
        safe = np.maximum(n, 1e-300)
        for k in range(k_max):
            # Mean shift of the unwrapped heading and the speed, then the spread about it.
            dth = np.bincount(cell, (r_w[:, k] * dev[:, k, :, 0]).sum(axis=1), n_cells) / safe[:, k]
            r_k = r_w[:, k].sum(axis=1)
            dsp = np.bincount(cell, r_k * dev[:, k, 0, 1], n_cells) / safe[:, k]
            e_th = dev[:, k, :, 0] - dth[cell, None]
            e_sp = dev[:, k, 0, 1] - dsp[cell]
            s_tt = np.bincount(cell, (r_w[:, k] * e_th**2).sum(axis=1), n_cells)
            s_ts = np.bincount(cell, (r_w[:, k] * e_th).sum(axis=1) * e_sp, n_cells)
            s_ss = np.bincount(cell, r_k * e_sp**2, n_cells)
            mean[:, k, 0] = wrap(mean[:, k, 0] + dth)
            mean[:, k, 1] += dsp
            spread = np.stack([s_tt, s_ts, s_ts, s_ss], -1).reshape(-1, 2, 2)
            cov[:, k] = spread / safe[:, k, None, None] + floor
        pi = np.where(pi > 0.0, n / np.maximum(total, 1e-300)[:, None], 0.0)
        pi = np.where(pi >= MIN_WEIGHT, pi, 0.0)
        pi /= np.maximum(pi.sum(axis=1, keepdims=True), 1e-300)
    order = np.argsort(-pi, axis=1, kind="stable")
    pi = np.take_along_axis(pi, order, axis=1)
    mean = np.take_along_axis(mean, order[..., None], axis=1)
    cov = np.take_along_axis(cov, order[..., None, None], axis=1)
    mean[pi == 0.0] = 0.0
    cov[pi == 0.0] = 0.0
    return pi, mean, cov


def _responsibilities(cell, heading, speed, pi, mean, cov):
    """E-step: ``(S, K, W)`` responsibilities over components and windings, and the
    ``(S, K, W, 2)`` deviations ``(theta + 2 pi w - mu_theta, rho - mu_rho)``."""
    windings = np.array(WINDINGS) * TWO_PI
    mu = mean[cell]  # (S, K, 2)
    c = cov[cell]  # (S, K, 2, 2)
    d_th = wrap(heading[:, None] - mu[..., 0])[..., None] + windings  # (S, K, W)
    d_sp = (speed[:, None] - mu[..., 1])[..., None] * np.ones(len(WINDINGS))
    det = c[..., 0, 0] * c[..., 1, 1] - c[..., 0, 1] * c[..., 1, 0]
    inv_a = (c[..., 1, 1] / det)[..., None]
    inv_b = (-c[..., 0, 1] / det)[..., None]
    inv_d = (c[..., 0, 0] / det)[..., None]
    maha = inv_a * d_th**2 + 2.0 * inv_b * d_th * d_sp + inv_d * d_sp**2
    with np.errstate(divide="ignore"):
        log_p = np.log(pi[cell])[..., None] - 0.5 * maha - 0.5 * np.log(det)[..., None]
    log_p = np.where(np.isfinite(log_p), log_p, -np.inf)
    top = log_p.max(axis=(1, 2), keepdims=True)
    p = np.exp(log_p - np.where(np.isfinite(top), top, 0.0))
    resp = p / np.maximum(p.sum(axis=(1, 2), keepdims=True), 1e-300)
    return resp, np.stack([d_th, d_sp], -1)
