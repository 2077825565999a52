"""``testbed agents``: train PPO / PPO-Lagrangian on a task, evaluate agents on its held-out
episodes, list the tasks. The library is :mod:`testbed.gym.agents`."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from testbed.cli.common import ConfigOption, attributed_to, build_spec
from testbed.terminal import console, friendly_errors, progress_bar

agents_app = typer.Typer(
    help="Agents on the Gymnasium env: train, evaluate, list tasks.", no_args_is_help=True
)

TASK_HELP = "Task (testbed agents tasks): corridor or warehouse."


def register(app: typer.Typer) -> None:
    """Add the ``agents`` command group to ``app``."""
    app.add_typer(agents_app, name="agents")


@agents_app.command("tasks")
@friendly_errors
def tasks_command() -> None:
    """List the tasks."""
    from testbed.gym.tasks import TASKS

    table = Table(title="tasks")
    for col in ("task", "world", "steps", "evaluation", "description"):
        table.add_column(col, overflow="fold")
    for t in TASKS.values():
        evaluation = f"{'pairs x ' if t.pairs else ''}{t.eval_episodes} episodes"
        table.add_row(t.name, t.world, str(t.max_episode_steps), evaluation, t.description)
    console.print(table)


@agents_app.command("train")
@friendly_errors
def train_command(
    config_file: ConfigOption = None,
    task: Annotated[str | None, typer.Option(help=TASK_HELP)] = None,
    agent: Annotated[
        str | None,
        typer.Option(help="ppo, ppo_lagrangian or ppo_pid_lagrangian (cost-constrained)."),
    ] = None,
    steps: Annotated[int | None, typer.Option(help="Env steps to train for.")] = None,
    seed: Annotated[int | None, typer.Option(help="Seed of PPO and the envs.")] = None,
    n_envs: Annotated[int | None, typer.Option(help="Parallel training envs.")] = None,
    vectorisation: Annotated[
        str | None,
        typer.Option(
            help="sync (one process), async (a process per env) or blocks (--workers "
            "processes, each stepping a block of envs over shared memory)."
        ),
    ] = None,
    workers: Annotated[
        int | None, typer.Option(help="Processes of --vectorisation blocks (2).")
    ] = None,
    cost_budget: Annotated[
        float | None, typer.Option(help="Episode-cost budget of ppo_lagrangian (task's).")
    ] = None,
    lagrange_lr: Annotated[
        float | None, typer.Option(help="Dual step size of ppo_lagrangian's multiplier; 0.005.")
    ] = None,
    step_cost_budget: Annotated[
        float | None,
        typer.Option(
            help="Budget of ppo_pid_lagrangian: episode cost per step of the time limit; 0.06."
        ),
    ] = None,
    out: Annotated[Path, typer.Option(help="Run folder.")] = Path("results/agents/ppo"),
) -> None:
    """Train PPO, PPO-Lagrangian or PPO-PID-Lagrangian (seeded; checkpoints, logs, config)."""
    from testbed.gym.agents.config import TrainConfig, require_sb3

    overrides = {
        "task": task,
        "agent": agent,
        "steps": steps,
        "seed": seed,
        "n_envs": n_envs,
        "vectorisation": vectorisation,
        "workers": workers,
        "cost_budget": cost_budget,
        "lagrange_lr": lagrange_lr,
        "step_cost_budget": step_cost_budget,
    }
    config = build_spec(TrainConfig, config_file, overrides)
    require_sb3()
    from testbed.gym.agents.ppo import train

    with (
        attributed_to(config_file, overrides),
        progress_bar(
            f"[bold]train {config.agent}[/] {config.task}",
            count=True,
            elapsed=True,
            remaining=True,
        ) as bar,
    ):
        bar_task = bar.add_task("", total=config.steps)
        result = train(
            config, out, progress=lambda done, total: bar.update(bar_task, completed=done)
        )
    console.print(
        f"trained {config.agent} on {config.task} for {result.steps} steps; model in "
        f"{result.model_path}"
    )


@agents_app.command("evaluate")
@friendly_errors
def evaluate_command(
    task: Annotated[str, typer.Option(help=TASK_HELP)] = "corridor",
    agent: Annotated[
        list[str] | None,
        typer.Option(
            help="An agent: random, shortest, risk_aware, a run folder (or model.zip, or "
            "checkpoint) of 'testbed agents train', or label=run,run,... (several runs, e.g. "
            "seeds, pooled under one label); repeat the option for several (default: the "
            "three built-in ones)."
        ),
    ] = None,
    split: Annotated[
        str, typer.Option(help="eval (MCL in the loop) or train (ground truth).")
    ] = "eval",
    episodes: Annotated[
        int | None, typer.Option(help="Only the first N evaluation episodes.")
    ] = None,
    out: Annotated[Path, typer.Option(help="Results folder.")] = Path("results/agents/eval"),
) -> None:
    """Evaluate agents on a task's held-out episodes: a table and curves.png."""
    from testbed.gym.agents.evaluation import (
        BUILTIN_AGENTS,
        evaluate,
        format_summary,
        make_agents,
        save_evaluation,
    )
    from testbed.gym.tasks import SPLITS, evaluation_episodes, get_task
    from worlds.errors import InputError

    if split not in SPLITS:
        raise InputError(f"unknown split {split!r}", field="split", hint="use eval or train")
    if episodes is not None and episodes < 1:
        raise InputError(f"must be at least 1, got {episodes}", field="episodes")
    t = get_task(task)
    agents = [a for spec in agent or BUILTIN_AGENTS for a in make_agents(spec, t)]
    chosen = evaluation_episodes(t)[:episodes]
    with progress_bar(f"[bold]evaluate[/] {t.name}", count=True, elapsed=True) as bar:
        bar_task = bar.add_task("", total=len(agents) * len(chosen))
        result = evaluate(
            t,
            agents,
            split,
            chosen,
            progress=lambda done, total: bar.update(bar_task, completed=done),
        )
    folder = save_evaluation(result, out)
    rows = [format_summary(s) for s in result.summaries()]
    table = Table(title=f"{t.name}: {len(chosen)} held-out episodes, {split} split")
    for col in rows[0]:
        table.add_column(col)
    for row in rows:
        table.add_row(*row.values())
    console.print(table)
    figure = ", curves.png" if (folder / "curves.png").is_file() else ""
    console.print(f"results in {folder} (episodes.csv, summary.csv, paths.png{figure})")


@agents_app.command("curves")
@friendly_errors
def curves_command(
    run: Annotated[
        list[str],
        typer.Option(
            help="label=run,run,... : training runs (e.g. seeds) of one agent, pooled; "
            "repeat the option for several agents."
        ),
    ],
    max_steps: Annotated[
        int | None, typer.Option(help="Last training step drawn (default: the shortest run's).")
    ] = None,
    out: Annotated[Path, typer.Option(help="PNG to write.")] = Path("results/agents/curves.png"),
) -> None:
    """Learning curves over training seeds: mean and std of return, success and cost."""
    from testbed.figures.agents import plot_seed_curves
    from testbed.gym.agents.curves import CURVE_WINDOW, pooled_runs, seed_curves

    groups = pooled_runs(run)
    curves = {label: seed_curves(runs, max_steps) for label, runs in groups.items()}
    path = plot_seed_curves(curves, CURVE_WINDOW, out)
    for label, c in curves.items():
        ends = ", ".join(f"{c.mean[k][-1]:.2f} ± {c.std[k][-1]:.2f} {k}" for k in c.mean)
        console.print(f"{label} ({c.runs} runs) at {c.steps[-1]:.0f} steps: {ends}")
    console.print(f"curves in {path}")
