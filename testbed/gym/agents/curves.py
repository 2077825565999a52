"""Learning curves of training runs, one run or several seeds pooled.

:func:`learning_curve` reads a run's monitor logs (one per training env) into its
episodes in the order they ended. :func:`seed_curves` pools several runs of one agent
(training seeds) in the anchors' style (the Safety-Gymnasium benchmark, OmniSafe): each
run's running mean over :data:`CURVE_WINDOW` episodes of episode return, success and
episode cost, read at common training steps (the last episode ended by then), then the
mean and standard deviation over the runs at each step.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from testbed.gym.agents.config import CHECKPOINT_DIR, MONITOR_GLOB
from worlds.errors import InputError

# Learning curves are running means over this many episodes.
CURVE_WINDOW = 50
# Training steps at which pooled curves are read.
CURVE_POINTS = 60
CURVE_KEYS = ("return", "success", "cost")


def learning_curve(run_dir: str | Path) -> dict[str, NDArray[np.float64]]:
    """A training run's episodes in the order they ended, from its monitor logs.

    Returns:
        ``steps`` (training steps when each episode ended, all envs together),
        ``return`` (the env's reward summed, without the Lagrangian penalty), ``cost``
        (episode cost) and ``success`` (0 or 1), each ``(E,)``.

    Raises:
        InputError: The folder has no monitor logs.
    """
    logs = sorted(Path(run_dir).glob(MONITOR_GLOB))
    if not logs:
        raise InputError(
            f"no monitor logs in {run_dir}",
            field="run",
            hint="give a folder written by 'testbed agents train'",
        )
    rows = []
    for log in logs:
        with log.open() as f:
            next(f)  # the monitor's JSON header line
            rows += [
                (float(r["t"]), r["l"], r["r"], r["episode_cost"], r["is_success"] == "True")
                for r in csv.DictReader(f)
            ]
    # Episodes of parallel envs interleave in time.
    table = np.array(sorted(rows), dtype=float).reshape(-1, 5)
    return {
        "steps": np.cumsum(table[:, 1]),
        "return": table[:, 2],
        "cost": table[:, 3],
        "success": table[:, 4],
    }


def running_mean(values: NDArray[np.float64], window: int) -> NDArray[np.float64]:
    """Mean of the last ``window`` values at each index (fewer at the start)."""
    c = np.cumsum(np.insert(np.asarray(values, float), 0, 0.0))
    n = np.minimum(np.arange(1, len(values) + 1), window)
    idx = np.arange(1, len(values) + 1)
    return (c[idx] - c[idx - n]) / n if len(values) else np.zeros(0)


@dataclass(frozen=True)
class SeedCurves:
    """One agent's curves over its runs: ``mean[key]`` and ``std[key]`` at ``steps``
    for ``key`` in :data:`CURVE_KEYS`, over ``runs`` runs."""

    steps: NDArray[np.float64]
    mean: dict[str, NDArray[np.float64]]
    std: dict[str, NDArray[np.float64]]
    runs: int


def seed_curves(
    runs: Sequence[str | Path],
    max_steps: float | None = None,
    window: int = CURVE_WINDOW,
    points: int = CURVE_POINTS,
) -> SeedCurves:
    """Pool the learning curves of ``runs`` (module docstring).

    Args:
        runs: Run folders of one agent (e.g. its training seeds).
        max_steps: Last training step to read (e.g. the evaluated checkpoint's); the
            shortest run's end by default.
        window: Episodes per running mean.
        points: Steps to read at, evenly spaced from the first step at which every run
            has ended an episode.

    Returns:
        The curves of the runs that ended an episode (``runs`` counts them).

    Raises:
        InputError: No run ended an episode, or a run has no monitor logs.
    """
    curves = [c for c in (learning_curve(r) for r in runs) if len(c["steps"])]
    if not curves:
        raise InputError(
            "no finished training episode in these runs",
            field="run",
            hint="give run folders of 'testbed agents train' that ended episodes",
        )
    first = max(c["steps"][0] for c in curves)
    last = min(c["steps"][-1] for c in curves)
    last = last if max_steps is None else min(last, max_steps)
    steps = np.linspace(first, max(first, last), points)
    at = {key: [] for key in CURVE_KEYS}
    for c in curves:
        # The running mean of the episodes ended by each step.
        index = np.searchsorted(c["steps"], steps, side="right") - 1
        for key in CURVE_KEYS:
            at[key].append(running_mean(c[key], window)[index])
    mean = {k: np.mean(v, axis=0) for k, v in at.items()}
    std = {k: np.std(v, axis=0) for k, v in at.items()}
    return SeedCurves(steps, mean, std, len(curves))


def trained_run_dir(model: str | Path) -> Path:
    """The run folder of a trained model's path: itself (a folder), or the folder that
    holds ``model.zip`` or the ``checkpoints/`` folder a checkpoint is in."""
    path = Path(model)
    if path.is_dir():
        return path
    return path.parent.parent if path.parent.name == CHECKPOINT_DIR else path.parent


def labelled_runs(spec: str, field: str = "run") -> tuple[str, list[str]]:
    """``label=run,run,...`` as ``(label, [run, ...])``.

    Raises:
        InputError: No label or no runs (``field`` names the option in the message).
    """
    label, _, runs = spec.partition("=")
    names = [r for r in runs.split(",") if r]
    if not label or not names:
        raise InputError(
            f"need label=run[,run...], got {spec!r}",
            field=field,
            hint="e.g. ppo=results/agents/ppo-s0,results/agents/ppo-s1",
        )
    return label, names


def pooled_runs(specs: Sequence[str]) -> dict[str, list[Path]]:
    """``label=run,run,...`` values as ``{label: run folders}`` (a run may be a folder,
    its ``model.zip`` or a checkpoint).

    Raises:
        InputError: A value without a label or runs.
    """
    groups: dict[str, list[Path]] = {}
    for spec in specs:
        label, names = labelled_runs(spec)
        groups.setdefault(label, []).extend(trained_run_dir(n) for n in names)
    return groups
