"""The figures of maps of dynamics: intensity shading and flow arrows scaled by weight, and
the Pareto of intrusions against length over the weight of the map's cost."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from quality.dynamics.mod import MapOfDynamics
from testbed.figures.common import PLANNER_COLOURS, save_figure

# The longest arrow (a component of weight 1) spans this share of a cell.
ARROW_PER_CELL = 0.9
# Arrows start this share of a cell to the right of their cell centre (seen along the
# arrow), so two opposite flows in one cell show as two lanes, not one double-headed line.
ARROW_OFFSET_PER_CELL = 0.15


def plot_dynamics(
    mod: MapOfDynamics, out: str | Path, title: str = "", tracks_xy: np.ndarray | None = None
) -> Path:
    """Intensity (people per m² per s; grey where unknown) and one arrow per flow component.

    An arrow starts near its cell centre (offset to its right), points along the component's
    mean heading, is as long as ``ARROW_PER_CELL`` of a cell times the component's weight and
    is coloured by its mean speed. ``tracks_xy`` (``(N, 2)``), when given, is drawn as faint
    dots beneath.

    Returns:
        The PNG path.
    """
    x0, y0, x1, y1 = mod.extent_xy
    aspect = (y1 - y0) / max(x1 - x0, 1e-9)
    fig = Figure(figsize=(9.0, max(3.5, 7.5 * aspect)))
    ax = fig.add_subplot(1, 1, 1)
    ax.set_facecolor("0.8")  # unknown cells show the background
    intensity = np.ma.masked_invalid(mod.intensity)
    shade = ax.imshow(
        intensity,
        origin="lower",
        extent=(x0, x1, y0, y1),
        cmap="Greys",
        vmin=0.0,
        interpolation="nearest",
        alpha=0.85,
    )
    fig.colorbar(shade, ax=ax, fraction=0.04, pad=0.02, label="intensity (people / m² / s)")
    if tracks_xy is not None and len(tracks_xy):
        ax.plot(tracks_xy[:, 0], tracks_xy[:, 1], ",", color="tab:orange", alpha=0.3)
    iy, ix, k = np.nonzero(mod.weights > 0.0)
    heading = mod.means[iy, ix, k, 0]
    right = np.stack([np.sin(heading), -np.cos(heading)], -1)
    centres = mod.centres()[iy, ix] + ARROW_OFFSET_PER_CELL * mod.resolution_m * right
    length = ARROW_PER_CELL * mod.resolution_m * mod.weights[iy, ix, k]
    arrows = ax.quiver(
        centres[:, 0],
        centres[:, 1],
        length * np.cos(heading),
        length * np.sin(heading),
        mod.means[iy, ix, k, 1],
        angles="xy",
        scale_units="xy",
        scale=1.0,
        cmap="viridis",
        width=0.004,
    )
    fig.colorbar(arrows, ax=ax, location="bottom", fraction=0.05, pad=0.1, label="mean speed (m/s)")
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or "map of dynamics", fontsize=10)
    fig.tight_layout()
    return save_figure(fig, out)


def plot_pareto(
    planners: Sequence[str],
    weights: Sequence[float],
    length_overhead: Sequence[float],
    intrusion_time_s: Sequence[float],
    out: str | Path,
) -> Path:
    """Mean personal-space intrusion time against mean length overhead, one point per
    planner and weight of the map of dynamics' cost, the ``risk_dynamics`` points joined in
    weight order. Writes a PNG."""
    fig = Figure(figsize=(6.0, 4.5), layout="constrained")
    ax = fig.add_subplot()
    x = 100.0 * np.asarray(length_overhead, dtype=float)
    y = np.asarray(intrusion_time_s, dtype=float)
    kinds = np.asarray(planners)
    w = np.asarray(weights, dtype=float)
    dyn = np.flatnonzero(kinds == "risk_dynamics")
    dyn = dyn[np.argsort(w[dyn])]
    ax.plot(x[dyn], y[dyn], "-", color=PLANNER_COLOURS["risk_dynamics"], lw=1.0)
    for kind in dict.fromkeys(kinds.tolist()):
        pick = kinds == kind
        ax.plot(x[pick], y[pick], "o", color=PLANNER_COLOURS[kind], label=kind.replace("_", "-"))
    for i in dyn:
        ax.annotate(
            f"w={w[i]:g}", (x[i], y[i]), xytext=(4, 4), textcoords="offset points", fontsize=8
        )
    ax.set_xlabel("length overhead over the shortest paths (%)")
    ax.set_ylabel("personal-space intrusion per drive (s)")
    ax.set_title("intrusions against length, by weight of the map of dynamics")
    ax.legend()
    return save_figure(fig, out)
