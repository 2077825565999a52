"""Parameters of the Monte Carlo localiser, with nav2 AMCL's names and defaults."""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import Field, ValidationInfo, field_validator

from testbed.sim.motion import OdometryNoise
from worlds.config import Count, Flag, NonNegativeFloat, PositiveFloat, Probability, stage


@stage("mcl")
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
        laser_model_type: ``likelihood_field`` (default, nav2's) or ``beam``: the beam
            model of Probabilistic Robotics table 6.1 as nav2's ``beam_model.cpp`` mixes it,
            ``z_hit N(z - z*; sigma_hit) + z_short lambda_short exp(-lambda_short z) [z < z*]
            + z_max [z = max] + z_rand / max_range`` against ray-cast ranges ``z*``; its
            short-reading term is the one that explains a person in front of a wall. Unlike
            nav2 (which sums ``p^3`` over beams) the beams' log-likelihoods are summed, as
            for the likelihood field here.
        z_short: Weight of the short-reading component (``z_short``; beam model only).
        z_max: Weight of the max-range component (``z_max``; beam model only).
        lambda_short: Decay of the short-reading density (1/m) (``lambda_short``).
        do_beamskip: Beam skipping for the likelihood field (``do_beamskip``): once the
            cloud has converged (every particle within 0.5 m of the mean in x and y, nav2's
            ``pf_update_converged`` with pf.c's ``dist_threshold``), a beam counts only if more than
            ``beam_skip_threshold`` of the particles put its end point within
            ``beam_skip_distance`` of the map; if ``beam_skip_error_threshold`` or more of
            the beams would be skipped, all count again.
        beam_skip_distance: (m) (``beam_skip_distance``).
        beam_skip_threshold: (``beam_skip_threshold``).
        beam_skip_error_threshold: (``beam_skip_error_threshold``).
        resampler: ``systematic`` (default), ``stratified``, ``multinomial`` (filterpy)
            or ``residual`` (our own: filterpy 2.0's ``residual_resample`` subtracts the
            copy counts from the weights instead of from ``N * w`` and never draws the
            light particles).
    """

    min_particles: Count = 500
    max_particles: Count = 2000
    z_hit: NonNegativeFloat = 0.5
    z_rand: NonNegativeFloat = 0.5
    sigma_hit: PositiveFloat = 0.2
    laser_likelihood_max_dist: PositiveFloat = 2.0
    max_beams: Count = 60
    squash_factor: PositiveFloat = 1.0
    alpha1: NonNegativeFloat = 0.2
    alpha2: NonNegativeFloat = 0.2
    alpha3: NonNegativeFloat = 0.2
    alpha4: NonNegativeFloat = 0.2
    update_min_d: NonNegativeFloat = 0.25
    update_min_a: NonNegativeFloat = 0.2
    resample_interval: Count = 1
    selective_resampling: Flag = True
    pf_err: Annotated[PositiveFloat, Field(lt=1.0)] = 0.05
    pf_z: PositiveFloat = 0.99
    kld_bin_xy_m: PositiveFloat = 0.5
    kld_bin_yaw_rad: PositiveFloat = math.radians(10.0)
    recovery_alpha_slow: Probability = 0.0
    recovery_alpha_fast: Probability = 0.0
    estimate: Literal["mean", "cluster"] = "mean"
    resampler: Literal["systematic", "stratified", "residual", "multinomial"] = "systematic"
    laser_model_type: Literal["likelihood_field", "beam"] = "likelihood_field"
    z_short: NonNegativeFloat = 0.05
    z_max: NonNegativeFloat = 0.05
    lambda_short: PositiveFloat = 0.1
    do_beamskip: Flag = False
    beam_skip_distance: PositiveFloat = 0.5
    beam_skip_threshold: Probability = 0.3
    beam_skip_error_threshold: Probability = 0.9

    @field_validator("max_particles")
    @classmethod
    def _max_at_least_min(cls, value: int, info: ValidationInfo) -> int:
        low = info.data.get("min_particles")
        if low is not None and value < low:
            raise ValueError(f"is below min_particles ({low})")
        return value

    @field_validator("z_rand")
    @classmethod
    def _some_likelihood(cls, value: float, info: ValidationInfo) -> float:
        if info.data.get("z_hit") == 0.0 and value == 0.0:
            raise ValueError("z_hit + z_rand must be positive (nav2 uses 0.5 and 0.5)")
        return value

    @field_validator("recovery_alpha_fast")
    @classmethod
    def _recovery_alphas(cls, fast: float, info: ValidationInfo) -> float:
        slow = info.data.get("recovery_alpha_slow")
        if slow is not None and (
            (slow == 0.0) != (fast == 0.0) or (slow > 0.0 and not slow < fast)
        ):
            raise ValueError(
                f"need both recovery alphas 0 (off) or 0 < slow < fast, got {slow!r}, {fast!r} "
                "(nav2 docs suggest recovery_alpha_slow 0.001, recovery_alpha_fast 0.1)"
            )
        return fast

    @property
    def odometry_noise(self) -> OdometryNoise:
        """The motion model's noise, ``alpha1..alpha4``."""
        return OdometryNoise(self.alpha1, self.alpha2, self.alpha3, self.alpha4)

    @property
    def plain_likelihood_field(self) -> bool:
        """Whether the sensor model is the likelihood field without beam skipping."""
        return self.laser_model_type == "likelihood_field" and not self.do_beamskip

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
