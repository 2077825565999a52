"""``testbed record`` and ``testbed replay``: a closed-loop run as a ROS 2 bag, and any
localiser run offline on a bag."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from testbed.cli.common import (
    ConfigOption,
    JsonOption,
    LocaliserOption,
    WorldOption,
    attributed_to,
    build_spec,
    print_json,
)
from testbed.terminal import console, err_console, friendly_errors, progress_bar

ScanTopic = Annotated[str, typer.Option(help="LaserScan topic.")]
OdomTopic = Annotated[str, typer.Option(help="Odometry topic (nav_msgs/Odometry).")]
TruthTopic = Annotated[
    str, typer.Option(help="Ground-truth topic (PoseStamped or Odometry, map frame).")
]


def register(app: typer.Typer) -> None:
    """Add the ``record`` and ``replay`` commands to ``app``."""
    app.command("record")(record)
    app.command("replay")(replay)


@friendly_errors
def record(
    out: Annotated[Path, typer.Option(help="Folder: results, map.yaml/.pgm and bag/.")],
    config_file: ConfigOption = None,
    world: WorldOption = None,
    route: Annotated[str | None, typer.Option(help="Route to drive.")] = None,
    seed: Annotated[int | None, typer.Option(help="Seed of the simulator and filter.")] = None,
    localiser: LocaliserOption = None,
    storage: Annotated[str, typer.Option(help="Bag storage: sqlite3 or mcap.")] = "sqlite3",
    json_out: JsonOption = False,
) -> None:
    """Drive a route like `testbed drive` and write it as a ROS 2 bag (LaserScan, Odometry,
    TF, ground truth, initial pose, estimate) with the map beside it."""
    from testbed.experiments.spec import ExperimentConfig
    from testbed.io.bags import BagTopics, record_run
    from worlds.config import from_mapping

    overrides = {"world": world, "route": route, "seed": seed, "localiser.name": localiser}
    config = build_spec(ExperimentConfig, config_file, overrides)
    topics = from_mapping(BagTopics, {"storage": storage})
    with (
        attributed_to(config_file, overrides),
        progress_bar(
            "[bold]record[/]", "{task.completed:.1f} / {task.total:.0f} s simulated", elapsed=True
        ) as bar,
    ):
        task = bar.add_task("record", total=config.time_limit_s)
        rec = record_run(config, out, topics, lambda t, _l: bar.update(task, completed=t))
    s = rec.result.summary()
    if json_out:
        print_json({"summary": s, "bag": rec.bag, "map": rec.map_yaml, "messages": rec.messages})
        return
    table = Table(title=f"record {config.world} ({s.outcome})", show_header=False)
    table.add_row("APE rmse / max", f"{s.ape_rmse_m:.3f} m / {s.ape_max_m:.3f} m")
    table.add_row("bag", f"{rec.bag} ({storage}, {rec.messages} messages)")
    table.add_row("map", str(rec.map_yaml))
    table.add_row("results", str(rec.folder))
    console.print(table)


@friendly_errors
def replay(
    bag: Annotated[Path, typer.Argument(help="rosbag2 folder (sqlite3 or MCAP).")],
    out: Annotated[Path, typer.Option(help="Results folder.")],
    map_yaml: Annotated[
        Path | None,
        typer.Option("--map", help="Map YAML (default: map.yaml beside the bag folder)."),
    ] = None,
    config_file: ConfigOption = None,
    localiser: LocaliserOption = None,
    seed: Annotated[int | None, typer.Option(help="Seed of the localiser's stream.")] = None,
    scan_topic: ScanTopic = "/scan",
    odom_topic: OdomTopic = "/odom",
    truth_topic: TruthTopic = "/ground_truth",
    initial_pose: Annotated[
        str | None,
        typer.Option(help="Start pose x,y,yaw (default: the bag's /initialpose or truth)."),
    ] = None,
    json_out: JsonOption = False,
) -> None:
    """Run a localiser offline on a bag's odometry and scans; write the results folder
    (with APE when the bag has ground truth)."""
    from testbed.experiments.spec import ExperimentConfig
    from testbed.io.bags import BagTopics, replay_bag
    from worlds.config import from_mapping
    from worlds.errors import InputError

    overrides = {"seed": seed, "localiser.name": localiser}
    config = build_spec(ExperimentConfig, config_file, overrides)
    topics = from_mapping(
        BagTopics, {"scan": scan_topic, "odom": odom_topic, "ground_truth": truth_topic}
    )
    start = None
    if initial_pose is not None:
        try:
            start = [float(v) for v in initial_pose.split(",")]
        except ValueError:
            start = []
        if len(start) != 3:
            raise InputError(
                f"{initial_pose!r} is not x,y,yaw", field="--initial-pose", hint="e.g. 1.0,2.0,0"
            )
    with attributed_to(config_file, overrides), err_console.status(f"replaying {bag}"):
        result = replay_bag(bag, config, out, map_yaml, topics, start)
    summary = None if result.result is None else result.result.summary()
    if json_out:
        print_json({"summary": summary, "scans": len(result.t_s), "results": result.folder})
        return
    table = Table(title=f"replay {bag}", show_header=False)
    table.add_row("scans", str(len(result.t_s)))
    if summary is None:
        table.add_row("APE", "no ground truth in the bag")
    else:
        table.add_row("APE rmse / max", f"{summary.ape_rmse_m:.3f} m / {summary.ape_max_m:.3f} m")
    table.add_row("results", str(result.folder))
    console.print(table)
