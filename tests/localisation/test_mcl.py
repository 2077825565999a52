"""Monte Carlo localisation: sensor model, tracking, global, kidnapping, KLD, estimates."""

import math
from pathlib import Path

import numpy as np
import pytest
from helpers import box_world

from testbed.localisation.config import MCLConfig
from testbed.localisation.mcl import MonteCarloLocalizer
from testbed.sim.simulator import Simulator
from worlds import LidarSpec, OccupancyGrid, Scan

LIDAR = LidarSpec()  # 360 beams, 30 m, 2 cm noise: the simulator's default
START = np.array([1.0, 4.0, 0.0])
SMALL_COV = np.diag([0.1**2, 0.1**2, 0.1**2])
# Few particles keep the file fast; KLD may drop to 300.
FAST = MCLConfig(min_particles=300, max_particles=500)
# The brief's bounds (m).
TRACKING_TOL_M = 0.15
RELOCALISED_TOL_M = 0.3


@pytest.fixture(scope="module")
def world():
    return box_world()


@pytest.fixture(scope="module")
def grid(world):
    return OccupancyGrid.from_world(world, 0.05)


def _error(mcl: MonteCarloLocalizer, pose) -> float:
    return float(np.hypot(*(mcl.estimate()[0][:2] - np.asarray(pose)[:2])))


def _track(world, grid, config, seed, commands, start=START):
    """Drive with 10 Hz steps; return the position errors at every filter update."""
    mcl = MonteCarloLocalizer(grid, LIDAR, config, rng=np.random.default_rng(seed))
    errors = []
    with Simulator(world, lidar=LIDAR, seed=seed) as sim:
        sim.reset(start)
        mcl.init_pose(start, SMALL_COV)
        assert not mcl.update(sim.odom_pose, sim.scan())  # the first call only stores odom
        for v, w in commands:
            assert not sim.step(v, w, 0.1).collided
            if mcl.update(sim.odom_pose, sim.scan()):
                errors.append(_error(mcl, sim.pose))
    return mcl, np.array(errors)


# Along y = 4 (clear wall to wall), a left arc, then straight on.
PATH = [(0.5, 0.0)] * 60 + [(0.4, 0.5)] * 20 + [(0.5, 0.0)] * 20


# ---------------------------------------------------------------------- sensor model


def test_beam_on_a_wall_scores_higher_than_half_a_metre_off(grid):
    mcl = MonteCarloLocalizer(grid, LIDAR, FAST, rng=np.random.default_rng(0))
    pose = np.array([[5.0, 4.0, 0.0]])
    # One beam straight ahead. The east wall fills x in [9.8, 10]: an end point at 9.83
    # lies in an occupied cell (d = 0); one at 9.32 lies in the cell centred at 9.325,
    # 0.5 m from the nearest occupied cell centre (9.825).
    on_wall = Scan([4.83], [0.0])
    off_wall = Scan([4.32], [0.0])
    no_return = Scan([np.inf, np.nan], [0.0, 1.0])
    l_on = mcl.log_likelihoods(pose, on_wall)[0]
    l_off = mcl.log_likelihoods(pose, off_wall)[0]
    assert l_on > l_off + 1.0
    # Known answers: log(z_hit N(d; 0, sigma_hit) + z_rand / max_range).
    for value, d in ((l_on, 0.0), (l_off, 0.5)):
        gauss = math.exp(-0.5 * (d / 0.2) ** 2) / (math.sqrt(2 * math.pi) * 0.2)
        assert value == pytest.approx(math.log(0.5 * gauss + 0.5 / LIDAR.max_range_m), abs=1e-9)
    assert mcl.log_likelihoods(pose, no_return)[0] == 0.0  # invalid beams are skipped


# -------------------------------------------------------------------------- tracking


def test_tracking_error_stays_small(world, grid):
    mcl, errors = _track(world, grid, FAST, seed=0, commands=PATH)
    assert len(errors) >= 15
    assert errors[-1] < TRACKING_TOL_M
    assert np.sqrt(np.mean(errors**2)) < TRACKING_TOL_M
    # KLD-sampling: a concentrated cloud needs fewer than the maximum.
    assert FAST.min_particles <= mcl.n_particles < FAST.max_particles


def test_kld_shrinks_the_default_set_after_convergence(world, grid):
    cfg = MCLConfig()
    mcl, errors = _track(world, grid, cfg, seed=1, commands=PATH[:40])
    assert errors[-1] < TRACKING_TOL_M
    assert cfg.min_particles <= mcl.n_particles < cfg.max_particles


def test_global_localisation_converges(world, grid):
    # 5000 particles over the ~70 m^2 room; with this seed the cloud settles on the
    # true pose (9 of 10 seeds do).
    cfg = MCLConfig(max_particles=5000)
    mcl = MonteCarloLocalizer(grid, LIDAR, cfg, rng=np.random.default_rng(0))
    commands = ([(0.0, 1.0)] * 4 + [(0.5, 0.0)] * 10 + [(0.4, 0.6)] * 10) * 8
    updates = 0
    with Simulator(world, lidar=LIDAR, seed=0) as sim:
        sim.reset([2.0, 4.0, 0.3])
        mcl.init_global()
        assert mcl.n_particles == cfg.max_particles
        mcl.update(sim.odom_pose, sim.scan())
        for v, w in commands:
            sim.step(v, w, 0.1)
            updates += mcl.update(sim.odom_pose, sim.scan())
            if updates == 30:
                break
        assert updates == 30
        assert _error(mcl, sim.pose) < RELOCALISED_TOL_M


@pytest.mark.parametrize(("alphas", "recovers"), [((0.001, 0.1), True), ((0.0, 0.0), False)])
def test_kidnapped_robot_recovers_only_with_recovery(world, grid, alphas, recovers):
    cfg = MCLConfig(recovery_alpha_slow=alphas[0], recovery_alpha_fast=alphas[1])
    mcl = MonteCarloLocalizer(grid, LIDAR, cfg, rng=np.random.default_rng(0))
    with Simulator(world, lidar=LIDAR, seed=0) as sim:
        sim.reset(START)
        mcl.init_pose(START, SMALL_COV)
        mcl.update(sim.odom_pose, sim.scan())
        for _ in range(30):
            sim.step(0.5, 0.0, 0.1)
            mcl.update(sim.odom_pose, sim.scan())
        # Carry the robot away; its wheels did not turn, so odometry continues smoothly.
        sim.teleport([7.0, 5.0, 2.5])
        assert _error(mcl, sim.pose) > 4.0
        for _ in range(80):  # turn in place: ~30 filter updates
            sim.step(0.0, 1.0, 0.1)
            mcl.update(sim.odom_pose, sim.scan())
        error = _error(mcl, sim.pose)
    assert (error < RELOCALISED_TOL_M) == recovers, error


# ------------------------------------------------------------------- gating, RNG


def test_no_update_below_the_motion_thresholds(grid):
    mcl = MonteCarloLocalizer(grid, LIDAR, FAST, rng=np.random.default_rng(0))
    mcl.init_pose(START, SMALL_COV)
    scan = Scan(np.full(360, 3.0), LIDAR.angles())
    assert not mcl.update(START, scan)
    before, weights = mcl.particles.copy(), mcl.weights
    small = START + np.array([0.1, 0.1, 0.1])  # 0.14 m < 0.25 m, 0.1 rad < 0.2 rad
    assert not mcl.update(small, scan)
    np.testing.assert_array_equal(mcl.particles, before)
    np.testing.assert_array_equal(mcl.weights, weights)
    assert mcl.update(START + np.array([0.0, 0.0, 0.25]), scan)  # a turn beyond update_min_a
    assert not np.array_equal(mcl.particles, before)


def test_update_before_initialisation_fails(grid):
    mcl = MonteCarloLocalizer(grid, LIDAR, FAST, rng=np.random.default_rng(0))
    with pytest.raises(RuntimeError, match="init_pose"):
        mcl.update(START, Scan([1.0], [0.0]))


@pytest.mark.parametrize("resampler", ["systematic", "stratified", "residual", "multinomial"])
def test_same_seed_same_particles_and_global_state_untouched(world, grid, resampler):
    cfg = MCLConfig(min_particles=300, max_particles=500, resampler=resampler)
    np.random.seed(123)  # noqa: NPY002 (the legacy global state the filter must not touch)
    state = np.random.get_state()  # noqa: NPY002
    runs = [_track(world, grid, cfg, seed=4, commands=PATH[:30]) for _ in range(2)]
    after = np.random.get_state()  # noqa: NPY002
    assert state[0] == after[0] and np.array_equal(state[1], after[1]) and state[2:] == after[2:]
    (a, err_a), (b, err_b) = runs
    np.testing.assert_array_equal(a.particles, b.particles)
    np.testing.assert_array_equal(a.weights, b.weights)
    np.testing.assert_array_equal(a.estimate()[0], b.estimate()[0])
    np.testing.assert_array_equal(a.estimate()[1], b.estimate()[1])
    np.testing.assert_array_equal(err_a, err_b)
    assert err_a[-1] < TRACKING_TOL_M


# -------------------------------------------------------------------------- estimate


def test_circular_mean_across_pi(grid):
    mcl = MonteCarloLocalizer(grid, LIDAR, FAST, rng=np.random.default_rng(0))
    mcl.init_pose([5.0, 4.0, math.pi], np.diag([0.01, 0.01, 0.05**2]))
    yaw = mcl.particles[:, 2]
    assert (yaw > 0).any() and (yaw < 0).any()  # the cloud straddles +-pi
    mean, cov = mcl.estimate()
    assert abs(math.remainder(mean[2] - math.pi, 2 * math.pi)) < 0.01
    assert math.sqrt(cov[2, 2]) == pytest.approx(0.05, rel=0.1)
    np.testing.assert_allclose(mean[:2], [5.0, 4.0], atol=0.03)  # 6 sigma of the mean
    assert cov.shape == (3, 3) and np.allclose(cov, cov.T)


# ------------------------------------------------------------------ estimate, clusters


def test_cluster_estimate_picks_the_heavier_mode(grid):
    two_modes = np.array([[2.0, 2.0, 0.0]] * 60 + [[8.0, 6.0, 1.0]] * 40)
    means = {}
    for kind in ("mean", "cluster"):
        mcl = MonteCarloLocalizer(
            grid, LIDAR, MCLConfig(estimate=kind), rng=np.random.default_rng(0)
        )
        mcl._reset_particles(two_modes.copy())
        means[kind] = mcl.estimate()[0]
    np.testing.assert_allclose(means["cluster"], [2.0, 2.0, 0.0])
    np.testing.assert_allclose(means["mean"][:2], [4.4, 3.6])  # between the modes


@pytest.mark.numerics
@pytest.mark.parametrize("origin", [(0.0, 0.0, 0.0), (1.5, -2.0, 0.4)])
def test_likelihoods_are_the_kernels_on_grid_frame_poses_for_any_origin(world, grid, origin):
    # Exact: both sides sum the same table cells of the same grid-frame poses (the
    # identity origin's shortcut skips a transform that returns them unchanged: cos 0 = 1,
    # sin 0 = 0 exactly), one kernel.
    from testbed.localisation.sensor_model import scan_log_likelihoods

    moved = OccupancyGrid(grid.cells, grid.resolution_m, np.array(origin))
    mcl = MonteCarloLocalizer(moved, LIDAR, FAST, rng=np.random.default_rng(0))
    with Simulator(world, lidar=LIDAR, seed=1) as sim:
        sim.reset(START)
        scan = sim.scan()
    rng = np.random.default_rng(2)
    # Wrapped yaw (the identity-origin shortcut) and yaw past +-pi (the full transform).
    for yaw_limit in (math.pi, 4.0):
        poses = np.column_stack(
            [rng.uniform(1, 8, (50, 2)), rng.uniform(-yaw_limit, yaw_limit, 50)]
        )
        want = scan_log_likelihoods(
            mcl._table,
            moved.resolution_m,
            np.ascontiguousarray(moved.poses_to_grid_frame(poses)),
            mcl._beam_points(scan),
        )
        np.testing.assert_array_equal(mcl.log_likelihoods(poses, scan), want)


# ------------------------------------------------------------------------ injection


def test_injection_keeps_the_set_and_the_estimate_until_the_next_update(grid):
    mcl = MonteCarloLocalizer(grid, LIDAR, FAST, rng=np.random.default_rng(0))
    mcl.init_pose(START, SMALL_COV)
    before, estimate = mcl.particles.copy(), mcl.estimate()[0]
    mcl.inject_gaussian(START + np.array([1.0, 0.0, 0.0]), np.diag([0.5, 0.5, 0.01]), 200, 0.25)
    assert mcl.n_particles == len(before) + 200
    np.testing.assert_array_equal(mcl.particles[: len(before)], before)
    w = mcl.weights
    assert w[len(before) :].sum() == pytest.approx(0.25)
    np.testing.assert_allclose(w[len(before) :], 0.25 / 200)
    np.testing.assert_array_equal(mcl.estimate()[0], estimate)


@pytest.mark.parametrize("inject", [False, True])
def test_injection_around_a_wrong_estimate_recovers_the_pose(world, grid, inject):
    """The filter starts confident 1.2 m off; particles injected around its estimate find
    the true pose, and without them it stays off."""
    mcl = MonteCarloLocalizer(grid, LIDAR, FAST, rng=np.random.default_rng(1))
    wrong = START + np.array([1.2, 0.6, 0.0])
    with Simulator(world, lidar=LIDAR, seed=1) as sim:
        sim.reset(START)
        mcl.init_pose(wrong, np.diag([0.05**2, 0.05**2, 0.02**2]))
        mcl.update(sim.odom_pose, sim.scan())
        if inject:
            mcl.inject_gaussian(wrong, np.diag([1.0, 1.0, 0.05**2]), 1000, 0.5)
        for _ in range(20):
            sim.step(0.3, 0.0, 0.1)
            mcl.update(sim.odom_pose, sim.scan())
        error = _error(mcl, sim.pose)
    assert (error < RELOCALISED_TOL_M) == inject, error


# ------------------------------------------- the update against the frozen baseline

BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"
KIDNAP = [7.0, 5.0, 2.5]
RECOVERY = {"recovery_alpha_slow": 0.001, "recovery_alpha_fast": 0.1}
# Filters the baseline must match: both estimates, the four resamplers, a grid whose
# origin is not the map's, recovery on (injections after the kidnapping) and off, and
# KLD bounds wide enough for the particle count to change from update to update.
REFERENCE_CASES = {
    "mean": (
        MCLConfig(
            min_particles=30, max_particles=500, update_min_d=0.0, update_min_a=0.0, **RECOVERY
        ),
        False,
        False,
    ),
    "cluster-moved-stratified": (
        MCLConfig(
            min_particles=30,
            max_particles=400,
            estimate="cluster",
            resampler="stratified",
            **RECOVERY,
        ),
        True,
        False,
    ),
    "cluster-global-residual": (
        MCLConfig(
            min_particles=40,
            max_particles=600,
            estimate="cluster",
            resampler="residual",
            selective_resampling=False,
            update_min_d=0.0,
            update_min_a=0.0,
            recovery_alpha_slow=0.01,
            recovery_alpha_fast=0.3,
        ),
        False,
        True,
    ),
    "mean-moved-multinomial": (
        MCLConfig(
            min_particles=30,
            max_particles=500,
            resampler="multinomial",
            resample_interval=2,
        ),
        True,
        False,
    ),
}


@pytest.fixture(scope="module")
def today_mcl():
    with pytest.MonkeyPatch.context() as patch:
        patch.syspath_prepend(str(BENCHMARKS))
        from reference_mcl import TodayMCL

        yield TodayMCL


@pytest.fixture(scope="module")
def drive(world):
    """``(odom, scan)`` of a drive, a kidnapping and a turn in place."""
    steps = [(0.5, 0.0)] * 30 + [(0.4, 0.5)] * 10 + [None] + [(0.0, 1.0)] * 40
    out = []
    with Simulator(world, lidar=LIDAR, seed=3) as sim:
        sim.reset(START)
        out.append((sim.odom_pose, sim.scan()))
        for step in steps:
            if step is None:
                sim.teleport(KIDNAP)
                continue
            sim.step(*step, 0.1)
            out.append((sim.odom_pose, sim.scan()))
    return out


def _share_state(src: MonteCarloLocalizer, dst: MonteCarloLocalizer) -> None:
    """Give ``dst`` a copy of ``src``'s filter state, generator state included: the next
    update of both starts from the same inputs."""
    dst._particles = src._particles.copy()
    dst._log_w = src._log_w.copy()
    dst._injected = src._injected.copy()
    dst._odom = None if src._odom is None else src._odom.copy()
    dst._updates = src._updates
    dst._estimate = None if src._estimate is None else tuple(a.copy() for a in src._estimate)
    dst._log_w_slow, dst._log_w_fast = src._log_w_slow, src._log_w_fast
    dst.last_injection_prob = src.last_injection_prob
    dst._rng.bit_generator.state = src._rng.bit_generator.state


# Bounds for one update from shared inputs. The compiled filter calls libm's cos, sin, exp
# and log, the reference numpy's (SIMD kernels on AVX-512: 1-2 ulps apart). Particles
# and estimates (m, rad; can lie near 0 in the moved grid's map frame), log-domain values
# (the heaviest normalised log-weight is near 0) and the injection probability (near 0
# as w_fast nears w_slow): relative 1e-12 with an absolute floor of 1e-12, far above the
# few 1e-15 these differences reach and far below anything a filter could tell apart.
# Weights: relative (their log's absolute error); below 1e-300 they count as zero.
STATE_RTOL, STATE_ATOL = 1e-12, 1e-12
WEIGHT_ATOL = 1e-300


def _assert_close_filter(ours: MonteCarloLocalizer, today: MonteCarloLocalizer) -> None:
    # The discrete outcomes: the same particle count, injections and generator state (the
    # same number of draws). From shared inputs they could differ only if a candidate lay
    # within rounding of a KLD bin edge or a draw within rounding of a cumulative weight.
    assert ours.n_particles == today.n_particles
    assert ours._updates == today._updates
    np.testing.assert_array_equal(ours._odom, today._odom)  # a copy of the input
    np.testing.assert_array_equal(ours._injected, today._injected)
    assert ours._rng.bit_generator.state == today._rng.bit_generator.state
    close = {"rtol": STATE_RTOL, "atol": STATE_ATOL}
    np.testing.assert_allclose(ours.particles, today.particles, **close)
    np.testing.assert_allclose(ours._log_w, today._log_w, **close)
    np.testing.assert_allclose(ours.weights, today.weights, rtol=STATE_RTOL, atol=WEIGHT_ATOL)
    (mean, cov), (want_mean, want_cov) = ours.estimate(), today.estimate()
    np.testing.assert_allclose(mean, want_mean, **close)
    # Covariances (m^2 .. rad^2, down to ~1e-4 for a converged cloud; off-diagonal terms
    # near 0): relative to the largest entry, with the mean's floor squared.
    atol = STATE_RTOL * float(np.abs(want_cov).max()) + STATE_ATOL**2
    np.testing.assert_allclose(cov, want_cov, rtol=STATE_RTOL, atol=atol)
    np.testing.assert_allclose(ours.last_injection_prob, today.last_injection_prob, **close)
    for got, want in ((ours._log_w_slow, today._log_w_slow), (ours._log_w_fast, today._log_w_fast)):
        assert (got is None) == (want is None)
        if got is not None:
            np.testing.assert_allclose(got, want, **close)


@pytest.mark.numerics
@pytest.mark.parametrize("case", REFERENCE_CASES)
def test_update_is_todays_within_rounding_at_every_step(grid, drive, today_mcl, case):
    """Every update agrees with the update before issue 18
    (``benchmarks/reference_mcl.TodayMCL``) run from the same state: particles, weights,
    estimate and recovery averages within rounding, the same count and generator state.

    Before each update the reference is given the filter's state (generator included):
    the two use different cos, sin, exp and log (libm, numpy's SIMD kernels), whose
    last-bit differences, carried over a drive, could flip a resampling draw or a KLD bin
    and send the two filters apart; from shared inputs each step's choices match."""
    config, moved, start_global = REFERENCE_CASES[case]
    if moved:
        grid = OccupancyGrid(grid.cells, grid.resolution_m, np.array([0.3, -0.2, 0.05]))
    ours, today = (
        cls(grid, LIDAR, config, rng=np.random.default_rng(7))
        for cls in (MonteCarloLocalizer, today_mcl)
    )
    if start_global:
        ours.init_global()
    else:
        ours.init_pose(START, SMALL_COV)
    counts, injected, updates = set(), 0, 0
    for k, (odom, scan) in enumerate(drive):
        if k == 20:
            ours.inject_gaussian(odom, np.diag([0.2, 0.2, 0.05]), 50, 0.2)
        _share_state(ours, today)
        updated = ours.update(odom, scan)
        assert today.update(odom, scan) == updated
        _assert_close_filter(ours, today)
        counts.add(ours.n_particles)
        injected += ours.last_injection_prob > 0.0
        updates += updated
    # Every step is a filter update without the motion gate; nav2's gate keeps 23 of 80.
    assert updates == (len(drive) - 1 if config.update_min_d == 0.0 else 23)
    assert len(counts) >= 3  # KLD changed the count
    assert (injected > 0) == config.recovery  # recovery injected random particles


def test_selective_resampling_decides_as_the_effective_sample_size_does(grid):
    """The shortcut through the normalised weights gives the definition's answer, also
    with the effective sample size a hair either side of the threshold."""
    from testbed.localisation.weights import weigh

    mcl = MonteCarloLocalizer(grid, LIDAR, FAST, rng=np.random.default_rng(0))
    rng = np.random.default_rng(4)
    n = 400
    mcl._reset_particles(np.zeros((n, 3)))
    mcl._updates = 1
    z = rng.normal(size=n)
    for beta in np.linspace(0.0, 3.0, 301):  # n_eff from n down past n / 2 (beta ~ 0.83)
        (_, _, weights, mcl._log_w), _, _ = weigh(np.zeros(n), beta * z, 1.0, False)
        w = np.exp(mcl._log_w)
        assert mcl._resampling_due(weights) == (1.0 / float(np.dot(w, w)) < n / 2)
    # At the threshold (half the particles carry all the weight): too close to call from
    # the weights, the definition decides.
    log_lik = np.where(np.arange(n) < n // 2, 0.0, -1e4)
    (_, _, weights, mcl._log_w), _, _ = weigh(np.zeros(n), log_lik, 1.0, False)
    assert abs(1.0 / float(np.dot(weights, weights)) - n / 2) < 1e-6 * n / 2
    w = np.exp(mcl._log_w)
    assert mcl._resampling_due(weights) == (1.0 / float(np.dot(w, w)) < n / 2)
