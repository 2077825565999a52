"""The comparison's records: one row per drive, and the statistics over them.

:class:`SummaryRow` is one line of ``summary.csv``; :func:`comparison_stats` turns the
rows into :class:`ComparisonStats`, written as ``stats.json``. Key names are the field
names below, documented once here.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np

# The two kinds of path compared, in table order.
PLANNER_KINDS = ("shortest", "risk_aware")


@dataclass(frozen=True)
class SummaryRow:
    """One drive of one planned path (a line of ``summary.csv``).

    Args:
        pair: ``start->goal`` waypoint names.
        planner: ``shortest`` or ``risk_aware``.
        seed: The run's seed.
        success: The robot reached the goal.
        path_length_m: Length of the planned path (m).
        planning_time_s: Wall-clock planning time (s).
        cost_integral: Integral of the cost map along the path (cost x m).
        ape_rmse_m: APE rmse of the drive (m).
        ape_mean_m: Mean APE (m).
        ape_max_m: Largest APE (m).
        time_to_goal_s: Simulated time to the goal (s); NaN when it was not reached.
        collisions: 1 if the drive ended in a collision.
        outcome: ``reached``, ``collided``, ``stuck`` or ``timed_out``.
    """

    pair: str
    planner: str
    seed: int
    success: bool
    path_length_m: float
    planning_time_s: float
    cost_integral: float
    ape_rmse_m: float
    ape_mean_m: float
    ape_max_m: float
    time_to_goal_s: float
    collisions: int
    outcome: str


SUMMARY_COLUMNS = tuple(f.name for f in fields(SummaryRow))


@dataclass(frozen=True)
class PlannerStats:
    """One planner's runs on one pair: means over seeds, and the path's length."""

    ape_rmse_m: float
    ape_max_m: float
    success_rate: float
    path_length_m: float


@dataclass(frozen=True)
class PairStats:
    """Both planners on one pair.

    Args:
        shortest: The shortest path's runs.
        risk_aware: The risk-aware path's runs.
        risk_aware_lower_error: The risk-aware runs had the lower mean APE rmse.
        length_overhead: Risk-aware length over shortest length, minus one.
    """

    shortest: PlannerStats
    risk_aware: PlannerStats
    risk_aware_lower_error: bool
    length_overhead: float


@dataclass(frozen=True)
class PairedTest:
    """A paired one-sided test of "shortest paths suffer more error", over (pair, seed).

    Args:
        n: Number of pairs of runs.
        mean_difference: Mean of shortest minus risk-aware.
        wilcoxon_p: Wilcoxon signed-rank p-value; ``None`` with fewer than two runs or
            no difference at all.
        t_test_p: One-sample t-test p-value of the differences; ``None`` likewise.
    """

    n: int
    mean_difference: float
    wilcoxon_p: float | None
    t_test_p: float | None


@dataclass(frozen=True)
class ComparisonStats:
    """Everything ``stats.json`` holds.

    Args:
        pairs: Per pair name, both planners' statistics.
        risk_aware_lower_error_pairs: Pairs where risk-aware had the lower mean APE rmse.
        n_pairs: Pairs compared.
        paired_tests_shortest_minus_risk_aware: Per metric (``ape_rmse_m``, ``ape_max_m``).
    """

    pairs: dict[str, PairStats]
    risk_aware_lower_error_pairs: int
    n_pairs: int
    paired_tests_shortest_minus_risk_aware: dict[str, PairedTest]


def comparison_stats(rows: Sequence[SummaryRow]) -> ComparisonStats:
    """Mean APE per pair and planner, and paired one-sided tests across (pair, seed).

    The test asks whether shortest paths suffer more error than risk-aware ones on the
    same pair and seed: Wilcoxon signed-rank (no normality assumed) and a paired t-test,
    on the APE rmse and on the APE max.
    """
    from scipy import stats as st

    table: dict[tuple[str, str], dict[int, SummaryRow]] = {}
    for r in rows:
        table.setdefault((r.pair, r.planner), {})[r.seed] = r
    pair_names = list(dict.fromkeys(r.pair for r in rows))
    per_pair = {}
    for name in pair_names:
        kinds = {}
        for kind in PLANNER_KINDS:
            runs = list(table.get((name, kind), {}).values())
            kinds[kind] = PlannerStats(
                ape_rmse_m=float(np.mean([r.ape_rmse_m for r in runs])),
                ape_max_m=float(np.mean([r.ape_max_m for r in runs])),
                success_rate=float(np.mean([r.success for r in runs])),
                path_length_m=float(runs[0].path_length_m),
            )
        short, risk = kinds["shortest"], kinds["risk_aware"]
        per_pair[name] = PairStats(
            shortest=short,
            risk_aware=risk,
            risk_aware_lower_error=risk.ape_rmse_m < short.ape_rmse_m,
            length_overhead=risk.path_length_m / short.path_length_m - 1.0,
        )
    tests = {}
    for metric in ("ape_rmse_m", "ape_max_m"):
        short_values, risk_values = [], []
        for name in pair_names:
            a, b = table.get((name, "shortest"), {}), table.get((name, "risk_aware"), {})
            for seed in sorted(set(a) & set(b)):
                short_values.append(getattr(a[seed], metric))
                risk_values.append(getattr(b[seed], metric))
        diff = np.array(short_values) - np.array(risk_values)
        testable = len(diff) >= 2 and bool(np.any(diff != 0.0))
        tests[metric] = PairedTest(
            n=len(diff),
            mean_difference=float(np.mean(diff)),
            wilcoxon_p=float(st.wilcoxon(diff, alternative="greater").pvalue) if testable else None,
            t_test_p=float(st.ttest_1samp(diff, 0.0, alternative="greater").pvalue)
            if testable
            else None,
        )
    return ComparisonStats(
        pairs=per_pair,
        risk_aware_lower_error_pairs=int(sum(p.risk_aware_lower_error for p in per_pair.values())),
        n_pairs=len(per_pair),
        paired_tests_shortest_minus_risk_aware=tests,
    )
