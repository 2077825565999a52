"""The comparison experiment: plumbing on a small room, statistics on known rows."""

from __future__ import annotations

import csv
import dataclasses
import json

import numpy as np
import pytest
from helpers import box_world
from typer.testing import CliRunner

from testbed.cli.main import app
from testbed.experiments.compare import (
    SUMMARY_COLUMNS,
    CompareConfig,
    comparison_stats,
    run_comparison,
    save_comparison,
)
from testbed.experiments.runner import ExperimentConfig
from testbed.localisation.mcl import MCLConfig
from worlds.errors import InputError

FAST_EXPERIMENT = ExperimentConfig(mcl=MCLConfig(min_particles=200, max_particles=300))


@pytest.fixture(scope="module")
def room_file(tmp_path_factory):
    return box_world().save(tmp_path_factory.mktemp("room") / "room.yaml")


@pytest.fixture(scope="module")
def comparison(room_file, tmp_path_factory):
    config = CompareConfig(
        cache_dir=str(tmp_path_factory.mktemp("cache")),
        world=str(room_file),
        seeds=2,
        lidar_range_m=4.0,
        time_limit_s=30.0,  # a safety cap: the planners' iteration budgets end the search
        experiment=FAST_EXPERIMENT,
    )
    return run_comparison(config)


def test_every_pair_planner_and_seed_is_driven(comparison):
    rows = comparison.rows()
    assert len(rows) == 1 * 2 * 2
    assert {(r["planner"], r["seed"]) for r in rows} == {
        (k, s) for k in ("shortest", "risk_aware") for s in (0, 1)
    }
    for r in rows:
        assert r["success"] and r["collisions"] == 0
        assert r["ape_rmse_m"] < 0.2
        assert r["time_to_goal_s"] > 0.0


def test_each_planner_wins_on_its_own_objective(comparison):
    plans = comparison.pairs[0].plans
    short, risk = plans["shortest"], plans["risk_aware"]
    # The shortest path is no longer, the risk-aware one carries no more risk (1 % slack
    # for the sampling planner).
    assert short.length_m <= risk.length_m * 1.01
    assert risk.cost_integral <= short.cost_integral * 1.01 + 1e-9
    assert np.all((comparison.cost >= 0.0) & (comparison.cost <= 1.0))


def test_same_config_same_numbers(comparison):
    again = run_comparison(comparison.config)

    def timeless(rows):
        return [{k: v for k, v in r.items() if k != "planning_time_s"} for r in rows]

    assert timeless(again.rows()) == timeless(comparison.rows())
    assert again.cost_map_cache_hit  # the second build reads the cache


def test_save_writes_the_results_folder(comparison, tmp_path):
    out = save_comparison(comparison, tmp_path / "cmp")
    with (out / "summary.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == SUMMARY_COLUMNS
    assert len(rows) == 4
    assert {"pairs", "paired_tests_shortest_minus_risk_aware"} <= set(
        json.loads((out / "stats.json").read_text())
    )
    runs = sorted(p.name for p in (out / "runs").iterdir())
    assert runs[0] == "start-to-goal-risk_aware-seed0" and len(runs) == 4
    assert (out / "runs" / runs[0] / "summary.json").exists()
    for figure in ("paths.png", "errors.png"):
        assert (out / figure).stat().st_size > 10_000


def _rows(errors):
    """Rows for pairs ``p0, p1, ...`` from ``{pair: (shortest, risk) per seed}``."""
    rows = []
    for i, per_seed in enumerate(errors):
        for seed, (short, risk) in enumerate(per_seed):
            for kind, e, length in (("shortest", short, 10.0), ("risk_aware", risk, 12.0)):
                rows.append(
                    {
                        "pair": f"p{i}",
                        "planner": kind,
                        "seed": seed,
                        "success": True,
                        "path_length_m": length,
                        "ape_rmse_m": e,
                        "ape_max_m": 2 * e,
                    }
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
    assert stats["risk_aware_lower_error_pairs"] == 3 and stats["n_pairs"] == 4
    assert stats["pairs"]["p0"]["shortest"]["ape_rmse_m"] == pytest.approx(0.55)
    assert stats["pairs"]["p0"]["length_overhead"] == pytest.approx(0.2)
    test = stats["paired_tests_shortest_minus_risk_aware"]["ape_rmse_m"]
    assert test["n"] == 8 and test["mean_difference"] == pytest.approx(0.2875)
    assert test["wilcoxon_p"] < 0.05
    # Reversed roles: no evidence that shortest paths err more.
    swapped = [[(r, s) for s, r in per_seed] for per_seed in errors]
    flipped = comparison_stats(_rows(swapped))["paired_tests_shortest_minus_risk_aware"]
    assert flipped["ape_rmse_m"]["wilcoxon_p"] > 0.5


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"seeds": 0}, "seeds"),
        ({"layer": "beauty"}, "layer"),
        ({"lidar_range_m": -1.0}, "lidar_range_m"),
    ],
)
def test_bad_config(kwargs, field):
    with pytest.raises(InputError) as info:
        CompareConfig(**kwargs)
    assert info.value.field == field


def test_pair_index_out_of_range_and_world_without_pairs(room_file, tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    with pytest.raises(InputError, match="pair index 3"):
        run_comparison(CompareConfig(world=str(room_file), pairs=(3,)))
    lonely = dataclasses.replace(box_world(), pairs=()).save(tmp_path / "lonely.yaml")
    with pytest.raises(InputError, match="no start/goal pairs"):
        run_comparison(CompareConfig(world=str(lonely)))


def test_cli_compare(room_file, tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    result = CliRunner().invoke(
        app,
        [
            "compare",
            "--world",
            str(room_file),
            "--seeds",
            "1",
            "--lidar-range",
            "4",
            "--time-limit",
            "30",
            "--out",
            str(tmp_path / "c"),
        ],
    )
    assert result.exit_code == 0, result.output
    assert "risk-aware paths had lower mean APE rmse in" in result.output
    assert (tmp_path / "c" / "summary.csv").exists()
    bad = CliRunner().invoke(app, ["compare", "--world", str(room_file), "--pairs", "x"])
    assert bad.exit_code == 2 and "comma-separated" in bad.output
