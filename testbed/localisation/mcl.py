"""Monte Carlo localisation on an occupancy grid, with nav2 AMCL's parameters.

The filter of Thrun, Burgard and Fox, *Probabilistic Robotics* (chapters 4, 5, 6 and 8):
odometry motion model (table 5.6), likelihood-field sensor model (table 6.3), augmented
MCL for recovery (table 8.3) and KLD-sampling for the particle count (Fox 2003). The
defaults and the parameter names are those of nav2_amcl, so a nav2 YAML maps onto
:class:`MCLConfig` key for key; where the behaviour differs from nav2 on purpose the
field's or method's docstring says so.

Frames: particles and estimates are poses ``(x, y, yaw)`` in the map (world) frame, in
metres and radians; the odometry poses given to :meth:`MonteCarloLocalizer.update` are in
the odometry frame, and only their differences are used. The lidar sits at the robot's
centre facing its heading (:class:`~worlds.lidar.LidarSpec`).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from filterpy.monte_carlo import multinomial_resample, stratified_resample, systematic_resample
from numpy.typing import ArrayLike, NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from testbed.records import config_from_dict
from testbed.sim.motion import OdometryNoise, odometry_increment, sample_odometry_motion
from worlds.errors import InputError
from worlds.grid import OccupancyGrid
from worlds.lidar import LidarSpec, Scan
from worlds.se2 import as_poses, compose, wrap_angle, wrap_scalar

# The resamplers :class:`MCLConfig` accepts.
RESAMPLERS = ("systematic", "stratified", "residual", "multinomial")

# What :meth:`MonteCarloLocalizer.estimate` reports: the weighted mean of all particles, or
# that of the heaviest cluster (nav2's published pose).
ESTIMATES = ("mean", "cluster")

# Selective resampling (Beluga's on_effective_size_drop): resample when the effective
# sample size 1 / sum(w^2) falls below this fraction of the particle count.
SELECTIVE_RESAMPLING_FRACTION = 0.5

# A floor on per-cell log-likelihoods, so that z_rand = 0 with a far max_dist cannot give
# log(0) = -inf (which would make every weight nan once all particles share it).
_LOG_LIKELIHOOD_FLOOR = math.log(np.finfo(float).tiny)

# Added to the last weight before a filterpy resampler: its loop walks the cumulative sum
# until ``position < cumsum[j]`` and runs off the end (IndexError) when rounding leaves
# cumsum[-1] a hair below 1 while the last position rounds to 1. 1e-12 is far above the
# ~N * 1e-16 rounding of a cumulative sum and far below any weight that matters.
_CUMSUM_GUARD = 1e-12

# Legacy numpy seeds are 32-bit.
_LEGACY_SEED_LIMIT = 2**32

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class MCLConfig:
    """Parameters of the Monte Carlo localiser; defaults and names follow nav2_amcl.

    Args:
        min_particles: Fewest particles KLD-sampling may keep (nav2 ``min_particles``).
        max_particles: Most particles; also the count of a fresh initialisation
            (nav2 ``max_particles``).
        z_hit: Weight of the Gaussian hit component of the likelihood field (``z_hit``).
        z_rand: Weight of the uniform random-measurement component (``z_rand``); spread
            over the lidar's maximum range.
        sigma_hit: Standard deviation of the hit Gaussian (m) (``sigma_hit``).
        laser_likelihood_max_dist: Distances to the nearest obstacle are clamped here (m);
            end points outside the map count as this far (``laser_likelihood_max_dist``).
        max_beams: Beams used per scan, picked evenly over the scan (``max_beams``).
        squash_factor: The sensor update multiplies weights by ``p(z | x) ** (1 /
            squash_factor)`` (MIT RACECAR particle_filter's ``squash_factor``, 2.2 there;
            nav2 has none, i.e. 1). The product over beams treats them as independent,
            which they are not, and is so peaked that a global initialisation collapses
            onto the best of a sparse cloud after one update.
        alpha1: Rotation noise from rotation, rad^2 / rad^2 (``alpha1``).
        alpha2: Rotation noise from translation, rad^2 / m^2 (``alpha2``).
        alpha3: Translation noise from translation, m^2 / m^2 (``alpha3``).
        alpha4: Translation noise from rotation, m^2 / rad^2 (``alpha4``). nav2's 0.2
            each is kept although our simulator's odometry is less noisy
            (:class:`~testbed.sim.motion.OdometryNoise`): a filter tuned on the simulator's
            exact noise would be over-confident on a real base.
        update_min_d: Odometry travel (m, Euclidean) before the filter updates
            (``update_min_d``). nav2 compares ``|dx|`` and ``|dy|`` separately, so a
            diagonal move needs up to 1.41 times this there.
        update_min_a: Odometry turn (rad) before the filter updates (``update_min_a``).
        resample_interval: Resample at most every this many filter updates
            (``resample_interval``).
        selective_resampling: Resample only when the effective sample size drops below
            half the particle count (Beluga's ``on_effective_size_drop``; nav2 has no
            such option and resamples every ``resample_interval`` updates).
        pf_err: KLD-sampling's bound on the KL divergence (``pf_err``).
        pf_z: KLD-sampling's upper standard-normal quantile ``z_(1-delta)`` (``pf_z``).
            nav2 ships 0.99, which reads like a probability but enters Fox's formula as
            a z-value, i.e. about 84 % confidence; Beluga's benchmarks use 3.0 (99.87 %).
            We keep nav2's 0.99 so that a nav2 configuration gives the same particle
            counts here; set 2.33 for the 99 % the nav2 docs suggest. Below ~500
            occupied bins either value is clamped by ``min_particles`` anyway.
        kld_bin_xy_m: KLD histogram bin side in x and y (m); Beluga's
            ``spatial_resolution_x/y``, fixed at 0.5 m in nav2.
        kld_bin_yaw_rad: KLD histogram bin width in yaw (rad); Beluga's
            ``spatial_resolution_theta``, fixed at 10 degrees in nav2.
        recovery_alpha_slow: Decay of the slow average likelihood of augmented MCL
            (``recovery_alpha_slow``); 0 with ``recovery_alpha_fast`` 0 turns recovery off
            (nav2's default; its docs suggest 0.001).
        recovery_alpha_fast: Decay of the fast average (``recovery_alpha_fast``; nav2 docs
            suggest 0.1).
        estimate: ``mean`` (default): the weighted mean of all particles; ``cluster``: that
            of the heaviest cluster of touching KLD bins, as nav2 publishes it. A mean over
            a multi-modal cloud (global localisation, injected random particles) lies
            between the modes; but the heaviest cluster jumps when an uncertain cloud
            fragments: along a warehouse aisle seen with a 6 m lidar it picked a fragment
            facing the wrong way and the robot drove into a shelf, where the mean gives
            0.4 m of error. Hence ``mean`` for tracking and ``cluster`` in
            :data:`GLOBAL_LOCALISATION`.
        resampler: ``systematic`` (default), ``stratified``, ``multinomial`` (filterpy)
            or ``residual`` (our own: filterpy 2.0's ``residual_resample`` subtracts the
            copy counts from the weights instead of from ``N * w`` and never draws the
            light particles).
    """

    min_particles: int = 500
    max_particles: int = 2000
    z_hit: float = 0.5
    z_rand: float = 0.5
    sigma_hit: float = 0.2
    laser_likelihood_max_dist: float = 2.0
    max_beams: int = 60
    squash_factor: float = 1.0
    alpha1: float = 0.2
    alpha2: float = 0.2
    alpha3: float = 0.2
    alpha4: float = 0.2
    update_min_d: float = 0.25
    update_min_a: float = 0.2
    resample_interval: int = 1
    selective_resampling: bool = True
    pf_err: float = 0.05
    pf_z: float = 0.99
    kld_bin_xy_m: float = 0.5
    kld_bin_yaw_rad: float = math.radians(10.0)
    recovery_alpha_slow: float = 0.0
    recovery_alpha_fast: float = 0.0
    estimate: str = "mean"
    resampler: str = "systematic"

    def __post_init__(self) -> None:
        for name in ("min_particles", "max_particles", "max_beams", "resample_interval"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
                _fail(name, f"must be a positive integer, got {value!r}")
        floats = {
            "z_hit": ">= 0",
            "z_rand": ">= 0",
            "sigma_hit": "> 0",
            "squash_factor": "> 0",
            "laser_likelihood_max_dist": "> 0",
            "alpha1": ">= 0",
            "alpha2": ">= 0",
            "alpha3": ">= 0",
            "alpha4": ">= 0",
            "update_min_d": ">= 0",
            "update_min_a": ">= 0",
            "pf_z": "> 0",
            "kld_bin_xy_m": "> 0",
            "kld_bin_yaw_rad": "> 0",
            "recovery_alpha_slow": ">= 0",
            "recovery_alpha_fast": ">= 0",
        }
        for name, rule in floats.items():
            value = getattr(self, name)
            ok = (
                isinstance(value, int | float | np.floating | np.integer)
                and not isinstance(value, bool)
                and math.isfinite(value)
                and (value > 0.0 if rule == "> 0" else value >= 0.0)
            )
            if not ok:
                _fail(name, f"must be a finite number {rule}, got {value!r}")
        if self.min_particles > self.max_particles:
            _fail(
                "min_particles",
                f"min_particles ({self.min_particles}) exceeds max_particles "
                f"({self.max_particles})",
            )
        if not self.z_hit + self.z_rand > 0.0:
            _fail("z_hit", "z_hit + z_rand must be positive", hint="nav2 uses 0.5 and 0.5")
        if not 0.0 < self.pf_err < 1.0:
            _fail("pf_err", f"must lie in (0, 1), got {self.pf_err!r}")
        if not isinstance(self.selective_resampling, bool):
            _fail(
                "selective_resampling", f"must be true or false, got {self.selective_resampling!r}"
            )
        slow, fast = self.recovery_alpha_slow, self.recovery_alpha_fast
        if fast > 1.0 or slow > 1.0:
            _fail("recovery_alpha_fast" if fast > 1.0 else "recovery_alpha_slow", "must be <= 1")
        if (slow == 0.0) != (fast == 0.0) or (slow > 0.0 and not slow < fast):
            _fail(
                "recovery_alpha_slow",
                f"need both recovery alphas 0 (off) or 0 < slow < fast, got {slow!r}, {fast!r}",
                hint="nav2 docs suggest recovery_alpha_slow 0.001, recovery_alpha_fast 0.1",
            )
        if self.estimate not in ESTIMATES:
            _fail("estimate", f"unknown estimate {self.estimate!r}", hint=f"use one of {ESTIMATES}")
        if self.resampler not in RESAMPLERS:
            _fail(
                "resampler",
                f"unknown resampler {self.resampler!r}",
                hint=f"use one of {RESAMPLERS}",
            )

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> MCLConfig:
        """A config from a mapping (a YAML section); missing keys keep their defaults.

        Raises:
            InputError: A key that is no parameter (field ``mcl.<key>``) or a bad value.
        """
        return config_from_dict(cls, values, "mcl")

    @property
    def odometry_noise(self) -> OdometryNoise:
        """The motion model's noise, ``alpha1..alpha4``."""
        return OdometryNoise(self.alpha1, self.alpha2, self.alpha3, self.alpha4)

    @property
    def recovery(self) -> bool:
        """Whether augmented MCL injects random particles."""
        return self.recovery_alpha_fast > 0.0


# Global localisation and kidnap recovery in a building the size of the shipped warehouse
# (~900 m^2 free): a cloud dense enough to put particles near the truth (KLD-sampling
# shrinks it to min_particles once it has converged), weights squashed so the first updates
# do not collapse it onto a look-alike pose, and augmented-MCL recovery on (the nav2 docs'
# alphas). Measured: 4 of 5 seeds converge within 30 updates from a uniform start.
GLOBAL_LOCALISATION = MCLConfig(
    max_particles=100_000,
    squash_factor=10.0,
    recovery_alpha_slow=0.001,
    recovery_alpha_fast=0.1,
    estimate="cluster",
)


def _fail(name: str, problem: str, hint: str | None = None) -> None:
    raise InputError(problem, field=f"mcl.{name}", hint=hint)


def likelihood_field_table(
    grid: OccupancyGrid, config: MCLConfig, max_range_m: float
) -> tuple[NDArray[np.float64], float]:
    """Per-cell log-likelihood of a beam end point (Probabilistic Robotics, table 6.3).

    ``log(z_hit * N(d; 0, sigma_hit) + z_rand / max_range)`` with ``d`` the distance from
    the cell centre to the nearest occupied cell centre, clamped to
    ``laser_likelihood_max_dist``.

    Args:
        grid: The map; its (cached) distance field is used.
        config: ``z_hit``, ``z_rand``, ``sigma_hit``, ``laser_likelihood_max_dist``.
        max_range_m: The lidar's maximum range (m), the support of ``z_rand``.

    Returns:
        ``(H + 2, W + 2)`` table: the grid's cells in ``[1:-1, 1:-1]`` and a one-cell
        border holding the value of an end point outside the map (the clamped distance),
        so that a lookup clips its indices to ``[-1, W]`` and adds one instead of masking;
        and that outside value.
    """
    sigma = config.sigma_hit
    d = np.minimum(grid.distance_field, config.laser_likelihood_max_dist)
    gauss = np.exp(-0.5 * (d / sigma) ** 2) / (math.sqrt(2.0 * math.pi) * sigma)
    table = np.log(config.z_hit * gauss + config.z_rand / max_range_m)
    d_out = config.laser_likelihood_max_dist
    gauss_out = math.exp(-0.5 * (d_out / sigma) ** 2) / (math.sqrt(2.0 * math.pi) * sigma)
    z_out = config.z_hit * gauss_out + config.z_rand / max_range_m
    outside = math.log(z_out) if z_out > 0.0 else _LOG_LIKELIHOOD_FLOOR
    padded = np.pad(np.maximum(table, _LOG_LIKELIHOOD_FLOOR), 1, constant_values=outside)
    padded.setflags(write=False)
    return padded, outside


@numba.njit(cache=True)
def scan_log_likelihoods(
    table: NDArray[np.float64],
    resolution_m: float,
    poses_grid: NDArray[np.float64],
    points_sensor: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Sum over beams of the log-likelihood of each beam's end point, for every pose.

    The hot kernel: one table lookup per particle and beam. Compiled with numba, it runs
    about 6x faster than the same gather in numpy (0.2 vs 1.3 us per particle at 60
    beams, 2000 particles), which would spend its time on ``(N, B)`` temporaries.

    Args:
        table: ``(H + 2, W + 2)`` padded table from :func:`likelihood_field_table`.
        resolution_m: Cell side (m).
        poses_grid: ``(N, 3)`` sensor poses in the grid frame (origin at cell (0, 0)'s
            lower-left corner, axes along the grid), m, m, rad; finite.
        points_sensor: ``(B, 2)`` valid beam end points in the sensor frame (m).

    Returns:
        ``(N,)`` log-likelihoods ``log p(z | x)`` (the product of beam likelihoods).
    """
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
            # End point in cell units; the clip sends everything outside the map into
            # the table's border (and keeps the float-to-int conversion in range).
            gx = min(max(x0 + c * points_sensor[j, 0] - s * points_sensor[j, 1], -1.0), w)
            gy = min(max(y0 + s * points_sensor[j, 0] + c * points_sensor[j, 1], -1.0), h)
            total += table[math.floor(gy) + 1, math.floor(gx) + 1]
        out[i] = total
    return out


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
        return _normalised(self._log_w)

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
        log_prior = self._log_w - _logsumexp(self._log_w)
        log_w = log_prior + log_lik
        # 3. Recovery averages (augmented MCL), from the mean likelihood sum(w_prior * p)
        # over the particles that were not injected at the last resampling: counting the
        # random ones would lower the average, raise the injection rate, and spiral into a
        # cloud of random particles while the robot is well localised. (nav2 instead resets
        # both averages after an injection, which then injects only once per kidnapping.)
        tracked = ~self._injected
        if tracked.any():
            self._track_likelihood(_logsumexp(log_w[tracked]) - _logsumexp(log_prior[tracked]))
        self._log_w = log_w - _logsumexp(log_w)
        # 4. The estimate, from this weighted posterior: resampling would only add noise,
        # and the random particles recovery injects are not part of it.
        self._estimate = self._posterior_stats()
        # 5. Resampling with KLD-sampling, when due.
        if self._resampling_due():
            self._resample()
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
        points = self._beam_points(scan)
        poses_grid = self.grid.poses_to_grid_frame(np.asarray(poses, dtype=float).reshape(-1, 3))
        if len(points) == 0:
            return np.zeros(len(poses_grid))
        return scan_log_likelihoods(
            self._table, self.grid.resolution_m, np.ascontiguousarray(poses_grid), points
        )

    def _beam_points(self, scan: Scan) -> NDArray[np.float64]:
        """``(B, 2)`` sensor-frame end points of the evenly subsampled, valid beams."""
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

    def _resampling_due(self) -> bool:
        if self._updates % self.config.resample_interval != 0:
            return False
        if not self.config.selective_resampling:
            return True
        w = np.exp(self._log_w)
        n_eff = 1.0 / float(np.dot(w, w))
        return n_eff < SELECTIVE_RESAMPLING_FRACTION * self.n_particles

    def _resample(self) -> None:
        """Draw the new set: resample, inject random particles, keep the KLD prefix."""
        cfg = self.config
        m = cfg.max_particles
        candidates = self._particles[self._draw_indices(_normalised(self._log_w), m)]
        # Systematic and stratified draws come out sorted by particle; a prefix of them
        # would cover only the first particles' share of the weight, so shuffle first.
        candidates = candidates[self._rng.permutation(m)]
        p_inject = self._injection_prob() if cfg.recovery else 0.0
        self.last_injection_prob = p_inject
        if p_inject > 0.0:
            inject = self._rng.random(m) < p_inject
            candidates[inject] = self._random_free_poses(int(inject.sum()))
        n = self._kld_count(candidates)
        self._injected = inject[:n] if p_inject > 0.0 else np.zeros(n, dtype=bool)
        self._particles = candidates[:n]
        self._log_w = np.full(n, -math.log(n))

    def _kld_count(self, candidates: NDArray[np.float64]) -> int:
        """The shortest prefix of ``candidates`` that KLD-sampling accepts (Fox 2003)."""
        cfg = self.config
        bins = np.column_stack(
            [
                np.floor(candidates[:, 0] / cfg.kld_bin_xy_m),
                np.floor(candidates[:, 1] / cfg.kld_bin_xy_m),
                np.floor(candidates[:, 2] / cfg.kld_bin_yaw_rad),
            ]
        ).astype(np.int64)
        _, first = np.unique(bins, axis=0, return_index=True)
        is_new = np.zeros(len(candidates), dtype=bool)
        is_new[first] = True
        k = np.cumsum(is_new)  # occupied bins in each prefix
        counts = np.arange(1, len(candidates) + 1)
        enough = np.flatnonzero(counts >= kld_limit(k, cfg))
        return int(enough[0] + 1) if len(enough) else len(candidates)

    def _draw_indices(self, weights: NDArray[np.float64], m: int) -> NDArray[np.intp]:
        """``m`` particle indices drawn with the configured resampler."""
        if self.config.resampler == "residual":
            return _residual_resample(weights, m, self._rng)
        resample = _FILTERPY_RESAMPLERS[self.config.resampler]
        # filterpy draws its count from len(weights); leading zero weights make it draw m
        # from our n <= m particles (a zero weight is never picked: the cumulative sum does
        # not rise there), and the guard keeps its loop inside the array.
        pad = m - len(weights)
        padded = np.concatenate([np.zeros(pad), weights])
        padded[-1] += _CUMSUM_GUARD
        idx = _with_legacy_seed(self._rng, resample, padded) - pad
        # multinomial's searchsorted could return a padding slot for a draw of exactly 0.
        return np.clip(idx, 0, len(weights) - 1)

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
            self._estimate = self._posterior_stats()
        mean, cov = self._estimate
        return mean.copy(), cov.copy()

    def _posterior_stats(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Mean and covariance of the weighted particles, or of their heaviest cluster."""
        w = _normalised(self._log_w)
        if self.config.estimate == "mean":
            return weighted_pose_stats(self._particles, w)
        labels = particle_clusters(
            self._particles, self.config.kld_bin_xy_m, self.config.kld_bin_yaw_rad
        )
        keep = labels == np.argmax(np.bincount(labels, weights=w))
        return weighted_pose_stats(self._particles[keep], w[keep])


def weighted_pose_stats(
    poses: NDArray[np.float64], weights: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Weighted mean (circular in yaw) and covariance of poses.

    Args:
        poses: ``(N, 3)`` poses ``(x, y, yaw)``, N >= 1.
        weights: ``(N,)`` non-negative weights with a positive sum (normalised here).

    Returns:
        ``(3,)`` mean and ``(3, 3)`` covariance, yaw residuals wrapped around the mean.
    """
    w = weights / weights.sum()
    yaw = math.atan2(float(w @ np.sin(poses[:, 2])), float(w @ np.cos(poses[:, 2])))
    mean = np.array([float(w @ poses[:, 0]), float(w @ poses[:, 1]), yaw])
    r = poses - mean
    r[:, 2] = wrap_angle(r[:, 2])
    cov = (r * w[:, None]).T @ r
    return mean, 0.5 * (cov + cov.T)


def particle_clusters(
    poses: NDArray[np.float64], bin_xy_m: float, bin_yaw_rad: float
) -> NDArray[np.intp]:
    """Cluster labels of poses whose histogram bins touch (26-neighbourhood, yaw wraps).

    Args:
        poses: ``(N, 3)`` poses ``(x, y, yaw)``, yaw in (-pi, pi].
        bin_xy_m: Bin side in x and y (m).
        bin_yaw_rad: Bin width in yaw (rad).

    Returns:
        ``(N,)`` labels ``0 .. C - 1``.
    """
    n_yaw = math.ceil(_TWO_PI / bin_yaw_rad)
    ix = np.floor(poses[:, 0] / bin_xy_m).astype(np.int64)
    iy = np.floor(poses[:, 1] / bin_xy_m).astype(np.int64)
    it = np.floor((poses[:, 2] + math.pi) / bin_yaw_rad).astype(np.int64) % n_yaw
    # One integer key per bin: x and y shifted to start at 1 (a one-bin margin keeps
    # neighbours' keys unique), yaw innermost.
    ix, iy = ix - ix.min() + 1, iy - iy.min() + 1
    ny = int(iy.max()) + 2

    def key(x: NDArray[np.int64], y: NDArray[np.int64], t: NDArray[np.int64]) -> NDArray:
        return (x * ny + y) * n_yaw + t

    keys, first, inverse = np.unique(key(ix, iy, it), return_index=True, return_inverse=True)
    bx, by, bt = ix[first], iy[first], it[first]
    rows, cols = [], []
    for dx, dy, dt in itertools.product((-1, 0, 1), repeat=3):
        if (dx, dy, dt) <= (0, 0, 0):  # each unordered neighbour pair once
            continue
        other = key(bx + dx, by + dy, (bt + dt) % n_yaw)
        pos = np.minimum(np.searchsorted(keys, other), len(keys) - 1)
        hit = keys[pos] == other
        rows.append(np.flatnonzero(hit))
        cols.append(pos[hit])
    r, c = np.concatenate(rows), np.concatenate(cols)
    adjacency = coo_matrix((np.ones(len(r)), (r, c)), shape=(len(keys), len(keys)))
    _, bin_labels = connected_components(adjacency, directed=False)
    return bin_labels[inverse.reshape(-1)]


_FILTERPY_RESAMPLERS: dict[str, Callable[[NDArray[np.float64]], NDArray[np.intp]]] = {
    "systematic": systematic_resample,
    "stratified": stratified_resample,
    "multinomial": multinomial_resample,
}


def _with_legacy_seed(
    rng: np.random.Generator,
    resample: Callable[[NDArray[np.float64]], NDArray[np.intp]],
    weights: NDArray[np.float64],
) -> NDArray[np.intp]:
    """Call a filterpy resampler with its randomness taken from ``rng``.

    filterpy draws from numpy's legacy global RNG (``from numpy.random import random``).
    To keep "randomness only through our Generator" and leave everyone else's global
    stream alone, seed the global RNG from ``rng`` for the call and put the caller's
    global state back afterwards, even if the call raises.
    """
    saved = np.random.get_state()  # noqa: NPY002 (restored below)
    try:
        np.random.seed(int(rng.integers(_LEGACY_SEED_LIMIT)))  # noqa: NPY002
        return np.asarray(resample(weights), dtype=np.intp)
    finally:
        np.random.set_state(saved)  # noqa: NPY002


def _residual_resample(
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


def _logsumexp(a: NDArray[np.float64]) -> float:
    top = float(np.max(a))
    if not math.isfinite(top):
        return top
    return top + math.log(float(np.sum(np.exp(a - top))))


def _normalised(log_w: NDArray[np.float64]) -> NDArray[np.float64]:
    """Weights from log-weights: subtract the max, exponentiate, divide by the sum."""
    w = np.exp(log_w - np.max(log_w))
    return w / w.sum()
