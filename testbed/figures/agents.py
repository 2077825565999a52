"""Learning curves of trained agents: episode return and episode cost against steps."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

from testbed.figures.common import save_figure


def plot_learning_curves(
    curves: Mapping[str, Mapping[str, NDArray[np.float64]]], window: int, out: str | Path
) -> Path:
    """Running means of episode return and episode cost against training steps, per run.

    Args:
        curves: Per run label, ``steps``, ``return`` and ``cost`` arrays of its episodes
            (:func:`testbed.gym.agents.evaluation.learning_curve`).
        window: Episodes per running mean.
        out: PNG to write.
    """
    fig = Figure(figsize=(10, 4), layout="constrained")
    ax_return, ax_cost = fig.subplots(1, 2, sharex=True)
    for label, c in curves.items():
        ax_return.plot(c["steps"], running_mean(c["return"], window), label=label)
        ax_cost.plot(c["steps"], running_mean(c["cost"], window), label=label)
    ax_return.set_title(f"episode return (mean of {window} episodes)")
    ax_cost.set_title(f"episode cost (mean of {window} episodes)")
    for ax in (ax_return, ax_cost):
        ax.set_xlabel("training steps")
        ax.grid(alpha=0.3)
    ax_return.legend()
    return save_figure(fig, out)


def running_mean(values: NDArray[np.float64], window: int) -> NDArray[np.float64]:
    """Mean of the last ``window`` values at each index (fewer at the start)."""
    c = np.cumsum(np.insert(np.asarray(values, float), 0, 0.0))
    n = np.minimum(np.arange(1, len(values) + 1), window)
    idx = np.arange(1, len(values) + 1)
    return (c[idx] - c[idx - n]) / n if len(values) else np.zeros(0)
