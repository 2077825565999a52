"""The comparison experiment: plumbing on a small room, statistics on known rows."""

from __future__ import annotations

import csv
import dataclasses
import json

import numpy as np
import pytest
import yaml
from browser import check_page
from helpers import box_world

from testbed.experiments import cache
from testbed.experiments.spec import PlannerSpec
from testbed.localisation.config import MCLConfig
from testbed.studies.compare import CompareConfig, run_comparison, save_comparison
from testbed.studies.compare_stats import SUMMARY_COLUMNS, SummaryRow, comparison_stats
from worlds import LidarSpec
from worlds.config import from_mapping
from worlds.errors import InputError
from worlds.records import dumps


@pytest.fixture(scope="module")
def room_file(tmp_path_factory):
    return box_world().save(tmp_path_factory.mktemp("room") / "room.yaml")


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("cache")


@pytest.fixture(scope="module")
def comparison(room_file, cache_dir):
    config = CompareConfig(
        world=str(room_file),
        seeds=2,
        lidar=LidarSpec(max_range_m=4.0),
        # A safety cap: the planners' iteration budgets end the search.
        planner=PlannerSpec(time_limit_s=30.0),
        mcl=MCLConfig(min_particles=200, max_particles=300),
    )
    return run_comparison(config, cache_dir=cache_dir)


def test_every_pair_planner_and_seed_is_driven(comparison):
    rows = comparison.rows()
    assert len(rows) == 1 * 2 * 2
    assert {(r.planner, r.seed) for r in rows} == {
        (k, s) for k in ("shortest", "risk_aware") for s in (0, 1)
    }
    for r in rows:
        assert r.success and r.collisions == 0
        assert r.ape_rmse_m < 0.2
        assert r.time_to_goal_s > 0.0


def test_each_planner_wins_on_its_own_objective(comparison):
    plans = comparison.pairs[0].plans
    short, risk = plans["shortest"], plans["risk_aware"]
    # The shortest path is no longer, the risk-aware one carries no more risk (1 % slack
    # for the sampling planner).
    assert short.length_m <= risk.length_m * 1.01
    assert risk.cost_integral <= short.cost_integral * 1.01 + 1e-9
    assert np.all((comparison.cost >= 0.0) & (comparison.cost <= 1.0))


def test_same_config_same_numbers(comparison, cache_dir):
    cache.clear()  # plan and drive again, the cost map from the disk cache
    again = run_comparison(comparison.config, cache_dir=cache_dir)

    def timeless(rows):
        return [dataclasses.replace(r, planning_time_s=0.0) for r in rows]

    assert timeless(again.rows()) == timeless(comparison.rows())
    assert again.cost_map_cache_hit  # the second build reads the cache


def test_save_writes_the_results_folder(comparison, tmp_path):
    out = save_comparison(comparison, tmp_path / "cmp")
    with (out / "summary.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == SUMMARY_COLUMNS
    assert len(rows) == 4
    assert {"pairs", "paired_tests_shortest_minus_risk_aware"} <= set(
        json.loads((out / "stats.json").read_text(), parse_constant=_refuse)
    )
    assert yaml.safe_load((out / "config.yaml").read_text())["lidar"]["max_range_m"] == 4.0
    runs = sorted(p.name for p in (out / "runs").iterdir())
    assert runs[0] == "start-to-goal-risk_aware-seed0" and len(runs) == 4
    assert (out / "runs" / runs[0] / "summary.json").exists()
    for figure in ("paths.png", "errors.png"):
        assert (out / figure).stat().st_size > 10_000


def test_the_results_page_renders_every_figure_with_the_runs_fields_on_hover(comparison, tmp_path):
    out = save_comparison(comparison, tmp_path / "cmp")
    page = (out / "index.html").read_text()
    for run in (out / "runs").iterdir():
        assert f'href="runs/{run.name}"' in page  # the table links every run's folder
    check = check_page(out / "index.html", "ape", tmp_path / "compare.png")
    assert check.errors == []
    assert check.empty_figures == []
    assert "seed 0" in check.hover_text and "APE rmse" in check.hover_text


def _refuse(token: str) -> None:
    raise ValueError(f"non-standard JSON constant {token}")


def _rows(errors):
    """Rows for pairs ``p0, p1, ...`` from ``{pair: (shortest, risk) per seed}``."""
    rows = []
    for i, per_seed in enumerate(errors):
        for seed, (short, risk) in enumerate(per_seed):
            for kind, e, length in (("shortest", short, 10.0), ("risk_aware", risk, 12.0)):
                rows.append(
                    SummaryRow(
                        pair=f"p{i}",
                        planner=kind,
                        seed=seed,
                        success=True,
                        path_length_m=length,
                        planning_time_s=0.1,
                        cost_integral=1.0,
                        ape_rmse_m=e,
                        ape_mean_m=e,
                        ape_max_m=2 * e,
                        time_to_goal_s=20.0,
                        collisions=0,
                        outcome="reached",
                    )
                )
    return rows


def test_stats_count_wins_and_test_the_paired_differences():
    errors = [
        [(0.5, 0.1), (0.6, 0.2)],
        [(0.4, 0.1), (0.3, 0.1)],
        [(0.2, 0.3), (0.1, 0.2)],
        [(0.9, 0.2), (0.8, 0.3)],
    ]
    stats = comparison_stats(_rows(errors))
    assert stats.risk_aware_lower_error_pairs == 3 and stats.n_pairs == 4
    assert stats.pairs["p0"].shortest.ape_rmse_m == pytest.approx(0.55)
    assert stats.pairs["p0"].length_overhead == pytest.approx(0.2)
    test = stats.paired_tests_shortest_minus_risk_aware["ape_rmse_m"]
    assert test.n == 8 and test.mean_difference == pytest.approx(0.2875)
    assert test.wilcoxon_p < 0.05
    # Reversed roles: no evidence that shortest paths err more.
    swapped = [[(r, s) for s, r in per_seed] for per_seed in errors]
    flipped = comparison_stats(_rows(swapped)).paired_tests_shortest_minus_risk_aware
    assert flipped["ape_rmse_m"].wilcoxon_p > 0.5


def test_identical_runs_give_no_p_value_and_strict_json():
    stats = comparison_stats(_rows([[(0.3, 0.3), (0.2, 0.2)]]))
    test = stats.paired_tests_shortest_minus_risk_aware["ape_rmse_m"]
    assert test.n == 2 and test.wilcoxon_p is None and test.t_test_p is None
    doc = json.loads(dumps(stats), parse_constant=_refuse)
    assert doc["paired_tests_shortest_minus_risk_aware"]["ape_rmse_m"]["wilcoxon_p"] is None


@pytest.mark.parametrize(
    ("values", "field"),
    [
        ({"seeds": 0}, "seeds"),
        ({"costmap": {"layer": "beauty"}}, "costmap.layer"),
        ({"lidar.max_range_m": -1.0}, "lidar.max_range_m"),
        ({"planner": {"weight": "heavy"}}, "planner.weight"),
        ({"pairs": [0, "one"]}, "pairs.1"),
    ],
)
def test_bad_config(values, field):
    with pytest.raises(InputError) as info:
        from_mapping(CompareConfig, values)
    assert info.value.field == field


def test_defaults_are_the_source_studys_and_keep_one_robot_radius():
    config = CompareConfig()
    assert config.lidar.max_range_m == 6.0 and config.costmap.layer == "alpha_nobili"
    assert config.robot.planning_radius_m == pytest.approx(config.robot.radius_m + 0.2)


def test_pair_index_out_of_range_and_world_without_pairs(room_file, tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    with pytest.raises(InputError, match="pair index 3"):
        run_comparison(CompareConfig(world=str(room_file), pairs=(3,)))
    lonely = dataclasses.replace(box_world(), pairs=()).save(tmp_path / "lonely.yaml")
    with pytest.raises(InputError, match="no start/goal pairs"):
        run_comparison(CompareConfig(world=str(lonely)))
