"""The points of a sweep's Pareto front (:class:`FrontPoint`), which the report computes and
the figure draws; below both, so the figure never imports the report."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class FrontPoint:
    """One risk weight on one world with one lidar range.

    Args:
        world: The world spec.
        lidar_range_m: The lidar's range (m).
        weight: The risk weight lambda.
        ape_rmse_m: Mean APE rmse of its risk-aware runs (m).
        length_overhead: Mean over pairs of path length over the shortest's, minus one.
        on_front: No other weight has both less error and less overhead.
    """

    world: str
    lidar_range_m: float
    weight: float
    ape_rmse_m: float
    length_overhead: float
    on_front: bool
