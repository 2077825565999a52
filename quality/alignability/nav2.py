"""Alignability layers in nav2: the parameters that serve exported layers into a costmap, and
the costs read back from their values (the files :meth:`AlignabilityMap.save_layer
<quality.alignability.layers.AlignabilityMap.save_layer>` writes)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from quality.alignability.layers import NAV2_COST_SCALE
from worlds.grid import UNKNOWN


def costs_from_values(values: ArrayLike) -> NDArray[np.float64]:
    """Costs in [0, 1] of nav2 values written by :meth:`AlignabilityMap.save_layer`; NaN
    where the value is unknown (the layer was not evaluated there)."""
    v = np.asarray(values)
    return np.where(v == UNKNOWN, np.nan, v / NAV2_COST_SCALE)


def nav2_parameters(layers: Mapping[str, Path]) -> dict:
    """nav2 parameters that serve exported layers and read them into a costmap.

    One ``map_server`` per layer (``alignability_map_server_<layer>``) publishing it on
    ``/alignability/<layer>``, and for each a costmap ``StaticLayer`` plugin
    (``alignability_<layer>``) subscribed to that topic: ``trinary_costmap: false`` keeps
    the scaled cost, ``lethal_cost_threshold: 100`` keeps every layer value below lethal,
    ``track_unknown_space: true`` keeps never-evaluated cells NO_INFORMATION and
    ``use_maximum: true`` adds the layer over the robot's map without clearing walls.

    Args:
        layers: Layer name -> its YAML (:meth:`AlignabilityMap.save_layer`).

    Returns:
        The parameter document (plain YAML types), nav2's ``ros__parameters`` layout.
    """
    doc: dict = {}
    plugins = {}
    for name, path in layers.items():
        doc[f"alignability_map_server_{name}"] = {
            "ros__parameters": {
                "yaml_filename": Path(path).name,
                "topic_name": f"/alignability/{name}",
                "frame_id": "map",
            }
        }
        plugins[f"alignability_{name}"] = {
            "plugin": "nav2_costmap_2d::StaticLayer",
            "map_topic": f"/alignability/{name}",
            "map_subscribe_transient_local": True,
            "trinary_costmap": False,
            "lethal_cost_threshold": 100,
            "track_unknown_space": True,
            "use_maximum": True,
            "enabled": True,
        }
    doc["global_costmap"] = {"global_costmap": {"ros__parameters": plugins}}
    return doc
