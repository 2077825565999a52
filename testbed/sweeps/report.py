"""A sweep's report from the results database: tables by swept field, the error-length front.

:func:`build_report` reads one sweep's finished runs (the ``sweep_results`` view of
:mod:`~testbed.sweeps.db`) and groups them by the swept fields and the
planner: mean and median APE rmse (m), success rate, collisions, mean planned path length
(m) and its overhead over the point's shortest paths, and where both planners drove the
same (pair, seed) the paired one-sided Wilcoxon test of "shortest paths suffer more
error" (:func:`~testbed.studies.compare_stats.comparison_stats`).

The risk-weight front: per world and lidar range, each risk weight ``planner.weight``
(lambda) is a point (path-length overhead over the shortest paths, mean APE rmse of the
risk-aware runs), both averaged over pairs and seeds. The front is its non-dominated
points; its knee is the front point of least overhead that has :data:`KNEE_SHARE` (90 %)
of the error reduction the front offers: where more weight stops buying error for length
(a rule that near-equal paths whose errors differ by seed noise do not move).
:func:`save_report` writes ``groups.csv``, ``runs.csv``, ``pareto.csv``, ``pareto.png`` and
``index.html``.

A search sweep (:mod:`~testbed.sweeps.search`) adds its history: each trial's values and
objective and the best so far (:func:`read_trials`), the best trial, ``trials.csv`` and
``search.png``.
"""

from __future__ import annotations

import json
import math
import sqlite3
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from testbed.studies.compare_stats import PLANNER_KINDS, SummaryRow, comparison_stats
from testbed.sweeps.records import FrontPoint
from worlds.errors import InputError

# The knee of a front has this share of the error reduction from its shortest end to its
# lowest-error end.
KNEE_SHARE = 0.9


@dataclass(frozen=True)
class Group:
    """The runs of one planner at one combination of swept values.

    Args:
        values: ``{dotted.field: value}`` of the point.
        planner: ``shortest`` or ``risk_aware``.
        runs: Finished runs.
        ape_rmse_mean_m, ape_rmse_median_m: Mean and median APE rmse over them (m).
        success_rate: Share that reached the goal.
        collisions: Runs that ended in a collision.
        path_length_m: Mean planned path length (m).
        length_overhead: Mean over pairs of length over the shortest path's, minus one.
        wilcoxon_p: Paired one-sided Wilcoxon p (shortest > risk-aware APE rmse) over the
            point's (pair, seed) pairs, on the risk-aware row; ``None`` without a pairing.
    """

    values: dict[str, Any]
    planner: str
    runs: int
    ape_rmse_mean_m: float
    ape_rmse_median_m: float
    success_rate: float
    collisions: int
    path_length_m: float
    length_overhead: float
    wilcoxon_p: float | None


@dataclass(frozen=True)
class SweepReport:
    """A sweep's report (see the module docstring)."""

    sweep: str
    fields: tuple[str, ...]
    n_runs: int
    n_failed: int
    groups: tuple[Group, ...]
    front: tuple[FrontPoint, ...]
    knees: tuple[FrontPoint, ...]
    runs: pd.DataFrame
    trials: pd.DataFrame | None = None
    minimize: bool = True

    @property
    def best_trial(self) -> pd.Series | None:
        """A search's best trial (``number``, the fields, ``value``); ``None`` for a grid."""
        if self.trials is None or self.trials.value.isna().all():
            return None
        values = self.trials.value
        return self.trials.loc[values.idxmin() if self.minimize else values.idxmax()]


def read_sweep(
    db_path: str | Path, sweep: str | None = None
) -> tuple[str, list[str], pd.DataFrame]:
    """A sweep's members joined with their runs, one column per swept field.

    Returns:
        ``(name, swept fields, frame)``; the frame has the ``sweep_results`` columns plus
        one per swept field (its value at the run's point).

    Raises:
        InputError: No such database, no sweep in it, or no sweep of that name.
    """
    path = Path(db_path)
    if not path.is_file():
        raise InputError(f"no results database at {path}", hint="run testbed sweep first")
    con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        sweeps = pd.read_sql("SELECT name, fields FROM sweeps ORDER BY updated_at", con)
        if sweeps.empty:
            raise InputError(f"{path} holds no sweep", hint="run testbed sweep first")
        if sweep is None:
            sweep = str(sweeps.name.iloc[-1])
        if sweep not in set(sweeps.name):
            raise InputError(
                f"no sweep {sweep!r} in {path}",
                field="sweep",
                hint=f"one of {', '.join(sweeps.name)}",
            )
        fields = json.loads(sweeps.set_index("name").fields[sweep])
        frame = pd.read_sql("SELECT * FROM sweep_results WHERE sweep = ?", con, params=(sweep,))
    finally:
        con.close()
    values = pd.DataFrame([json.loads(v) for v in frame.point_values], index=frame.index)
    for name in fields:
        frame[name] = values[name].map(_label) if name in values else None
    return sweep, fields, frame


def build_report(db_path: str | Path, sweep: str | None = None) -> SweepReport:
    """Group a sweep's runs and find its risk-weight front (see the module docstring)."""
    name, fields, frame = read_sweep(db_path, sweep)
    done = frame[frame.status == "done"]
    trials, minimize = read_trials(db_path, name)
    return SweepReport(
        sweep=name,
        fields=tuple(fields),
        n_runs=frame.key.nunique(),
        n_failed=int(frame[frame.status == "failed"].key.nunique()),
        groups=tuple(_groups(done, fields)),
        front=(front := tuple(_front(done))),
        knees=tuple(_knees(front)),
        runs=frame,
        trials=trials,
        minimize=minimize,
    )


def read_trials(db_path: str | Path, sweep: str) -> tuple[pd.DataFrame | None, bool]:
    """A search's trials in number order, and whether it minimises.

    Returns:
        ``(trials, minimize)``: ``trials`` has ``number``, one column per searched field,
        ``value`` (NaN: no run gave one) and ``best_so_far``; ``None`` for a grid sweep.
    """
    con = sqlite3.connect(f"file:{Path(db_path)}?mode=ro", uri=True)
    try:
        (spec,) = con.execute("SELECT spec FROM sweeps WHERE name = ?", (sweep,)).fetchone()
        rows = con.execute(
            "SELECT number, params, value FROM search_trials WHERE sweep = ? ORDER BY number",
            (sweep,),
        ).fetchall()
    finally:
        con.close()
    search = json.loads(spec).get("search")
    if search is None:
        return None, True
    minimize = search["objective"]["direction"] == "minimize"
    trials = pd.DataFrame(
        [{"number": n, **json.loads(p), "value": math.nan if v is None else v} for n, p, v in rows],
        columns=["number", *search["fields"], "value"],
    )
    trials["best_so_far"] = trials.value.cummin() if minimize else trials.value.cummax()
    return trials, minimize


def save_report(report: SweepReport, out_dir: str | Path) -> Path:
    """Write ``groups.csv``, ``runs.csv``, ``pareto.csv``, ``pareto.png`` and ``index.html``
    (the report as a web page, :mod:`testbed.figures.pages`), and for a search
    ``trials.csv`` and ``search.png``; returns the folder."""
    from testbed.figures.pages import write_sweep_page
    from testbed.figures.sweep import plot_pareto, plot_search

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    groups = pd.DataFrame(
        [
            {**g.values, **{k: v for k, v in g.__dict__.items() if k != "values"}}
            for g in report.groups
        ]
    )
    groups.to_csv(out / "groups.csv", index=False)
    report.runs.to_csv(out / "runs.csv", index=False)
    pd.DataFrame([p.__dict__ for p in report.front]).to_csv(out / "pareto.csv", index=False)
    plot_pareto(report.front, report.knees, f"{report.sweep}: error vs length", out / "pareto.png")
    if report.trials is not None:
        report.trials.to_csv(out / "trials.csv", index=False)
        plot_search(report.trials, f"{report.sweep}: objective by trial", out / "search.png")
    write_sweep_page(out, report.sweep)
    return out


def _groups(done: pd.DataFrame, fields: list[str]) -> list[Group]:
    """Per point (in sweep order) and planner, the runs' statistics."""
    out = []
    for _, rows in done.groupby("point", sort=True):
        values = {f: rows[f].iloc[0] for f in fields}
        p_value = _paired_p(rows)
        for kind in PLANNER_KINDS:
            part = rows[rows.planner == kind]
            if part.empty:
                continue
            overhead = length_overhead(part, rows[rows.planner == "shortest"])
            out.append(
                Group(
                    values=values,
                    planner=kind,
                    runs=len(part),
                    ape_rmse_mean_m=float(part.ape_rmse_m.mean()),
                    ape_rmse_median_m=float(part.ape_rmse_m.median()),
                    success_rate=float(part.success.mean()),
                    collisions=int(part.collisions.sum()),
                    path_length_m=float(part.path_length_m.mean()),
                    length_overhead=float(overhead),
                    wilcoxon_p=p_value if kind == "risk_aware" else None,
                )
            )
    return out


def length_overhead(rows: pd.DataFrame, shortest: pd.DataFrame) -> float:
    """Mean over pairs of the rows' mean path length over the shortest rows' (same pair),
    minus one; NaN where no pair has both."""
    lengths = rows.groupby("pair").path_length_m.mean()
    short = shortest.groupby("pair").path_length_m.mean()
    return float((lengths / short.reindex(lengths.index) - 1.0).mean())


def _paired_p(rows: pd.DataFrame) -> float | None:
    """The point's paired Wilcoxon p over the (pair, seed) both planners drove."""
    both = rows.groupby(["pair", "seed"]).planner.nunique()
    paired = both[both == len(PLANNER_KINDS)].index
    if len(paired) == 0:
        return None
    keep = rows.set_index(["pair", "seed"]).index.isin(paired)
    summary = [_summary_row(r) for r in rows[keep].itertuples()]
    return comparison_stats(summary).paired_tests_shortest_minus_risk_aware["ape_rmse_m"].wilcoxon_p


def _summary_row(r: Any) -> SummaryRow:
    def number(v: Any) -> float:
        return math.nan if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)

    return SummaryRow(
        pair=r.pair,
        planner=r.planner,
        seed=int(r.seed),
        success=bool(r.success),
        path_length_m=number(r.path_length_m),
        planning_time_s=number(r.planning_time_s),
        cost_integral=number(r.cost_integral),
        ape_rmse_m=number(r.ape_rmse_m),
        ape_mean_m=number(r.ape_mean_m),
        ape_max_m=number(r.ape_max_m),
        time_to_goal_s=number(r.time_to_goal_s),
        collisions=int(r.collisions),
        outcome=r.outcome,
    )


def _front(done: pd.DataFrame) -> list[FrontPoint]:
    """Per world and lidar range, each risk weight's (overhead, error); front marked."""
    out = []
    shortest_rows = done[done.planner == "shortest"]
    risk_rows = done[done.planner == "risk_aware"]
    for (world, lidar), risk in risk_rows.groupby(["world", "lidar_range_m"], sort=True):
        short = shortest_rows[
            (shortest_rows.world == world) & (shortest_rows.lidar_range_m == lidar)
        ]
        points = []
        for weight, rows in risk.groupby("weight", sort=True):
            overhead = length_overhead(rows, short)
            points.append((float(weight), float(rows.ape_rmse_m.mean()), overhead))
        for weight, error, overhead in points:
            dominated = any(
                e <= error and o <= overhead and (e < error or o < overhead) for _, e, o in points
            )
            out.append(FrontPoint(str(world), float(lidar), weight, error, overhead, not dominated))
    return out


def _knees(front: tuple[FrontPoint, ...]) -> list[FrontPoint]:
    """Per world and lidar range, the cheapest front point with :data:`KNEE_SHARE` of the
    front's error reduction."""
    panels: dict[tuple[str, float], list[FrontPoint]] = {}
    for p in front:
        if p.on_front:
            panels.setdefault((p.world, p.lidar_range_m), []).append(p)
    knees = []
    for points in panels.values():
        pts = sorted(points, key=lambda p: p.length_overhead)  # error falls along the front
        errors = [p.ape_rmse_m for p in pts]
        bar = min(errors) + (1.0 - KNEE_SHARE) * (max(errors) - min(errors))
        knees.append(next(p for p in pts if p.ape_rmse_m <= bar))
    return knees


def _label(value: Any) -> Any:
    """A swept value as a table cell: lists as text, numbers and text as they are."""
    return json.dumps(value) if isinstance(value, (list, dict)) else value
