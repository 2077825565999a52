"""``testbed compare``: the main job, risk-aware against shortest paths driven closed loop
(and ``risk_dynamics`` paths with a map of dynamics)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from testbed.cli.common import (
    ConfigOption,
    JsonOption,
    WorldOption,
    attributed_to,
    build_spec,
    print_json,
)
from testbed.terminal import console, friendly_errors, progress_bar
from worlds.errors import InputError


def register(app: typer.Typer) -> None:
    """Add the ``compare`` command to ``app``."""
    app.command("compare")(compare)


@friendly_errors
def compare(
    config_file: ConfigOption = None,
    world: WorldOption = None,
    seeds: Annotated[
        int | None, typer.Option(help="Runs per pair and planner (seeds 0..N-1); default 3.")
    ] = None,
    pairs: Annotated[
        str | None,
        typer.Option(
            help="Comma-separated indices of the world's pairs (default: all), or random:N "
            "for N pairs sampled in the robot's free space (places.seed)."
        ),
    ] = None,
    start: Annotated[
        str | None, typer.Option(help="Start x,y[,yaw] (m, rad); give --goal too.")
    ] = None,
    goal: Annotated[str | None, typer.Option(help="Goal x,y[,yaw] (m, rad).")] = None,
    lidar_range: Annotated[
        float | None,
        typer.Option(help="The robot's lidar range (m); default 6, as the source study."),
    ] = None,
    layer: Annotated[
        str | None, typer.Option(help="Alignability layer of the cost map (alpha_nobili).")
    ] = None,
    weight: Annotated[
        float | None, typer.Option(help="Risk weight: length + weight * integral of cost.")
    ] = None,
    planner: Annotated[str | None, typer.Option(help="OMPL planner (testbed plan --help).")] = None,
    time_limit: Annotated[
        float | None,
        typer.Option(
            help="Planning time cap per path (s); default 30 (the iteration budget ends it)."
        ),
    ] = None,
    dynamics_map: Annotated[
        Path | None,
        typer.Option(
            help="A map of dynamics (CLiFF CSV or XML, or dynamics-map's NPZ): adds the "
            "risk_dynamics planner."
        ),
    ] = None,
    dynamics_weight: Annotated[
        float | None, typer.Option(help="Weight of the map of dynamics' cost (risk_dynamics).")
    ] = None,
    dynamics_cost: Annotated[
        str | None, typer.Option(help="intensity (busy cells) or upstream (against the flow).")
    ] = None,
    out: Annotated[Path, typer.Option(help="Results folder.")] = Path("results/compare"),
    json_out: JsonOption = False,
) -> None:
    """Risk-aware vs shortest paths, each driven closed loop on MCL: the main experiment."""
    from testbed.studies.compare import CompareConfig, run_comparison, save_comparison

    overrides = {
        "world": world,
        "seeds": seeds,
        "pairs": _pairs(pairs, start, goal),
        "lidar.max_range_m": lidar_range,
        "costmap.layer": layer,
        "planner.weight": weight,
        "planner.name": planner,
        "planner.time_limit_s": time_limit,
        "planner.dynamics_map": None if dynamics_map is None else str(dynamics_map),
        "planner.dynamics_weight": dynamics_weight,
        "planner.dynamics_cost": dynamics_cost,
    }
    config = build_spec(CompareConfig, config_file, overrides)
    with (
        attributed_to(config_file, overrides),
        progress_bar("[bold]{task.description}[/]", count=True, elapsed=True) as bar,
    ):
        tasks: dict[str, Any] = {}

        def report(stage: str, done: int, total: int) -> None:
            if stage not in tasks:
                tasks[stage] = bar.add_task(stage, total=total)
            bar.update(tasks[stage], completed=done)

        comparison = run_comparison(config, progress=report)
    folder = save_comparison(comparison, out)
    stats = comparison.stats()
    if json_out:
        print_json(
            {
                "stats": stats.document(),
                "cost_map_cache_hit": comparison.cost_map_cache_hit,
                "results": folder,
            }
        )
        return
    table = Table(
        title=f"{config.world}: shortest vs risk-aware, lidar {config.lidar.max_range_m:g} m, "
        f"{config.seeds} seeds"
    )
    table.add_column("pair", overflow="fold")
    for col in ("planner", "length (m)", "success", "APE rmse (m)", "APE max (m)"):
        table.add_column(col)
    for name, entry in stats.pairs.items():
        kinds = {"shortest": entry.shortest, "risk_aware": entry.risk_aware}
        if stats.risk_dynamics is not None:
            kinds["risk_dynamics"] = stats.risk_dynamics.pairs[name]
        for kind, e in kinds.items():
            table.add_row(
                name if kind == "shortest" else "",
                kind,
                f"{e.path_length_m:.1f}",
                f"{e.success_rate:.0%}",
                f"{e.ape_rmse_m:.3f}",
                f"{e.ape_max_m:.3f}",
            )
    console.print(table)
    test = stats.paired_tests_shortest_minus_risk_aware["ape_rmse_m"]
    p_value = test.wilcoxon_p
    console.print(
        f"risk-aware paths had lower mean APE rmse in {stats.risk_aware_lower_error_pairs} "
        f"of {stats.n_pairs} pairs; paired Wilcoxon (shortest > risk-aware) over "
        f"{test.n} runs: p = {'-' if p_value is None else f'{p_value:.3g}'}"
    )
    if stats.social is not None:
        for kind, s in stats.social.planners.items():
            console.print(
                f"{kind}: personal-space intrusion {s.intrusion_time_s:.1f} s per drive, "
                f"contact in {s.drives_with_contact:.0%} of the drives, closest "
                f"{s.min_person_distance_m:.2f} m"
            )
    cache = "cached" if comparison.cost_map_cache_hit else "built"
    console.print(f"cost map {cache}; results in {folder} (summary.csv, stats.json, paths.png)")


def _pairs(pairs: str | None, start: str | None, goal: str | None) -> Any:
    """The ``pairs`` override of ``--pairs`` or ``--start``/``--goal`` (``None``: neither)."""
    from worlds.places import parse_point

    if (start is None) != (goal is None):
        raise InputError("give --start and --goal together", field="start" if goal else "goal")
    if start is not None:
        if pairs is not None:
            raise InputError("give --pairs or --start/--goal, not both", field="pairs")
        return ((parse_point(start, "start"), parse_point(goal, "goal")),)
    if pairs is None or pairs.startswith("random:"):
        return pairs
    return _int_list(pairs, "pairs")


def _int_list(text: str, field: str) -> tuple[int, ...]:
    """``"0,2,5"`` -> ``(0, 2, 5)``, or an InputError naming the option."""
    try:
        return tuple(int(v) for v in text.split(","))
    except ValueError:
        raise InputError(f"expected comma-separated integers, got {text!r}", field=field) from None
