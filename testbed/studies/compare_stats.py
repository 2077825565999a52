"""The comparison's records: one row per drive, and the statistics over them.

:class:`SummaryRow` is one line of ``summary.csv``; with actors in the world,
:class:`SocialRow` is one line of ``social.csv`` (the drive's personal-space intrusions,
contacts and distance to people, :mod:`testbed.experiments.social`).
:func:`comparison_stats` turns the rows into :class:`ComparisonStats`, written as
``stats.json``: the two planners always, the third (``risk_dynamics``, with a map of
dynamics) and the social statistics (with actors) only when they ran, so that a comparison
without them writes the same file as before they existed. Key names are the field names
below, documented once here.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np

# The two kinds of path compared, in table order.
PLANNER_KINDS = ("shortest", "risk_aware")
# The third kind, with a map of dynamics: risk-aware plus the map's cost.
DYNAMICS_KIND = "risk_dynamics"
# Metrics of the paired tests on the localisation error.
APE_METRICS = ("ape_rmse_m", "ape_max_m")
# Metrics of the paired tests on the social rows.
SOCIAL_METRICS = ("intrusion_time_s", "person_collisions")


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
class SocialRow:
    """One drive among people (a line of ``social.csv``).

    Args:
        pair, planner, seed: As :class:`SummaryRow`.
        intrusion_time_s: Time the nearest person was within the personal zone or closer
            (disc to disc under 1.2 m; HuNavSim's intimate plus personal zones) (s).
        intimate_time_s: Of which under 0.45 m (s).
        person_collisions: Steps the robot's motion was blocked by a person.
        min_person_distance_m: Smallest disc-to-disc distance to a person (m).
    """

    pair: str
    planner: str
    seed: int
    intrusion_time_s: float
    intimate_time_s: float
    person_collisions: int
    min_person_distance_m: float


SOCIAL_COLUMNS = tuple(f.name for f in fields(SocialRow))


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
    """A paired one-sided test of "the first kind's runs score higher than the second's"
    (e.g. "shortest paths suffer more error"), over (pair, seed).

    Args:
        n: Number of pairs of runs.
        mean_difference: Mean of the first minus the second (shortest minus risk-aware).
        wilcoxon_p: Wilcoxon signed-rank p-value; ``None`` with fewer than two runs or
            no difference at all.
        t_test_p: One-sample t-test p-value of the differences; ``None`` likewise.
    """

    n: int
    mean_difference: float
    wilcoxon_p: float | None
    t_test_p: float | None


@dataclass(frozen=True)
class DynamicsStats:
    """The third planner (``risk_dynamics``) against the other two.

    Args:
        pairs: Per pair name, its statistics.
        length_overhead: Per pair, its length over the shortest path's, minus one.
        length_overhead_over_risk_aware: Per pair, its length over the risk-aware path's,
            minus one.
        paired_tests_risk_aware_minus_risk_dynamics: Per metric of :data:`APE_METRICS`
            (does the map of dynamics lower the error?).
        paired_tests_shortest_minus_risk_dynamics: Likewise against the shortest paths.
    """

    pairs: dict[str, PlannerStats]
    length_overhead: dict[str, float]
    length_overhead_over_risk_aware: dict[str, float]
    paired_tests_risk_aware_minus_risk_dynamics: dict[str, PairedTest]
    paired_tests_shortest_minus_risk_dynamics: dict[str, PairedTest]


@dataclass(frozen=True)
class SocialPlannerStats:
    """One planner's drives among people, over every pair and seed.

    Args:
        intrusion_time_s: Mean intrusion time per drive (s).
        intimate_time_s: Mean intimate-zone time per drive (s).
        person_collisions: Mean contact steps per drive.
        drives_with_contact: Share of the drives with at least one contact.
        min_person_distance_m: Smallest distance to a person over the drives (m).
        median_min_person_distance_m: Median over the drives of each one's smallest (m).
    """

    intrusion_time_s: float
    intimate_time_s: float
    person_collisions: float
    drives_with_contact: float
    min_person_distance_m: float
    median_min_person_distance_m: float


@dataclass(frozen=True)
class SocialStats:
    """The drives among people by planner, and paired tests against the last kind.

    Args:
        planners: Per planner kind, its statistics.
        reference: The kind the tests ask about: ``risk_dynamics`` when it ran, else
            ``risk_aware``.
        paired_tests: Per other kind ``K``, the tests of "``K``'s drives intrude more than
            the reference's" (``K`` minus reference) per metric of :data:`SOCIAL_METRICS`.
    """

    planners: dict[str, SocialPlannerStats]
    reference: str
    paired_tests: dict[str, dict[str, PairedTest]]


@dataclass(frozen=True)
class ComparisonStats:
    """Everything ``stats.json`` holds (:meth:`document`).

    Args:
        pairs: Per pair name, both planners' statistics.
        risk_aware_lower_error_pairs: Pairs where risk-aware had the lower mean APE rmse.
        n_pairs: Pairs compared.
        paired_tests_shortest_minus_risk_aware: Per metric (``ape_rmse_m``, ``ape_max_m``).
        risk_dynamics: The third planner's statistics; ``None`` when it did not run.
        social: The social statistics; ``None`` without actors.
    """

    pairs: dict[str, PairStats]
    risk_aware_lower_error_pairs: int
    n_pairs: int
    paired_tests_shortest_minus_risk_aware: dict[str, PairedTest]
    risk_dynamics: DynamicsStats | None = None
    social: SocialStats | None = None

    def document(self) -> dict[str, object]:
        """The fields for ``stats.json``, leaving out the parts that did not run."""
        return {f.name: v for f in fields(self) if (v := getattr(self, f.name)) is not None}


def paired_test(a: Sequence[float], b: Sequence[float]) -> PairedTest:
    """One-sided paired tests of ``a > b``: Wilcoxon signed-rank and a t-test on ``a - b``;
    no p-values with fewer than two pairs or no difference at all."""
    from scipy import stats as st

    diff = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    testable = len(diff) >= 2 and bool(np.any(diff != 0.0))
    return PairedTest(
        n=len(diff),
        mean_difference=float(np.mean(diff)) if len(diff) else float("nan"),
        wilcoxon_p=float(st.wilcoxon(diff, alternative="greater").pvalue) if testable else None,
        t_test_p=float(st.ttest_1samp(diff, 0.0, alternative="greater").pvalue)
        if testable
        else None,
    )


# Rows by (pair, planner), then by seed.
_Table = dict[tuple[str, str], dict[int, object]]


def _by_kind(rows: Sequence[SummaryRow] | Sequence[SocialRow]) -> _Table:
    table: _Table = {}
    for r in rows:
        table.setdefault((r.pair, r.planner), {})[r.seed] = r
    return table


def _paired(table: _Table, pair_names: list[str], a: str, b: str, metric: str) -> PairedTest:
    """:func:`paired_test` of ``metric`` between kinds ``a`` and ``b`` over (pair, seed)."""
    a_values, b_values = [], []
    for name in pair_names:
        ra, rb = table.get((name, a), {}), table.get((name, b), {})
        for seed in sorted(set(ra) & set(rb)):
            a_values.append(getattr(ra[seed], metric))
            b_values.append(getattr(rb[seed], metric))
    return paired_test(a_values, b_values)


def _planner_stats(runs: list[SummaryRow]) -> PlannerStats:
    return PlannerStats(
        ape_rmse_m=float(np.mean([r.ape_rmse_m for r in runs])),
        ape_max_m=float(np.mean([r.ape_max_m for r in runs])),
        success_rate=float(np.mean([r.success for r in runs])),
        path_length_m=float(runs[0].path_length_m),
    )


def comparison_stats(
    rows: Sequence[SummaryRow], social: Sequence[SocialRow] | None = None
) -> ComparisonStats:
    """Mean APE per pair and planner, and paired one-sided tests across (pair, seed).

    The test asks whether shortest paths suffer more error than risk-aware ones on the
    same pair and seed: Wilcoxon signed-rank (no normality assumed) and a paired t-test,
    on the APE rmse and on the APE max. Rows of ``risk_dynamics`` add
    :class:`DynamicsStats`; ``social`` rows add :class:`SocialStats`.
    """
    table = _by_kind(rows)
    pair_names = list(dict.fromkeys(r.pair for r in rows))
    per_pair = {}
    for name in pair_names:
        kinds = {kind: _planner_stats(list(table[(name, kind)].values())) for kind in PLANNER_KINDS}
        short, risk = kinds["shortest"], kinds["risk_aware"]
        per_pair[name] = PairStats(
            shortest=short,
            risk_aware=risk,
            risk_aware_lower_error=risk.ape_rmse_m < short.ape_rmse_m,
            length_overhead=risk.path_length_m / short.path_length_m - 1.0,
        )
    tests = {m: _paired(table, pair_names, "shortest", "risk_aware", m) for m in APE_METRICS}
    kinds = [*PLANNER_KINDS, DYNAMICS_KIND] if any(k == DYNAMICS_KIND for _, k in table) else []
    return ComparisonStats(
        pairs=per_pair,
        risk_aware_lower_error_pairs=int(sum(p.risk_aware_lower_error for p in per_pair.values())),
        n_pairs=len(per_pair),
        paired_tests_shortest_minus_risk_aware=tests,
        risk_dynamics=_dynamics_stats(table, pair_names, per_pair) if kinds else None,
        social=None if social is None else social_stats(social, kinds or list(PLANNER_KINDS)),
    )


def _dynamics_stats(
    table: _Table, pair_names: list[str], per_pair: dict[str, PairStats]
) -> DynamicsStats:
    stats = {n: _planner_stats(list(table[(n, DYNAMICS_KIND)].values())) for n in pair_names}
    length = {n: s.path_length_m for n, s in stats.items()}
    return DynamicsStats(
        pairs=stats,
        length_overhead={n: length[n] / per_pair[n].shortest.path_length_m - 1.0 for n in length},
        length_overhead_over_risk_aware={
            n: length[n] / per_pair[n].risk_aware.path_length_m - 1.0 for n in length
        },
        paired_tests_risk_aware_minus_risk_dynamics={
            m: _paired(table, pair_names, "risk_aware", DYNAMICS_KIND, m) for m in APE_METRICS
        },
        paired_tests_shortest_minus_risk_dynamics={
            m: _paired(table, pair_names, "shortest", DYNAMICS_KIND, m) for m in APE_METRICS
        },
    )


def social_stats(rows: Sequence[SocialRow], kinds: Sequence[str]) -> SocialStats:
    """Per planner means of the social rows, and paired one-sided tests over (pair, seed)
    of "each other kind intrudes more than the last of ``kinds``" (:class:`SocialStats`)."""
    table = _by_kind(rows)
    pair_names = list(dict.fromkeys(r.pair for r in rows))
    planners = {}
    for kind in kinds:
        runs = [r for r in rows if r.planner == kind]
        closest = np.array([r.min_person_distance_m for r in runs], dtype=float)
        planners[kind] = SocialPlannerStats(
            intrusion_time_s=float(np.mean([r.intrusion_time_s for r in runs])),
            intimate_time_s=float(np.mean([r.intimate_time_s for r in runs])),
            person_collisions=float(np.mean([r.person_collisions for r in runs])),
            drives_with_contact=float(np.mean([r.person_collisions > 0 for r in runs])),
            min_person_distance_m=float(np.nanmin(closest))
            if np.isfinite(closest).any()
            else float("nan"),
            median_min_person_distance_m=float(np.nanmedian(closest))
            if np.isfinite(closest).any()
            else float("nan"),
        )
    reference = kinds[-1]
    tests = {
        kind: {m: _paired(table, pair_names, kind, reference, m) for m in SOCIAL_METRICS}
        for kind in kinds[:-1]
    }
    return SocialStats(planners, reference, tests)
