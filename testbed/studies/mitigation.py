"""Do mitigation policies help? The same lapped runs, once per policy, paired over seeds.

:func:`run_policies` drives the study's lapped route (:func:`lapped_config`) once per seed
and per mitigation policy (:data:`testbed.control.mitigation.POLICIES`), with the
introspection monitor on, and scores every run by its largest position error and its
*lost episodes*: maximal stretches of steps whose error exceeds ``lost_m`` (1 m: the
filter is tracking a look-alike place, not a noisy version of the right one).
:func:`policy_table` gives, per policy, the medians over seeds and the paired comparison
with ``none`` (seeds where the policy lowered the max error, the lost episodes).
:func:`write_policies` writes ``policies.csv`` (one row per run) and ``policy_summary.csv``;
:func:`read_policies` reads ``policies.csv`` files back (e.g. one per policy, run apart).

Units: m, s.
"""

from __future__ import annotations

import csv
import dataclasses
import pickle
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from testbed.experiments.records import RunResult
from testbed.experiments.results import write_spec
from testbed.experiments.runner import run_experiment
from testbed.studies.alignability import StudyConfig, lapped_config

# An error above this is a lost robot, not a noisy estimate (m).
LOST_M = 1.0


@dataclass(frozen=True)
class PolicyRun:
    """One seed's run under one policy.

    Args:
        policy: The mitigation policy.
        seed: The run's seed.
        outcome: How the run ended.
        distance_m: Distance driven (m).
        ape_max_m: Largest position error (m).
        ape_mean_m: Mean position error (m).
        lost_episodes: Stretches of steps with an error above ``lost_m``.
        lost_s: Time spent lost (s).
        collisions: Blocked steps.
        recoveries: Recovery behaviours run.
        actions: Mitigation actions taken.
        flagged_share: Share of steps under the monitor's flag.
    """

    policy: str
    seed: int
    outcome: str
    distance_m: float
    ape_max_m: float
    ape_mean_m: float
    lost_episodes: int
    lost_s: float
    collisions: int
    recoveries: int
    actions: int
    flagged_share: float


def lost_episodes(error_m: NDArray[np.float64], lost_m: float = LOST_M) -> int:
    """Maximal runs of consecutive steps with ``error_m > lost_m``."""
    lost = np.asarray(error_m) > lost_m
    return int(np.count_nonzero(lost[1:] & ~lost[:-1]) + int(lost[:1].sum()))


def score_run(policy: str, seed: int, result: RunResult, dt_s: float) -> PolicyRun:
    """A run's :class:`PolicyRun`."""
    s = result.summary()
    return PolicyRun(
        policy,
        seed,
        result.outcome,
        result.distance_m,
        s.ape_max_m,
        s.ape_mean_m,
        lost_episodes(result.error_m),
        float((result.error_m > LOST_M).sum() * dt_s),
        s.collisions,
        s.recoveries,
        int((result.mitigation != "").sum()),
        float(result.monitor_flag.mean()),
    )


def run_policies(
    config: StudyConfig,
    policies: Sequence[str],
    progress: Callable[[str, int], None] | None = None,
    save_dir: Path | None = None,
) -> list[PolicyRun]:
    """Every seed of ``config`` under every policy (the monitor switched on).

    Args:
        config: The study (world, route, laps, seeds, lidar, monitor, mitigation
            parameters); its ``mitigation.policy`` is replaced by each of ``policies``.
        policies: The policies to compare (``none`` for the reference).
        progress: Called as ``progress(policy, seed)`` before each run.
        save_dir: When given, each run's series go to ``<policy>-<seed>.npz`` there
            (:func:`save_series`), e.g. to score the monitor on them later, and the run
            itself to ``<policy>-<seed>.pkl`` (for the alignability study's tests on it,
            :func:`~testbed.studies.alignability.study_run`).
    """
    rows = []
    monitor = dataclasses.replace(config.monitor, enabled=True)
    for policy in policies:
        mitigation = dataclasses.replace(config.mitigation, policy=policy)
        for seed in config.seeds:
            if progress is not None:
                progress(policy, seed)
            run = dataclasses.replace(
                lapped_config(config, seed), monitor=monitor, mitigation=mitigation
            )
            scans: list[NDArray[np.float64]] = []
            result = run_experiment(
                run, observe=lambda scan, _, out=scans: out.append(scan.ranges_m)
            )
            if save_dir is not None:
                save_series(result, np.array(scans), Path(save_dir) / f"{policy}-{seed}.npz")
                (Path(save_dir) / f"{policy}-{seed}.pkl").write_bytes(pickle.dumps(result))
            rows.append(score_run(policy, seed, result, config.dt_s))
    return rows


# The series :func:`save_series` keeps of a run.
SERIES = ("t_s", "pose_true", "pose_est", "cov", "error_m", "monitor", "monitor_flag", "mitigation")


def save_series(result: RunResult, ranges_m: NDArray[np.float64], path: Path) -> Path:
    """A run's series (:data:`SERIES`) and its scans' ``ranges_m`` in one ``.npz``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(
        path, ranges_m=ranges_m.astype(np.float32), **{k: getattr(result, k) for k in SERIES}
    )
    return path


def policy_table(rows: Sequence[PolicyRun]) -> list[dict[str, object]]:
    """Per policy: medians over seeds and the paired comparison with ``none``."""
    by = {}
    for r in rows:
        by.setdefault(r.policy, {})[r.seed] = r
    reference = by.get("none", {})
    out = []
    for policy, runs in by.items():
        seeds = sorted(runs)
        paired = [s for s in seeds if s in reference]
        out.append(
            {
                "policy": policy,
                "runs": len(seeds),
                "median_ape_max_m": float(np.median([runs[s].ape_max_m for s in seeds])),
                "lost_episodes": int(sum(runs[s].lost_episodes for s in seeds)),
                "median_lost_s": float(np.median([runs[s].lost_s for s in seeds])),
                "finished": sum(runs[s].outcome == "reached" for s in seeds),
                "collided_runs": sum(runs[s].collisions > 0 for s in seeds),
                "lower_max_than_none": sum(
                    runs[s].ape_max_m < reference[s].ape_max_m for s in paired
                ),
                "fewer_lost_than_none": sum(
                    runs[s].lost_episodes < reference[s].lost_episodes for s in paired
                ),
                "paired_seeds": len(paired),
            }
        )
    return out


def lost_within(
    error_m: NDArray[np.float64], travelled_m: NDArray[np.float64], up_to_m: float
) -> int:
    """:func:`lost_episodes` that start within the first ``up_to_m`` metres travelled."""
    lost = np.asarray(error_m) > LOST_M
    starts = np.flatnonzero(lost & ~np.r_[False, lost[:-1]])
    return int(np.count_nonzero(np.asarray(travelled_m)[starts] <= up_to_m))


def stretch_table(
    series: dict[tuple[str, int], tuple[NDArray[np.float64], NDArray[np.float64]]],
) -> list[dict[str, object]]:
    """Lost episodes on the stretch of route both runs of a pair drove.

    A run that aborts early has fewer lost episodes than one that drives every lap,
    however it fares on the way: per policy and seed paired with ``none``, this counts
    the episodes of both runs within the shorter run's distance.

    Args:
        series: ``{(policy, seed): (error_m (T,), travelled_m (T,))}``.

    Returns:
        Per policy other than ``none``: the paired seeds, the common distance (km), the
        episodes of the policy and of ``none`` on it, and the seeds where the policy had
        fewer.
    """
    out = []
    for policy in dict.fromkeys(p for p, _ in series):
        if policy == "none":
            continue
        seeds = sorted(k for p, k in series if p == policy and ("none", k) in series)
        mine = theirs = fewer = 0
        km = 0.0
        for k in seeds:
            (e1, d1), (e0, d0) = series[(policy, k)], series[("none", k)]
            common = min(float(d1[-1]), float(d0[-1]))
            a, b = lost_within(e1, d1, common), lost_within(e0, d0, common)
            mine, theirs, fewer, km = mine + a, theirs + b, fewer + (a < b), km + common / 1e3
        out.append(
            {
                "policy": policy,
                "paired_seeds": len(seeds),
                "common_km": km,
                "lost_episodes": mine,
                "none_lost_episodes": theirs,
                "fewer_lost_than_none": fewer,
            }
        )
    return out


def write_policies(config: StudyConfig, rows: Sequence[PolicyRun], out: str | Path) -> Path:
    """Write ``config.yaml``, ``policies.csv`` and ``policy_summary.csv`` under ``out``."""
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    write_spec(config, folder / "config.yaml")
    fields = [f.name for f in dataclasses.fields(PolicyRun)]
    with (folder / "policies.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(fields)
        w.writerows([getattr(r, k) for k in fields] for r in rows)
    table = policy_table(rows)
    with (folder / "policy_summary.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(table[0]))
        w.writeheader()
        w.writerows(table)
    return folder


def read_policies(paths: Sequence[str | Path]) -> list[PolicyRun]:
    """The rows of one or more ``policies.csv`` files (as :func:`write_policies` writes)."""
    types = {f.name: f.type for f in dataclasses.fields(PolicyRun)}
    cast = {"str": str, "int": int, "float": float}
    rows = []
    for path in paths:
        with Path(path).open(newline="") as f:
            for row in csv.DictReader(f):
                rows.append(PolicyRun(**{k: cast[types[k]](v) for k, v in row.items()}))
    return rows
