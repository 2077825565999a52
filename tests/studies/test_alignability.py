"""The multi-lap alignability-vs-error study: route laps, log scales, the Cramér-Rao check,
and one small end-to-end study whose causal structure is known to hold."""

import csv

import numpy as np
import pytest

from testbed.experiments.spec import load_spec
from testbed.studies.alignability import (
    METRICS,
    StudyConfig,
    crb_check,
    lapped_config,
    laps_route,
    log_scale,
    run_study,
    write_study,
)
from worlds import InputError, LidarSpec
from worlds.catalog import resolve_world
from worlds.config import from_mapping

# Two short aisles without clutter: a 6 m lidar loses the aisle ends in their middle.
TINY = "warehouse:aisles=2,shelf_length=8,pallets=0,clutter=0"


def test_laps_go_forth_and_back_without_repeating_the_turn_points():
    assert laps_route(("a", "b", "c"), 1) == ("a", "b", "c")
    assert laps_route(("a", "b", "c"), 3) == ("a", "b", "c", "b", "a", "b", "c")


def test_the_lapped_run_drives_the_route_with_the_studys_lidar_and_time():
    config = StudyConfig(world=TINY, laps=3, lidar=LidarSpec(max_range_m=5.0))
    run = lapped_config(config, seed=7)
    world = resolve_world(TINY)
    tour = world.routes[world.default_route]
    expected = world.poses(laps_route(tour, 3))[:, :2]
    np.testing.assert_allclose(np.array(run.path_xy), expected)
    assert run.route is None and run.seed == 7
    assert run.lidar.max_range_m == 5.0
    assert run.time_limit_s == pytest.approx(3 * config.time_limit_s)


def test_an_unknown_route_names_the_field_and_the_known_routes():
    with pytest.raises(InputError, match="route") as err:
        lapped_config(StudyConfig(world=TINY, route="nowhere"), seed=0)
    assert "tour" in str(err.value)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"laps": 0}, "laps"),
        ({"seeds": ()}, "seeds"),
        ({"seeds": (1, 1)}, "seeds"),
        ({"metrics_from": "truth"}, "metrics_from"),
        ({"lidar": {"max_range_m": float("nan")}}, "lidar.max_range_m"),
        ({"seed": 3}, "seed"),
    ],
)
def test_bad_study_parameters_name_their_field(kwargs, field):
    with pytest.raises(InputError) as info:
        from_mapping(StudyConfig, kwargs)
    assert info.value.field == field


def test_log_scale_keeps_decades_apart_and_floors_beam_fractions_at_one_beam():
    alpha = np.array([0.0, 1e-4, 1e-3, 1e-2, 0.5])
    logged = log_scale("alpha_nobili", alpha, beams=100)
    assert logged[0] == logged[1] == logged[2] == pytest.approx(np.log(0.01))
    assert logged[3] < logged[4]
    std = np.array([1e-3, 1e-2, 1.0])
    np.testing.assert_allclose(
        np.diff(log_scale("crb_pos_std_m", std, 100)), np.log(10) * np.array([1, 2])
    )
    logdet = np.array([-20.0, 3.0])
    np.testing.assert_array_equal(log_scale("ndt_logdet", logdet, 100), logdet)


def _synthetic_runs(n_runs: int, sigma: float, rng: np.random.Generator):
    """Runs of 20 m at 0.1 m per row whose error per 1 m bin is drawn with std ``sigma``."""
    distance = np.arange(200) * 0.1
    bins = (distance // 1.0).astype(int)
    errors = [rng.normal(0.0, sigma, size=(bins.max() + 1, 2))[bins] for _ in range(n_runs)]
    return [distance] * n_runs, errors


def test_the_crb_check_counts_bins_whose_spread_reaches_the_bound():
    rng = np.random.default_rng(3)
    distance, errors = _synthetic_runs(40, sigma=0.1, rng=rng)
    low = [np.full(200, 0.05)] * 40
    high = [np.full(200, 0.3)] * 40
    below = crb_check(distance, errors, low, 1.0)
    assert below.fraction_at_or_above == 1.0
    assert len(below.progress_m) == 20 and (below.runs == 40).all()
    # The worst of two directions of a 0.1 m isotropic spread: a little above 0.1 m.
    assert 0.09 < np.median(below.error_std_m) < 0.14
    assert crb_check(distance, errors, high, 1.0).fraction_at_or_above == 0.0


def test_the_crb_check_leaves_capped_bounds_out_of_the_constrained_fraction():
    rng = np.random.default_rng(4)
    distance, errors = _synthetic_runs(10, sigma=0.1, rng=rng)
    # The first half of the route is unconstrained (capped at 10 m), the rest is not.
    bound = np.where(distance[0] < 10.0, 10.0, 0.01)
    check = crb_check(distance, errors, [bound] * 10, 1.0, cap_m=10.0)
    assert check.fraction_at_or_above == pytest.approx(0.5)
    assert check.fraction_constrained == 1.0


def test_the_crb_check_needs_three_runs():
    rng = np.random.default_rng(5)
    distance, errors = _synthetic_runs(2, sigma=0.1, rng=rng)
    with pytest.raises(InputError, match="three"):
        crb_check(distance, errors, [np.ones(200)] * 2, 1.0)


@pytest.mark.slow
def test_low_alignability_predicts_and_precedes_error_in_a_small_warehouse(tmp_path):
    study = run_study(StudyConfig(world=TINY, laps=2, seeds=(0, 1, 2)))
    for run in study.runs:
        # Poor alignability (low alpha) goes with high error, and ranks failures ahead.
        assert run.correlation["alpha_nobili"].spearman_rho > 0.3
        assert run.correlation["alpha_nobili"].auroc > 0.7
    forward, _ = study.combined_p["alpha_nobili"]
    assert forward < 0.05
    assert study.crb is not None and study.crb.fraction_constrained > 0.8

    paths = write_study(study, tmp_path)
    with paths["correlation"].open() as f:
        rows = list(csv.DictReader(f))
    assert {r["metric"] for r in rows} == set(METRICS)
    assert {"seed", "metric", "spearman_rho", "p_value", "auroc"} <= set(rows[0])
    with paths["granger"].open() as f:
        granger = list(csv.DictReader(f))
    assert {r["direction"] for r in granger} == {"metric->error", "error->metric"}
    assert all(0.0 <= float(r["p_value"]) <= 1.0 for r in granger)
    assert {"0", "1", "2", "fisher"} == {r["seed"] for r in granger}
    with paths["timeseries"].open() as f:
        series = list(csv.DictReader(f))
    assert len(series) == sum(len(r.result.t_s) for r in study.runs)
    assert paths["figure"].stat().st_size > 0 and paths["crb"].is_file()
    assert load_spec(StudyConfig, paths["config"]) == study.config  # the resolved spec


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--runs", "0"], "runs"),
        (["--route", "nowhere"], "unknown route 'nowhere'"),
        (["--metrics-from", "truth"], "field 'metrics_from'"),
    ],
)
def test_bad_cli_arguments_fail_with_one_clear_line(args, message, tmp_path):
    from typer.testing import CliRunner

    from testbed.cli.main import app

    result = CliRunner().invoke(
        app, ["alignability-vs-error", "--world", TINY, *args, "--out", str(tmp_path)]
    )
    assert result.exit_code == 2, result.output
    assert message in result.output and "Traceback" not in result.output
