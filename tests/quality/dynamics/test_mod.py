"""Maps of dynamics: intensity from known counts (with unknown cells), the mixture recovering
two opposite lanes in one corridor and a crossing, and the trusts in range."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import combine_lanes as combine
from helpers import walker_lane as lane

from quality.dynamics.flow import wrap
from quality.dynamics.mod import build_map
from quality.dynamics.samples import motion_samples
from worlds.errors import InputError


@pytest.fixture
def rng():
    return np.random.default_rng(7)


def test_intensity_and_density_from_known_counts():
    # Ten people cross a 10 x 1 m strip eastwards at 1 m/s, one every 10 s: the last
    # leaves at 100 s. Each 1 m cell sees 10 passages and 10 person-seconds in 100 s.
    t, ids, xy = lane((0.0, 0.5), 0.0, 1.0, 10, 10.0, 0, np.random.default_rng(0), 10.0, 0.0)
    watched = np.full((1, 10), 100.0)
    watched[0, 9] = 0.0
    m = build_map(t, ids, xy, extent_xy=(0.0, 0.0, 10.0, 1.0), observation_time_s=watched)
    np.testing.assert_allclose(m.passages[0, :9], 10.0)
    np.testing.assert_allclose(m.intensity[0, :9], 0.1, rtol=1e-12)
    np.testing.assert_allclose(m.density[0, :9], 0.1, rtol=1e-9)
    assert np.isnan(m.intensity[0, 9]) and not m.known[0, 9]
    # Someone moves through a cell 10 of the 100 s: the share of time with motion there.
    np.testing.assert_allclose(m.motion_ratio[0, :9], 0.1, atol=0.02)
    np.testing.assert_allclose(m.observation_ratio[0], [1.0] * 9 + [0.0])


def test_default_observation_time_is_the_span_and_empty_cells_are_zero_not_unknown():
    t, ids, xy = lane((0.0, 0.5), 0.0, 1.0, 10, 10.0, 0, np.random.default_rng(0), 10.0, 0.0)
    m = build_map(t, ids, xy, extent_xy=(0.0, 0.0, 10.0, 2.0))
    np.testing.assert_allclose(m.observation_time_s, 100.0)
    np.testing.assert_array_equal(m.intensity[1], 0.0)
    assert (m.weights[1] == 0.0).all()


def test_two_opposite_lanes_in_one_corridor_give_two_components(rng):
    east = lane((0.0, 0.5), 0.0, 1.0, 30, 10.0, 0, rng)
    west = lane((10.0, 0.5), np.pi, 1.3, 20, 10.0, 100, rng)
    m = build_map(*combine(east, west), extent_xy=(0.0, 0.0, 10.0, 1.0))
    for ix in range(1, 9):
        w, mean = m.weights[0, ix], m.means[0, ix]
        assert (w > 0).sum() == 2
        # Weights follow the time spent: 30 people at 1 m/s vs 20 at 1.3 m/s.
        expected = (30 / 1.0) / (30 / 1.0 + 20 / 1.3)
        assert w[0] == pytest.approx(expected, abs=0.03)
        assert abs(wrap(mean[0, 0] - 0.0)) < 0.03 and mean[0, 1] == pytest.approx(1.0, abs=0.05)
        assert abs(wrap(mean[1, 0] - np.pi)) < 0.03 and mean[1, 1] == pytest.approx(1.3, abs=0.05)


def test_a_crossing_gives_two_flows_at_the_centre_and_one_on_each_arm(rng):
    east = lane((0.0, 5.5), 0.0, 1.2, 25, 11.0, 0, rng)
    north = lane((5.5, 0.0), np.pi / 2, 1.2, 25, 11.0, 100, rng, spacing_s=5.3)
    m = build_map(*combine(east, north), extent_xy=(0.0, 0.0, 11.0, 11.0))
    centre = m.weights[5, 5] > 0
    assert centre.sum() == 2
    headings = m.means[5, 5, centre, 0]
    for expected in (0.0, np.pi / 2):
        assert np.abs(wrap(headings - expected)).min() < 0.03
    for iy, ix, heading in ((5, 2, 0.0), (5, 8, 0.0), (2, 5, np.pi / 2), (8, 5, np.pi / 2)):
        assert (m.weights[iy, ix] > 0).sum() == 1
        assert abs(wrap(m.means[iy, ix, 0, 0] - heading)) < 0.03
    # The upstream terms: a single unit flow east has m = 1, c = 1, s = 0.
    m_, c, s = m.upstream_terms()[:, 5, 2]
    assert (m_, c, s) == pytest.approx((1.0, 1.0, 0.0), abs=0.01)


def test_headings_that_wrap_around_pi_make_one_component(rng):
    west = lane((10.0, 0.5), np.pi, 1.0, 30, 10.0, 0, rng, jitter_m=0.05)
    m = build_map(*west, extent_xy=(0.0, 0.0, 10.0, 1.0))
    assert ((m.weights[0, 1:9] > 0).sum(-1) == 1).all()
    assert np.abs(wrap(m.means[0, 1:9, 0, 0] - np.pi)).max() < 0.05


def test_samples_split_long_steps_and_skip_gaps():
    t = np.array([0.0, 1.0, 10.0, 11.0])
    ids = np.zeros(4, int)
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [5.0, 0.0], [5.0, 1.0]])
    s = motion_samples(t, ids, xy, max_step_m=0.25, max_gap_s=2.0)
    assert len(s) == 8  # two joined segments of 1 m, four pieces each; the 9 s gap skipped
    np.testing.assert_allclose(s.dt_s.sum(), 2.0)
    np.testing.assert_allclose(s.speed_mps, 1.0)
    np.testing.assert_allclose(s.heading_rad[4:], np.pi / 2)


def test_bad_inputs_name_the_field():
    t, ids, xy = np.array([0.0, 1.0]), np.array([1, 1]), np.zeros((2, 2))
    with pytest.raises(InputError) as err:
        build_map(t, ids, xy, resolution_m=-1.0)
    assert err.value.field == "resolution_m"
    with pytest.raises(InputError) as err:
        build_map(t, ids, xy, extent_xy=(0, 0, 1, 1), observation_time_s=np.zeros((3, 3)))
    assert err.value.field == "observation_time_s"
