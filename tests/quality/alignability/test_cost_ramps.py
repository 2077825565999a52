"""Cost ramps: known values of linear and log ramps, and the errors of a bad config."""

import numpy as np
import pytest

from quality.alignability.cost_ramps import CostmapConfig, CostRamp
from worlds import InputError
from worlds.config import from_mapping, to_plain


def test_cost_ramp_known_values_and_config():
    ramp = CostRamp(good=0.3, bad=0.1)
    np.testing.assert_allclose(ramp([0.5, 0.3, 0.2, 0.1, 0.0]), [0, 0, 0.5, 1, 1])
    log_ramp = CostRamp(good=0.01, bad=1.0, log=True)
    np.testing.assert_allclose(log_ramp([0.001, 0.1, 10.0]), [0.0, 0.5, 1.0])
    with pytest.raises(InputError, match="costmap"):
        CostRamp(good=1.0, bad=1.0)
    with pytest.raises(InputError, match="no cost ramp"):
        CostmapConfig(ramps={}).ramp("alpha_nobili")


def test_costmap_config_from_a_mapping_keeps_the_other_ramps():
    config = from_mapping(CostmapConfig, {"ramps": {"overlap": {"good": 0.5}}})
    assert config.ramps["overlap"] == CostRamp(good=0.5, bad=0.1)
    assert config.ramps["alpha_nobili"] == CostmapConfig().ramps["alpha_nobili"]
    assert to_plain(config)["ramps"]["overlap"] == {"good": 0.5, "bad": 0.1, "log": False}
    with pytest.raises(InputError, match=r"costmap\.ramps\.overlap\.bad"):
        from_mapping(CostmapConfig, {"ramps": {"overlap": {"bad": 0.6}}})
    with pytest.raises(InputError, match=r"costmap\.ramps\.log"):
        CostRamp(good=0.0, bad=1.0, log=True)
