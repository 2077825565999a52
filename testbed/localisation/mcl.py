"""Monte Carlo localisation on an occupancy grid, with nav2 AMCL's parameters.

The filter of Thrun, Burgard and Fox, *Probabilistic Robotics* (chapters 4, 5, 6 and 8):
odometry motion model (table 5.6, :mod:`testbed.sim.motion`), likelihood-field sensor
model (table 6.3, :mod:`~testbed.localisation.sensor_model`), augmented MCL for recovery
(table 8.3) and KLD-sampling for the particle count (Fox 2003,
:mod:`~testbed.localisation.resampling`). The defaults and the parameter names are those
of nav2_amcl (:class:`~testbed.localisation.config.MCLConfig`); where the behaviour
differs from nav2 on purpose the field's or method's docstring says so.

Frames: particles and estimates are poses ``(x, y, yaw)`` in the map (world) frame, in
metres and radians; the odometry poses given to :meth:`MonteCarloLocalizer.update` are in
the odometry frame, and only their differences are used. Scans are in the lidar's frame;
``lidar.mount`` (:class:`~worlds.lidar.LidarSpec`) takes their end points to the robot's.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from testbed.localisation.clustering import heaviest_cluster, weighted_pose_stats
from testbed.localisation.config import MCLConfig
from testbed.localisation.resampling import kld_count, resample_shuffled
from testbed.localisation.sensor_model import (
    CONVERGED_DIST_M,
    beam_end_values,
    beam_model_log_likelihoods,
    beam_skip_log_likelihoods,
    likelihood_at_distance,
    likelihood_field_table,
    scan_log_likelihoods,
)
from testbed.localisation.weights import logsumexp, normalised, weigh
from testbed.sim.motion import increment_between, motion_draws, move_particles
from worlds.errors import InputError
from worlds.grid import OccupancyGrid
from worlds.lidar import LidarSpec, Scan
from worlds.raycast import RayCaster
from worlds.se2 import as_poses, compose, wrap_angle, wrap_scalar

# Selective resampling (Beluga's on_effective_size_drop): resample when the effective
# sample size 1 / sum(w^2) falls below this fraction of the particle count.
SELECTIVE_RESAMPLING_FRACTION = 0.5
# The effective sample size from the normalised weights differs from the one from
# exp(log-weights) (the definition) only by rounding: the evidence's and two sums of
# squares' (at most 2e-12 relative over 3000 random filters of up to 5000 particles and
# log-likelihoods down to -1e4). Within this relative margin of the threshold the
# definition decides.
_N_EFF_MARGIN = 1e-6


class MonteCarloLocalizer:
    """Particle filter localisation on an occupancy grid (nav2 AMCL's algorithm).

    Holds the particles, their log-weights, the last odometry pose and the two
    likelihood averages of augmented MCL; the map is read only through a table built
    once. Call :meth:`init_pose` or :meth:`init_global`, then :meth:`update` with every
    scan.

    Args:
        grid: The map. Free cells (``grid.free``) are where global initialisation and
            recovery put particles.
        lidar: The lidar the scans come from; ``max_range_m`` sets the random-measurement
            density ``z_rand / max_range``.
        config: Filter parameters.
        rng: The only source of randomness (filterpy's global draws are seeded from it).
    """

    def __init__(
        self,
        grid: OccupancyGrid,
        lidar: LidarSpec,
        config: MCLConfig | None = None,
        *,
        rng: np.random.Generator,
    ) -> None:
        self.grid = grid
        self.lidar = lidar
        self.config = MCLConfig() if config is None else config
        self._rng = rng
        self._noise = self.config.odometry_noise
        self._table, _ = likelihood_field_table(grid, self.config, lidar.max_range_m)
        self._origin_is_identity = not np.any(grid.origin)
        self._beam_cache: tuple[NDArray[np.float64], ...] | None = None
        # The beam model's ray caster, for one set of beams (nav2's max_beams of a scan).
        self._beam_caster: tuple[tuple[int, ...], RayCaster] | None = None
        self._free_cells = np.flatnonzero(grid.free.reshape(-1))
        if len(self._free_cells) == 0:
            raise InputError("the map has no free cell to put particles in", field="grid.cells")
        self._particles = np.zeros((0, 3))
        self._log_w = np.zeros(0)
        self._odom: NDArray[np.float64] | None = None
        self._updates = 0
        self._estimate: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
        # Which particles the last resampling injected at random (augmented MCL).
        self._injected = np.zeros(0, dtype=bool)
        # log of augmented MCL's w_slow, w_fast; None until the first sensor update.
        self._log_w_slow: float | None = None
        self._log_w_fast: float | None = None
        self.last_injection_prob = 0.0

    # ------------------------------------------------------------------ state views

    @property
    def particles(self) -> NDArray[np.float64]:
        """``(N, 3)`` particles, map frame (a read-only view)."""
        view = self._particles.view()
        view.setflags(write=False)
        return view

    @property
    def weights(self) -> NDArray[np.float64]:
        """``(N,)`` normalised weights (a new array)."""
        return normalised(self._log_w)

    @property
    def n_particles(self) -> int:
        return len(self._particles)

    # -------------------------------------------------------------- initialisation

    def init_pose(self, pose: ArrayLike, cov: ArrayLike) -> None:
        """Draw ``max_particles`` particles from a Gaussian around a pose.

        Args:
            pose: ``(3,)`` mean ``(x, y, yaw)``, map frame.
            cov: ``(3, 3)`` covariance (m^2, rad^2), symmetric positive semi-definite.
        """
        try:
            mean = as_poses(pose).reshape(3)
        except ValueError as exc:
            raise InputError(str(exc), field="pose") from None
        c = np.asarray(cov, dtype=float)
        if c.shape != (3, 3) or not np.all(np.isfinite(c)) or not np.allclose(c, c.T):
            raise InputError(
                f"must be a finite symmetric (3, 3) matrix, got {c.shape}", field="cov"
            )
        draws = self._rng.multivariate_normal(mean, c, size=self.config.max_particles)
        draws[:, 2] = wrap_angle(draws[:, 2])
        self._reset_particles(draws)

    def init_global(self) -> None:
        """Spread ``max_particles`` particles uniformly over free cells, uniform yaw."""
        self._reset_particles(self._random_free_poses(self.config.max_particles))

    def inject_gaussian(self, pose: ArrayLike, cov: ArrayLike, count: int, share: float) -> None:
        """Add ``count`` particles drawn from a Gaussian around a pose to the current set.

        A relocalisation that keeps the current hypotheses (unlike :meth:`init_pose`): the
        old particles keep their relative weights with ``1 - share`` of the mass, the new
        ones share ``share`` equally, and the next sensor update weighs both; the next
        resampling brings the count back under ``max_particles``. The estimate, the
        odometry origin and the recovery averages are kept until that update.

        Args:
            pose: ``(3,)`` mean ``(x, y, yaw)``, map frame.
            cov: ``(3, 3)`` covariance (m^2, rad^2).
            count: Particles to add.
            share: Their total weight, in ``(0, 1)``.
        """
        draws = self._rng.multivariate_normal(as_poses(pose).reshape(3), cov, size=count)
        draws[:, 2] = wrap_angle(draws[:, 2])
        log_old = self._log_w - logsumexp(self._log_w) + math.log1p(-share)
        self._particles = np.vstack([self._particles, draws])
        self._log_w = np.r_[log_old, np.full(count, math.log(share / count))]
        self._injected = np.r_[np.zeros(len(log_old), dtype=bool), np.ones(count, dtype=bool)]

    def _reset_particles(self, particles: NDArray[np.float64]) -> None:
        """A fresh filter: these particles, equal weights, no odometry origin yet."""
        self._particles = particles
        self._log_w = np.full(len(particles), -math.log(len(particles)))
        self._injected = np.zeros(len(particles), dtype=bool)
        self._odom = None
        self._updates = 0
        self._estimate = None
        self._log_w_slow = self._log_w_fast = None

    def _random_free_poses(self, n: int) -> NDArray[np.float64]:
        """``(n, 3)`` poses uniform over the free cells' area, uniform yaw, map frame."""
        cells = self._free_cells[self._rng.integers(len(self._free_cells), size=n)]
        iy, ix = np.divmod(cells, self.grid.shape[1])
        offsets = self._rng.random((n, 2))
        xy_grid = (np.column_stack([ix, iy]) + offsets) * self.grid.resolution_m
        yaw_grid = self._rng.uniform(-math.pi, math.pi, n)
        poses_grid = np.column_stack([xy_grid, yaw_grid])
        return compose(self.grid.origin, poses_grid)

    # ----------------------------------------------------------------------- filter

    def update(self, odom_pose: ArrayLike, scan: Scan) -> bool:
        """One filter step: motion, sensor, recovery, resampling (nav2's order and gating).

        The first call only stores the odometry pose. Later calls do nothing until the
        odometry has moved ``update_min_d`` or turned ``update_min_a`` since the last
        filter update (nav2 skips the whole update then, sensor included).

        Args:
            odom_pose: ``(3,)`` odometry pose, odometry frame.
            scan: The scan taken at that pose.

        Returns:
            Whether the filter updated.
        """
        if self.n_particles == 0:
            raise RuntimeError("call init_pose() or init_global() before update()")
        try:
            odom = as_poses(odom_pose).reshape(3).copy()
        except ValueError as exc:
            raise InputError(str(exc), field="odom_pose") from None
        if self._odom is None:
            self._odom = odom
            return False
        (x, y, yaw), (x0, y0, yaw0) = odom.tolist(), self._odom.tolist()
        moved = math.hypot(x - x0, y - y0)
        turned = abs(wrap_scalar(yaw - yaw0))
        if moved < self.config.update_min_d and turned < self.config.update_min_a:
            return False
        increment = increment_between(x0, y0, yaw0, x, y, yaw)
        self._odom = odom
        self._updates += 1
        # 1. Motion: every particle moves by its own noisy copy of the odometry increment.
        # 2. Sensor: multiply each weight by p(z | x) (add, in log); then steps 2-4's
        # arithmetic (see weights.weigh): the prior, the posterior, the evidence and the
        # normalised weights.
        draws = motion_draws(self.n_particles, increment, self._noise, self._rng)
        squash, recovery = self.config.squash_factor, self.config.recovery
        if self._origin_is_identity and self.config.plain_likelihood_field:
            # The moved particles are the kernel's grid-frame poses (finite, wrapped): one
            # compiled call, the kernel handing over the cos and sin of their yaws for the
            # estimate.
            self._particles, yaw_trig, rows, log_evidence, log_prior_sum = _move_and_weigh(
                self._particles,
                draws,
                self._table,
                self.grid.resolution_m,
                self._beam_points(scan),
                self._log_w,
                squash,
                recovery,
            )
        else:
            self._particles = move_particles(self._particles, *draws)
            poses_grid = self._to_grid_frame(self._particles, wrapped=True)
            log_lik = self._scan_log_likelihoods(poses_grid, scan, self._particles)
            yaw_trig = None
            rows, log_evidence, log_prior_sum = weigh(self._log_w, log_lik, squash, recovery)
        log_prior, log_w, weights, self._log_w = rows
        # 3. Recovery averages (augmented MCL), from the mean likelihood sum(w_prior * p)
        # over the particles that were not injected at the last resampling: counting the
        # random ones would lower the average, raise the injection rate, and spiral into a
        # cloud of random particles while the robot is well localised. (nav2 instead resets
        # both averages after an injection, which then injects only once per kidnapping.)
        # (Without recovery nothing reads them: skipped, with their sums.)
        if self.config.recovery:
            if not self._injected.any():  # the same sums as over the mask, without copies
                self._track_likelihood(log_evidence - log_prior_sum)
            elif not self._injected.all():
                tracked = ~self._injected
                self._track_likelihood(logsumexp(log_w[tracked]) - logsumexp(log_prior[tracked]))
        # 4. The estimate, from this weighted posterior: resampling would only add noise,
        # and the random particles recovery injects are not part of it.
        self._estimate = self._posterior_stats(weights, yaw_trig)
        # 5. Resampling with KLD-sampling, when due.
        if self._resampling_due(weights):
            self._resample(weights)
        return True

    def log_likelihoods(self, poses: ArrayLike, scan: Scan) -> NDArray[np.float64]:
        """Likelihood-field log-likelihood ``log p(scan | pose)`` of many poses.

        Args:
            poses: ``(N, 3)`` robot poses, map frame.
            scan: Its beams are subsampled evenly to ``max_beams``; invalid ones (inf,
                nan) are then skipped.

        Returns:
            ``(N,)`` sums over the used beams of the per-beam log-likelihoods.
        """
        poses = np.asarray(poses, dtype=float).reshape(-1, 3)
        yaw = poses[:, 2]
        wrapped = np.isfinite(poses).all() and np.all((yaw > -math.pi) & (yaw <= math.pi))
        return self._scan_log_likelihoods(self._to_grid_frame(poses, wrapped), scan, poses)

    def _scan_log_likelihoods(
        self, poses_grid: NDArray[np.float64], scan: Scan, poses: NDArray[np.float64]
    ) -> NDArray:
        """:meth:`log_likelihoods` of ``(N, 3)`` C-contiguous grid-frame poses (the same
        ``poses`` in the map frame) with the configured sensor model."""
        cfg = self.config
        if cfg.laser_model_type == "beam":
            return self._beam_model(poses, scan)
        points = self._beam_points(scan)
        if len(points) == 0:
            return np.zeros(len(poses_grid))
        res = self.grid.resolution_m
        if not cfg.do_beamskip:
            return scan_log_likelihoods(self._table, res, poses_grid, points)
        values = beam_end_values(self._table, res, poses_grid, points)
        spread = np.abs(poses[:, :2] - poses[:, :2].mean(axis=0))
        converged = bool(np.all(spread < CONVERGED_DIST_M))
        near = likelihood_at_distance(cfg, cfg.beam_skip_distance, self.lidar.max_range_m)
        return beam_skip_log_likelihoods(values, cfg, near, converged)

    def _beam_model(self, poses: NDArray[np.float64], scan: Scan) -> NDArray[np.float64]:
        """The beam model's log-likelihoods of ``(N, 3)`` map-frame poses: the subsampled
        beams that returned a range or no return (dropouts skipped), cast from each pose."""
        idx, _, _ = self._beam_geometry(scan.angles_rad)
        observed = scan.ranges_m[idx]
        used = ~np.isnan(observed)
        key = tuple(idx[used].tolist())
        if self._beam_caster is None or self._beam_caster[0] != key:
            caster = RayCaster(self.grid, self.lidar, scan.angles_rad[idx[used]])
            self._beam_caster = (key, caster)
        expected = self._beam_caster[1].cast(poses).reshape(len(poses), -1)
        return beam_model_log_likelihoods(
            expected, observed[used], self.config, self.lidar.max_range_m
        )

    def _to_grid_frame(self, poses: NDArray[np.float64], wrapped: bool) -> NDArray[np.float64]:
        """``(N, 3)`` map-frame poses in the grid frame, C-contiguous.

        A grid at the map origin skips the transform for finite poses with yaw in
        (-pi, pi] (``wrapped``): composing with the identity returns them bit for bit.
        """
        if self._origin_is_identity and wrapped:
            return np.ascontiguousarray(poses)
        return np.ascontiguousarray(self.grid.poses_to_grid_frame(poses))

    def _beam_points(self, scan: Scan) -> NDArray[np.float64]:
        """``(B, 2)`` base-frame end points of the evenly subsampled, valid beams (through
        the lidar's mount; the sensor frame itself for a lidar at the robot's centre)."""
        idx, cos_a, sin_a = self._beam_geometry(scan.angles_rad)
        return self.lidar.to_base(_valid_end_points(scan.ranges_m, idx, cos_a, sin_a))

    def _beam_geometry(
        self, angles_rad: NDArray[np.float64]
    ) -> tuple[NDArray[np.intp], NDArray[np.float64], NDArray[np.float64]]:
        """The subsampled beams' indices and the cos and sin of their angles, kept for the
        next scan with the same angles (every scan of one lidar)."""
        cached = self._beam_cache
        if cached is not None and np.array_equal(cached[0], angles_rad):
            return cached[1:]
        n = len(angles_rad)
        if n > self.config.max_beams:
            # nav2's step: (count - 1) / (max_beams - 1), first and last beam included.
            idx = np.unique(np.round(np.linspace(0, n - 1, self.config.max_beams)).astype(int))
        else:
            idx = np.arange(n)
        a = angles_rad[idx]
        self._beam_cache = (angles_rad.copy(), idx, np.cos(a), np.sin(a))
        return self._beam_cache[1:]

    def _track_likelihood(self, log_w_avg: float) -> None:
        """Augmented MCL's averages, ``w <- w + alpha (w_avg - w)``, kept as logarithms."""
        cfg = self.config
        if not cfg.recovery or not math.isfinite(log_w_avg):
            return
        if self._log_w_slow is None or self._log_w_fast is None:
            self._log_w_slow = self._log_w_fast = log_w_avg
            return
        self._log_w_slow = float(
            np.logaddexp(
                math.log1p(-cfg.recovery_alpha_slow) + self._log_w_slow,
                math.log(cfg.recovery_alpha_slow) + log_w_avg,
            )
        )
        self._log_w_fast = float(
            np.logaddexp(
                math.log1p(-cfg.recovery_alpha_fast) + self._log_w_fast,
                math.log(cfg.recovery_alpha_fast) + log_w_avg,
            )
        )

    def _injection_prob(self) -> float:
        """``max(0, 1 - w_fast / w_slow)``: the share of random particles to inject."""
        if self._log_w_slow is None or self._log_w_fast is None:
            return 0.0
        return max(0.0, -math.expm1(self._log_w_fast - self._log_w_slow))

    def _resampling_due(self, weights: NDArray[np.float64]) -> bool:
        """Every ``resample_interval``-th update; with selective resampling, only when the
        effective sample size ``1 / sum(w^2)``, ``w = exp(log_w)``, is below
        :data:`SELECTIVE_RESAMPLING_FRACTION` of the count. Judged from the normalised
        ``weights`` (the same answer, see :data:`_N_EFF_MARGIN`) unless too close to call."""
        if self._updates % self.config.resample_interval != 0:
            return False
        if not self.config.selective_resampling:
            return True
        threshold = SELECTIVE_RESAMPLING_FRACTION * self.n_particles
        n_eff = 1.0 / float(np.dot(weights, weights))
        if abs(n_eff - threshold) > _N_EFF_MARGIN * threshold:  # False for nan
            return n_eff < threshold
        w = np.exp(self._log_w)
        return 1.0 / float(np.dot(w, w)) < threshold

    def _resample(self, weights: NDArray[np.float64]) -> None:
        """Draw the new set from the normalised ``weights``: resample, inject random
        particles, keep the KLD prefix."""
        cfg = self.config
        m = cfg.max_particles
        # Systematic and stratified draws come out sorted by particle; a prefix of them
        # would cover only the first particles' share of the weight, so shuffle first.
        candidates = resample_shuffled(self._particles, weights, m, cfg.resampler, self._rng)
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
        """Mean and covariance of all particles, or of the heaviest cluster (``estimate``).

        For ``cluster``, particles are clustered by their KLD histogram bins (``kld_bin_xy_m``,
        ``kld_bin_yaw_rad``; bins touching in x, y or yaw, yaw wrapping around, belong to
        one cluster), and the cluster with the largest total weight gives the estimate, as
        nav2_amcl does. A single weighted mean over a multi-modal cloud (during global
        localisation, or after recovery injected random particles) would lie between the
        modes, where no particle is. Computed once per filter update, from the weighted
        particles before resampling (nav2 takes them after, random injections included).

        Returns:
            ``(3,)`` mean ``(x, y, yaw)``, map frame, yaw the weighted circular mean; and
            ``(3, 3)`` weighted covariance (m^2, rad^2) with yaw residuals wrapped to
            (-pi, pi] around that mean.
        """
        if self.n_particles == 0:
            raise RuntimeError("call init_pose() or init_global() before estimate()")
        if self._estimate is None:
            self._estimate = self._posterior_stats(normalised(self._log_w))
        mean, cov = self._estimate
        return mean.copy(), cov.copy()

    def _posterior_stats(
        self, w: NDArray[np.float64], yaw_trig: NDArray[np.float64] | None = None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Mean and covariance of the particles weighted by the normalised ``w``, or of
        their heaviest cluster; ``yaw_trig``: ``(2, N)`` cos and sin of their yaws, if known."""
        trig = (None, None) if yaw_trig is None else (yaw_trig[0], yaw_trig[1])
        if self.config.estimate == "mean":
            return weighted_pose_stats(self._particles, w, *trig)
        keep = heaviest_cluster(
            self._particles, w, self.config.kld_bin_xy_m, self.config.kld_bin_yaw_rad
        )
        if yaw_trig is not None:
            trig = (trig[0][keep], trig[1][keep])
        return weighted_pose_stats(self._particles[keep], w[keep], *trig)


@numba.njit(cache=True)
def _move_and_weigh(particles, draws, table, resolution_m, points, log_w, squash, prior_sum):
    """Motion (``draws`` from :func:`~testbed.sim.motion.motion_draws`), the sensor kernel on
    the moved particles as grid-frame poses and :func:`~testbed.localisation.weights.weigh`,
    in one compiled call: the moved particles, the ``(2, N)`` cos and sin of their yaws, and
    ``weigh``'s three values (no beams: every log-likelihood 0, as the kernel sums none)."""
    moved = move_particles(particles, *draws)
    yaw_trig = np.empty((2, moved.shape[0]))
    log_lik = scan_log_likelihoods(table, resolution_m, moved, points, yaw_trig)
    return (moved, yaw_trig, *weigh(log_w, log_lik, squash, prior_sum))


@numba.njit(cache=True)
def _valid_end_points(ranges, idx, cos_a, sin_a):
    """``(B, 2)`` end points ``(r cos a, r sin a)`` of the beams ``idx`` with a finite range."""
    out = np.empty((idx.shape[0], 2))
    b = 0
    for k in range(idx.shape[0]):
        r = ranges[idx[k]]
        if math.isfinite(r):
            out[b, 0] = r * cos_a[k]
            out[b, 1] = r * sin_a[k]
            b += 1
    return out[:b]
