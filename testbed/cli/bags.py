"""``testbed record`` and ``testbed replay``: a closed-loop run as a ROS 2 bag, and any
localiser run offline on a bag or a CARMEN log."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.table import Table

from testbed.cli.common import (
    ConfigOption,
    JsonOption,
    LocaliserOption,
    WorldOption,
    attributed_to,
    build_spec,
    pose_option,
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
    data: Annotated[
        Path,
        typer.Argument(
            help="rosbag2 folder (sqlite3 or MCAP), ROS 1 .bag, or CARMEN log "
            "(.log/.clf, plain, .gz or .bz2)."
        ),
    ],
    out: Annotated[Path, typer.Option(help="Results folder.")],
    map_yaml: Annotated[
        Path | None,
        typer.Option("--map", help="Map YAML (default for a bag: map.yaml beside its folder)."),
    ] = None,
    config_file: ConfigOption = None,
    localiser: LocaliserOption = None,
    seed: Annotated[int | None, typer.Option(help="Seed of the localiser's stream.")] = None,
    scan_topic: ScanTopic = "/scan",
    odom_topic: OdomTopic = "/odom",
    truth_topic: TruthTopic = "/ground_truth",
    base_frame: Annotated[
        str, typer.Option(help="The robot's base frame in the bag's tf.")
    ] = "base_link",
    odom_frame: Annotated[
        str,
        typer.Option(help="The odometry frame in the bag's tf (odometry without --odom-topic)."),
    ] = "odom",
    initial_pose: Annotated[
        str | None,
        typer.Option(help="Start pose x,y,yaw (default: the bag's /initialpose or truth)."),
    ] = None,
    mount: Annotated[
        str | None,
        typer.Option(help="The lidar's pose on the robot x,y,yaw (default: tf, then lidar.mount)."),
    ] = None,
    global_start: Annotated[
        bool,
        typer.Option(
            "--global/--no-global",
            help="Without a start pose in the data, find one by global localisation.",
        ),
    ] = True,
    relations: Annotated[
        Path | None, typer.Option(help="The data's .relations file (SLAM benchmark metric).")
    ] = None,
    json_out: JsonOption = False,
) -> None:
    """Run a localiser offline on a bag's or a CARMEN log's odometry and scans; write the
    results folder (APE with ground truth, the relations metric with --relations). A bag
    that `testbed record` wrote replays with the config.yaml beside it by default."""
    from testbed.experiments.spec import ExperimentConfig
    from testbed.io.any_data import replay_data
    from testbed.io.bags import BagTopics, recording_config
    from testbed.io.carmen import is_log
    from worlds.config import from_mapping

    if config_file is None and not is_log(data):
        config_file = recording_config(data)
    overrides = {"seed": seed, "localiser.name": localiser}
    config = build_spec(ExperimentConfig, config_file, overrides)
    start = pose_option(initial_pose, "--initial-pose")
    lidar_mount = pose_option(mount, "--mount")
    with attributed_to(config_file, overrides), err_console.status(f"replaying {data}"):
        topics = from_mapping(
            BagTopics,
            {
                "scan": scan_topic,
                "odom": odom_topic,
                "ground_truth": truth_topic,
                "base_frame": base_frame,
                "odom_frame": odom_frame,
            },
        )
        result = replay_data(
            data, config, out, map_yaml, start, global_start, relations, lidar_mount, topics
        )
    summary = None if result.result is None else result.result.summary()
    if json_out:
        print_json(
            {
                "summary": summary,
                "scans": len(result.t_s),
                "results": result.folder,
                "start": result.start,
                "start_from": result.start_from,
                "scans_per_s": result.scans_per_s,
                "real_time_factor": result.real_time_factor,
                "relations": result.relations,
                "outcome": None if result.agreement is None else result.agreement.outcome,
            }
        )
        return
    table = Table(title=f"replay {data}", show_header=False)
    table.add_row("scans", str(len(result.t_s)))
    x, y, yaw = result.start
    table.add_row("start", f"{x:.3f}, {y:.3f}, {yaw:.3f} ({result.start_from})")
    if summary is None:
        table.add_row("APE", "no ground truth in the data")
    else:
        table.add_row("APE rmse / max", f"{summary.ape_rmse_m:.3f} m / {summary.ape_max_m:.3f} m")
    if result.relations is not None:
        r = result.relations
        table.add_row(
            "relations",
            f"{r['trans_m'][0]:.4f} ± {r['trans_m'][1]:.4f} m, "
            f"{r['rot_deg'][0]:.3f} ± {r['rot_deg'][1]:.3f} deg ({r['count']})",
        )
    a = result.agreement
    if a is not None:
        table.add_row(
            "scan-to-map agreement",
            f"mean {np.nanmean(a.share):.2f}, min {np.nanmin(a.share):.2f} ({a.outcome})",
        )
    table.add_row(
        "throughput",
        f"{result.scans_per_s:.0f} scans/s, {result.real_time_factor:.1f}x real time",
    )
    table.add_row("results", str(result.folder))
    console.print(table)
    if a is not None and a.lost_at_s is not None:
        err_console.print(
            f"[bold red]lost the map[/] at t = {a.lost_at_s:.1f} s: the scans stopped fitting "
            "the map (see run.png); check the start pose, the lidar mount and the map"
        )
