"""Cost ramps: monotone maps from an alignability layer's values to a planner cost in [0, 1].

One :class:`CostRamp` per layer of :data:`quality.alignability.layers.LAYERS`, with defaults
(:data:`DEFAULT_RAMPS`) for the default lidar; low alignability always means high cost.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import field
from types import MappingProxyType

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import ValidationInfo, field_serializer, field_validator

from worlds.config import Flag, Real, stage
from worlds.errors import InputError


@stage("costmap.ramps")
class CostRamp:
    """A monotone map from a layer's values to a cost in [0, 1].

    ``cost = clip((f(v) - f(good)) / (f(bad) - f(good)), 0, 1)`` with ``f = log10`` when
    ``log`` (for stds, which span decades) and the identity otherwise: 0 at and beyond
    ``good``, 1 at and beyond ``bad``, linear in between. ``good > bad`` for layers
    where higher is better (alpha), so low alignability always means high cost.
    """

    good: Real
    bad: Real
    log: Flag = False

    @field_validator("bad")
    @classmethod
    def _a_ramp(cls, value: float, info: ValidationInfo) -> float:
        if "good" in info.data and value == info.data["good"]:
            raise ValueError("must differ from good")
        return value

    @field_validator("log")
    @classmethod
    def _positive_for_log(cls, value: bool, info: ValidationInfo) -> bool:
        ends = [info.data[k] for k in ("good", "bad") if k in info.data]
        if value and min(ends, default=1.0) <= 0.0:
            raise ValueError("a log ramp needs positive good and bad")
        return value

    def __call__(self, values: ArrayLike) -> NDArray[np.float64]:
        v = np.asarray(values, dtype=float)
        if self.log:
            v = np.log10(np.maximum(v, np.finfo(float).tiny))
            lo, hi = math.log10(self.good), math.log10(self.bad)
        else:
            lo, hi = self.good, self.bad
        return np.clip((v - lo) / (hi - lo), 0.0, 1.0)


# Ramps for the default 360-beam lidar with 1-2 cm range noise: "good" is what open areas
# with structure all around give, "bad" what the middle of a long aisle gives.
DEFAULT_RAMPS: Mapping[str, CostRamp] = MappingProxyType(
    {
        "overlap": CostRamp(good=0.6, bad=0.1),
        "alpha_nobili": CostRamp(good=0.3, bad=0.02),
        "crb_pos_std_m": CostRamp(good=0.005, bad=0.1, log=True),
        "crb_yaw_std_rad": CostRamp(good=5e-4, bad=5e-3, log=True),
        "ndt_trace_m2": CostRamp(good=2e-4, bad=5e-3, log=True),
        "ndt_pos_std_m": CostRamp(good=0.01, bad=0.06, log=True),
        "ndt_yaw_std_rad": CostRamp(good=0.002, bad=0.01, log=True),
        "ndt_logdet": CostRamp(good=-31.0, bad=-25.0),
    }
)


@stage("costmap")
class CostmapConfig:
    """Cost ramps by layer name (defaults: :data:`DEFAULT_RAMPS`)."""

    ramps: Mapping[str, CostRamp] = field(default_factory=lambda: DEFAULT_RAMPS)

    @field_validator("ramps")
    @classmethod
    def _read_only(cls, value: Mapping[str, CostRamp]) -> Mapping[str, CostRamp]:
        return MappingProxyType(dict(value))

    @field_serializer("ramps")
    def _as_dict(self, value: Mapping[str, CostRamp]) -> dict[str, CostRamp]:
        return dict(value)

    def ramp(self, layer: str) -> CostRamp:
        if layer not in self.ramps:
            raise InputError(
                f"no cost ramp for layer {layer!r}",
                field="costmap.ramps",
                hint=f"ramps exist for {', '.join(self.ramps)}",
            )
        return self.ramps[layer]
