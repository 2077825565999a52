"""CorAl figures: accuracy against translation error, and where a pair of scans disagrees."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

from quality.coral.entropy import CoralResult
from quality.coral.scan_pairs import PAIR_KINDS
from testbed.figures.common import save_figure

if TYPE_CHECKING:
    from testbed.studies.records import AccuracyRow


def plot_accuracy(rows: Sequence[AccuracyRow], path: str | Path) -> Path:
    """Accuracy vs translation error, one panel per pair kind, one line per method."""
    kinds = [k for k in PAIR_KINDS if any(r.pair_kind == k for r in rows)]
    methods = list(dict.fromkeys(r.method for r in rows))
    fig = Figure(figsize=(5.5 * len(kinds), 4.2))
    axes = fig.subplots(1, len(kinds), squeeze=False)
    for ax, kind in zip(axes[0], kinds, strict=True):
        for method in methods:
            pts = sorted(
                (r.error_m, r.accuracy) for r in rows if (r.method, r.pair_kind) == (method, kind)
            )
            if pts:
                e, acc = zip(*pts, strict=True)
                ax.plot(e, acc, marker="o", lw=2.2 if method == "coral" else 1.4, label=method)
        n = next(r.n for r in rows if r.pair_kind == kind)
        ax.axhline(0.9, color="0.6", ls=":", lw=1)
        ax.set(
            title=f"{kind} pairs (n = {n})",
            xlabel="translation error (m)",
            ylabel="balanced accuracy",
            ylim=(0.45, 1.01),
        )
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right")
    first = rows[0]
    fig.suptitle(f"train {first.train}  ->  test {first.test}", fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_disagreement(
    points_a: NDArray[np.float64],
    points_b: NDArray[np.float64],
    result: CoralResult,
    path: str | Path,
    title: str = "",
) -> Path:
    """Both clouds with each scored point coloured by its joint - separate entropy.

    Args:
        points_a: ``(Na, 2)`` reference cloud (m, common frame), as passed to ``coral``.
        points_b: ``(Nb, 2)`` source cloud.
        result: ``coral(points_a, points_b, ...)``.
        path: PNG to write.
        title: Figure title.
    """
    pts = np.concatenate([points_a, points_b])
    scored = result.point_scored
    fig = Figure(figsize=(6.5, 6))
    ax = fig.add_subplot()
    ax.scatter(*points_a.T, s=3, c="0.75", label="reference")
    ax.scatter(*points_b.T, s=3, c="0.45", label="source")
    sc = ax.scatter(*pts[scored].T, s=6, c=result.point_diff[scored], cmap="magma_r", vmin=0.0)
    fig.colorbar(sc, ax=ax, shrink=0.8, label="joint - separate entropy (nats)")
    ax.set(aspect="equal", xlabel="x (m)", ylabel="y (m)", title=title)
    ax.legend(loc="upper right", markerscale=3)
    fig.tight_layout()
    return save_figure(fig, path)
