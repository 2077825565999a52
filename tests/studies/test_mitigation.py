"""The mitigation study's scoring: lost episodes, the paired table, the CSV round trip."""

import numpy as np

from testbed.studies.alignability import StudyConfig
from testbed.studies.mitigation import (
    PolicyRun,
    lost_episodes,
    policy_table,
    read_policies,
    write_policies,
)


def run(policy, seed, ape_max, lost):
    return PolicyRun(policy, seed, "reached", 100.0, ape_max, 0.2, lost, 3.0, 0, 1, 2, 0.1)


def test_lost_episodes_count_maximal_stretches_above_a_metre():
    assert lost_episodes(np.array([0.1, 1.5, 1.2, 0.3, 2.0, 0.2, 1.1])) == 3
    assert lost_episodes(np.array([1.5, 0.1])) == 1
    assert lost_episodes(np.zeros(4)) == 0


def test_policy_table_pairs_each_policy_with_none_over_seeds():
    rows = [run("none", s, m, k) for s, m, k in [(0, 5.0, 2), (1, 0.5, 0), (2, 3.0, 1)]]
    rows += [run("relocalise", s, m, k) for s, m, k in [(0, 1.0, 1), (1, 0.6, 0), (2, 0.9, 0)]]
    table = {r["policy"]: r for r in policy_table(rows)}
    assert table["none"]["median_ape_max_m"] == 3.0
    assert table["relocalise"]["median_ape_max_m"] == 0.9
    assert table["relocalise"]["lost_episodes"] == 1 < table["none"]["lost_episodes"] == 3
    assert table["relocalise"]["lower_max_than_none"] == 2
    assert table["relocalise"]["fewer_lost_than_none"] == 2
    assert table["relocalise"]["paired_seeds"] == 3


def test_policies_csv_reads_back(tmp_path):
    rows = [run("none", 0, 5.0, 2), run("slow_down", 0, 1.5, 1)]
    folder = write_policies(StudyConfig(laps=1, seeds=(0,)), rows, tmp_path / "out")
    assert (folder / "policy_summary.csv").is_file() and (folder / "config.yaml").is_file()
    assert read_policies([folder / "policies.csv"]) == rows


def test_stretch_table_counts_only_the_distance_both_runs_drove():
    from testbed.studies.mitigation import lost_within, stretch_table

    d = np.arange(10.0)
    assert lost_within(np.array([0, 2, 0, 0, 2, 2, 0, 0, 2, 0.0]), d, 4.0) == 2
    # none aborts after 4 m with one episode; the policy drives 9 m with two, both after 4 m.
    none = (np.array([0.0, 2.0, 0.0, 0.0, 0.0]), d[:5])
    policy = (np.array([0, 0, 0, 0, 0, 2, 0, 0, 2, 0.0]), d)
    (row,) = stretch_table({("none", 0): none, ("relocalise", 0): policy})
    assert row["lost_episodes"] == 0 < row["none_lost_episodes"] == 1
    assert row["fewer_lost_than_none"] == 1 and row["common_km"] == 0.004
