"""Today's MCL update (before issue 18), kept here as the baseline of the benchmarks.

:class:`TodayMCL` is :class:`~testbed.localisation.mcl.MonteCarloLocalizer` with the
update path the library had before issue 18 made it lean: filterpy's Python-loop
resamplers seeded through numpy's global RNG, KLD-sampling's bins found by a row-wise
``np.unique``, the motion model and angle wrapping in plain numpy, every pose transformed
to the grid frame, and the weights normalised once per use. The filter's numbers are the
same to rounding (the library's speed-ups keep them within a few ulps); only the time
differs. Not library
code: benchmarks import it to measure "today's" loop in the same run.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numba
import numpy as np
from filterpy.monte_carlo import multinomial_resample, stratified_resample, systematic_resample

from testbed.localisation.clustering import particle_clusters
from testbed.localisation.mcl import SELECTIVE_RESAMPLING_FRACTION, MonteCarloLocalizer
from testbed.localisation.resampling import kld_limit, residual_resample
from testbed.localisation.weights import logsumexp, normalised
from testbed.sim.motion import odometry_increment
from worlds import se2
from worlds.errors import InputError
from worlds.se2 import TWO_PI, as_poses, wrap_scalar

if TYPE_CHECKING:
    from numpy.typing import ArrayLike, NDArray

    from worlds.lidar import Scan

_CUMSUM_GUARD = 1e-12
_LEGACY_SEED_LIMIT = 2**32
_FILTERPY = {
    "systematic": systematic_resample,
    "stratified": stratified_resample,
    "multinomial": multinomial_resample,
}


def wrap_angle(angle_rad):
    """``worlds.se2.wrap_angle`` before issue 18 (wraps every element)."""
    a = np.asarray(angle_rad, dtype=float)
    wrapped = np.pi - np.mod(np.pi - a, TWO_PI)
    wrapped = np.where(wrapped <= -np.pi, wrapped + TWO_PI, wrapped)
    return np.where((a > -np.pi) & (a <= np.pi), a, wrapped)


def draw_indices(weights, m, resampler, rng):
    """The resampler before issue 18: filterpy's loops under a seeded global RNG."""
    if resampler == "residual":
        return residual_resample(weights, m, rng)
    pad = m - len(weights)
    padded = np.concatenate([np.zeros(pad), weights])
    padded[-1] += _CUMSUM_GUARD
    saved = np.random.get_state()  # noqa: NPY002 (restored below)
    try:
        np.random.seed(int(rng.integers(_LEGACY_SEED_LIMIT)))  # noqa: NPY002
        idx = np.asarray(_FILTERPY[resampler](padded), dtype=np.intp) - pad
    finally:
        np.random.set_state(saved)  # noqa: NPY002
    return np.clip(idx, 0, len(weights) - 1)


def kld_count(candidates, config):
    """KLD-sampling's prefix before issue 18: bins found by a row-wise ``np.unique``."""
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
    k = np.cumsum(is_new)
    counts = np.arange(1, len(candidates) + 1)
    enough = np.flatnonzero(counts >= kld_limit(k, config))
    return int(enough[0] + 1) if len(enough) else len(candidates)


def sample_odometry_motion(particles, increment, noise, rng):
    """The motion model before issue 18, in plain numpy."""
    q = np.asarray(particles, dtype=float).reshape(-1, 3)
    rot1, trans, rot2 = (float(v) for v in increment)
    stds = np.array(noise.stds(rot1, trans, rot2))
    e = rng.standard_normal((len(q), 3))
    r1 = rot1 - stds[0] * e[:, 0]
    t = trans - stds[1] * e[:, 1]
    r2 = rot2 - stds[2] * e[:, 2]
    heading = q[:, 2] + r1
    return np.column_stack(
        [q[:, 0] + t * np.cos(heading), q[:, 1] + t * np.sin(heading), wrap_angle(heading + r2)]
    )


def weighted_pose_stats(poses, weights):
    """``clustering.weighted_pose_stats`` before issue 18's last pass, in plain numpy."""
    w = weights / weights.sum()
    yaw = math.atan2(float(w @ np.sin(poses[:, 2])), float(w @ np.cos(poses[:, 2])))
    mean = np.array([float(w @ poses[:, 0]), float(w @ poses[:, 1]), yaw])
    r = poses - mean
    r[:, 2] = se2.wrap_angle(r[:, 2])
    cov = (r * w[:, None]).T @ r
    return mean, 0.5 * (cov + cov.T)


@numba.njit(cache=True)
def today_scan_log_likelihoods(table, resolution_m, poses_grid, points_sensor):
    """Today's likelihood-field kernel (copied from the library before issue 18's last pass)."""
    h, w = table.shape[0] - 2, table.shape[1] - 2
    inv_res = 1.0 / resolution_m
    out = np.empty(poses_grid.shape[0])
    for i in range(poses_grid.shape[0]):
        c = math.cos(poses_grid[i, 2]) * inv_res
        s = math.sin(poses_grid[i, 2]) * inv_res
        x0 = poses_grid[i, 0] * inv_res
        y0 = poses_grid[i, 1] * inv_res
        total = 0.0
        for j in range(points_sensor.shape[0]):
            gx = min(max(x0 + c * points_sensor[j, 0] - s * points_sensor[j, 1], -1.0), w)
            gy = min(max(y0 + s * points_sensor[j, 0] + c * points_sensor[j, 1], -1.0), h)
            total += table[math.floor(gy) + 1, math.floor(gx) + 1]
        out[i] = total
    return out


class TodayMCL(MonteCarloLocalizer):
    """The filter with the update path of before issue 18 (same numbers, more time)."""

    def update(self, odom_pose: ArrayLike, scan: Scan) -> bool:
        """Today's version (copied from the library before issue 18)."""
        if self.n_particles == 0:
            raise RuntimeError("call init_pose() or init_global() before update()")
        try:
            odom = as_poses(odom_pose).reshape(3).copy()
        except ValueError as exc:
            raise InputError(str(exc), field="odom_pose") from None
        if self._odom is None:
            self._odom = odom
            return False
        increment = odometry_increment(self._odom, odom)
        moved = math.hypot(*(odom[:2] - self._odom[:2]))
        turned = abs(wrap_scalar(float(odom[2] - self._odom[2])))
        if moved < self.config.update_min_d and turned < self.config.update_min_a:
            return False
        self._odom = odom
        self._updates += 1
        # 1. Motion: every particle moves by its own noisy copy of the odometry increment.
        self._particles = sample_odometry_motion(self._particles, increment, self._noise, self._rng)
        # 2. Sensor: multiply each weight by p(z | x) (add, in log).
        log_lik = self.log_likelihoods(self._particles, scan) / self.config.squash_factor
        log_prior = self._log_w - logsumexp(self._log_w)
        log_w = log_prior + log_lik
        # 3. Recovery averages (augmented MCL), from the mean likelihood sum(w_prior * p)
        # over the particles that were not injected at the last resampling: counting the
        # random ones would lower the average, raise the injection rate, and spiral into a
        # cloud of random particles while the robot is well localised. (nav2 instead resets
        # both averages after an injection, which then injects only once per kidnapping.)
        tracked = ~self._injected
        if tracked.any():
            self._track_likelihood(logsumexp(log_w[tracked]) - logsumexp(log_prior[tracked]))
        self._log_w = log_w - logsumexp(log_w)
        # 4. The estimate, from this weighted posterior: resampling would only add noise,
        # and the random particles recovery injects are not part of it.
        self._estimate = self._posterior_stats()
        # 5. Resampling with KLD-sampling, when due.
        if self._resampling_due():
            self._resample()
        return True

    def log_likelihoods(self, poses: ArrayLike, scan: Scan) -> NDArray[np.float64]:
        """Today's version (copied from the library before issue 18)."""
        points = self._beam_points(scan)
        poses_grid = self.grid.poses_to_grid_frame(np.asarray(poses, dtype=float).reshape(-1, 3))
        if len(points) == 0:
            return np.zeros(len(poses_grid))
        return today_scan_log_likelihoods(
            self._table, self.grid.resolution_m, np.ascontiguousarray(poses_grid), points
        )

    def _beam_points(self, scan: Scan) -> NDArray[np.float64]:
        """Today's version (copied from the library before issue 18)."""
        n = len(scan.ranges_m)
        if n > self.config.max_beams:
            # nav2's step: (count - 1) / (max_beams - 1), first and last beam included.
            idx = np.unique(np.round(np.linspace(0, n - 1, self.config.max_beams)).astype(int))
        else:
            idx = np.arange(n)
        r, a = scan.ranges_m[idx], scan.angles_rad[idx]
        ok = np.isfinite(r)
        r, a = r[ok], a[ok]
        return np.column_stack([r * np.cos(a), r * np.sin(a)])

    def _resampling_due(self) -> bool:
        """Today's version (copied from the library before issue 18's last pass)."""
        if self._updates % self.config.resample_interval != 0:
            return False
        if not self.config.selective_resampling:
            return True
        w = np.exp(self._log_w)
        n_eff = 1.0 / float(np.dot(w, w))
        return n_eff < SELECTIVE_RESAMPLING_FRACTION * self.n_particles

    def _resample(self) -> None:
        """Today's version (copied from the library before issue 18)."""
        cfg = self.config
        m = cfg.max_particles
        candidates = self._particles[
            draw_indices(normalised(self._log_w), m, cfg.resampler, self._rng)
        ]
        # Systematic and stratified draws come out sorted by particle; a prefix of them
        # would cover only the first particles' share of the weight, so shuffle first.
        candidates = candidates[self._rng.permutation(m)]
        p_inject = self._injection_prob() if cfg.recovery else 0.0
        self.last_injection_prob = p_inject
        if p_inject > 0.0:
            inject = self._rng.random(m) < p_inject
            candidates[inject] = self._random_free_poses(int(inject.sum()))
        n = kld_count(candidates, cfg)
        self._injected = inject[:n] if p_inject > 0.0 else np.zeros(n, dtype=bool)
        self._particles = candidates[:n]
        self._log_w = np.full(n, -math.log(n))

    # ------------------------------------------------------------------- estimate

    def estimate(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Today's version (copied from the library before issue 18)."""
        if self.n_particles == 0:
            raise RuntimeError("call init_pose() or init_global() before estimate()")
        if self._estimate is None:
            self._estimate = self._posterior_stats()
        mean, cov = self._estimate
        return mean.copy(), cov.copy()

    def _posterior_stats(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Today's version (copied from the library before issue 18)."""
        w = normalised(self._log_w)
        if self.config.estimate == "mean":
            return weighted_pose_stats(self._particles, w)
        labels = particle_clusters(
            self._particles, self.config.kld_bin_xy_m, self.config.kld_bin_yaw_rad
        )
        keep = labels == np.argmax(np.bincount(labels, weights=w))
        return weighted_pose_stats(self._particles[keep], w[keep])
