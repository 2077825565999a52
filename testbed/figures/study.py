"""Study figures: localisation error and an alignability metric along a run."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import ArrayLike

from testbed.figures.common import save_figure


def plot_series(
    distance_m: ArrayLike,
    error_m: ArrayLike,
    metric: ArrayLike,
    metric_name: str,
    out: str | Path,
    error_event_m: float = 0.6,
    metric_event: float | None = None,
    higher_is_better: bool = True,
    p_values: Mapping[str, tuple[float, float]] | None = None,
) -> Path:
    """The error and a metric along a run, with their events marked; writes a PNG.

    Error events (error above ``error_event_m``) are shaded red; metric events (below
    ``metric_event`` where higher is better, above it otherwise) are shaded blue.
    ``p_values`` (``{metric: (p metric -> error, p error -> metric)}``) adds a table of
    Granger p-values beside the series.
    """
    s = np.asarray(distance_m, dtype=float)
    e = np.asarray(error_m, dtype=float)
    m = np.asarray(metric, dtype=float)
    fig = Figure(figsize=(13 if p_values is None else 17, 5), layout="constrained")
    if p_values is None:
        ax_e, ax_m = fig.subplots(2, 1, sharex=True)
    else:
        series, side = fig.subfigures(1, 2, width_ratios=(3.2, 1))
        ax_e, ax_m = series.subplots(2, 1, sharex=True)
        ax_t = side.subplots()
        ax_t.axis("off")
        rows = [[name, f"{f:.1e}", f"{r:.1e}"] for name, (f, r) in p_values.items()]
        table = ax_t.table(
            rows, colLabels=["metric", "p metric->error", "p error->metric"], loc="upper center"
        )
        table.auto_set_font_size(False)
        table.set_fontsize(8)
        table.scale(1.0, 1.4)
        ax_t.set_title("Granger tests (chi-square SSR)", fontsize=9)
    ax_e.plot(s, e, color="tab:red", lw=0.8)
    band = {"alpha": 0.15, "transform": ax_e.get_xaxis_transform()}
    ax_e.fill_between(
        s,
        0,
        1,
        where=e > error_event_m,
        color="tab:red",
        label=f"error > {error_event_m:g} m",
        **band,
    )
    ax_e.set_ylabel("position error (m)")
    ax_e.legend(loc="upper right", fontsize=8)
    ax_m.plot(s, m, color="tab:blue", lw=0.8)
    if metric_event is not None:
        low = m < metric_event if higher_is_better else m > metric_event
        word = "<" if higher_is_better else ">"
        band = {"alpha": 0.15, "transform": ax_m.get_xaxis_transform()}
        label = f"{metric_name} {word} {metric_event:g}"
        ax_m.fill_between(s, 0, 1, where=low, color="tab:blue", label=label, **band)
        ax_m.legend(loc="upper right", fontsize=8)
    ax_m.set_ylabel(metric_name)
    ax_m.set_xlabel("distance travelled (m)")
    return save_figure(fig, out)
