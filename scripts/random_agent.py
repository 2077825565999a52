"""A uniformly random agent in a testbed environment: episode return, cost and success.

The baseline every learned or scripted agent should beat. Each episode is reset with
``seed + episode``, so a run is reproducible; ``--frame`` saves the last episode's final
frame. Examples::

    .venv/bin/python scripts/random_agent.py --episodes 5
    .venv/bin/python scripts/random_agent.py --env testbed/World-v0 --world corridor \\
        --localisation mcl --frame results/random_agent.png
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import gymnasium as gym
import numpy as np
import typer
from rich.table import Table

import testbed  # noqa: F401  (registers the environment ids)
from testbed.gym.rollout import run_episode
from testbed.terminal import console, friendly_errors


@friendly_errors
def main(
    env_id: Annotated[str, typer.Option("--env", help="A registered id.")] = "testbed/Warehouse-v0",
    world: Annotated[str | None, typer.Option(help="World for testbed/World-v0.")] = None,
    episodes: Annotated[int, typer.Option(min=1, help="Episodes to run.")] = 5,
    seed: Annotated[int, typer.Option(help="Seed of the first episode.")] = 0,
    localisation: Annotated[str, typer.Option(help="ground_truth or mcl.")] = "ground_truth",
    max_steps: Annotated[int | None, typer.Option(min=1, help="Time limit (steps).")] = None,
    frame: Annotated[Path | None, typer.Option(help="PNG of the last final frame.")] = None,
) -> None:
    """Run random episodes and print return, cost and success per episode."""
    from PIL import Image

    kwargs = {"localisation": localisation}
    if world is not None:
        kwargs["world"] = world
    env = gym.make(
        env_id,
        max_episode_steps=max_steps,
        render_mode="rgb_array" if frame else None,
        **kwargs,
    )
    env.action_space.seed(seed)
    table = Table(title=f"random agent, {env_id} ({localisation})")
    for col in ("episode", "steps", "return", "cost", "success", "collided", "max error (m)"):
        table.add_column(col, justify="right")
    results = []
    with console.status("running episodes"):
        for k in range(episodes):
            r = run_episode(env, lambda _obs: env.action_space.sample(), seed=seed + k)
            results.append(r)
            table.add_row(
                str(k),
                str(r.steps),
                f"{r.episode_return:.2f}",
                f"{r.episode_cost:.0f}",
                "yes" if r.success else "no",
                "yes" if r.collided else "no",
                f"{r.max_error_m:.3f}",
            )
    if frame is not None:
        frame.parent.mkdir(parents=True, exist_ok=True)
        Image.fromarray(env.render()).save(frame)
    env.close()
    console.print(table)
    mean_return = np.mean([r.episode_return for r in results])
    mean_cost = np.mean([r.episode_cost for r in results])
    success = np.mean([r.success for r in results])
    console.print(
        f"mean return {mean_return:.2f}, mean cost {mean_cost:.2f}, success rate {success:.0%}"
    )
    if frame is not None:
        console.print(f"wrote {frame}")


if __name__ == "__main__":
    typer.run(main)
