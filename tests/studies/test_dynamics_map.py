"""Maps of dynamics from the simulator's logged actors: known counts."""

from __future__ import annotations

import numpy as np
import pytest

from testbed.sim.records import ActorTracks
from testbed.studies.dynamics_map import actor_tracks, map_from_runs


def _run(xy_by_person):
    """Tracks of ``(T, 2)`` positions per person, at 10 Hz."""
    xy = np.stack(xy_by_person, axis=1)
    t = 0.1 * np.arange(len(xy))
    return t, ActorTracks(xy, np.full(xy.shape[1], 0.35), np.zeros((len(xy), 0, 5)))


def test_absent_people_leave_no_rows():
    walker = np.column_stack([np.linspace(0.5, 1.5, 11), np.full(11, 0.5)])
    absent = np.full((11, 2), np.nan)
    t, actors = _run([walker, absent])
    tracks = actor_tracks(t, actors)
    assert len(tracks) == 11 and set(tracks.people.tolist()) == {0}
    np.testing.assert_array_equal(tracks.xy_m, walker)


def test_intensity_counts_passages_per_second_of_all_runs():
    # Run one: a walker crosses cells x 0..1 and 1..2 (y 0..1) in 1 s; run two: someone
    # stands in cell x 2..3 for 1 s. Every cell is watched 2 s in all.
    walker = np.column_stack([np.linspace(0.55, 1.55, 11), np.full(11, 0.5)])
    standing = np.tile([2.5, 0.5], (11, 1))
    mod = map_from_runs([_run([walker]), _run([standing])], 1.0, (0.0, 0.0, 4.0, 2.0))
    assert mod.shape == (2, 4)
    np.testing.assert_allclose(mod.observation_time_s, 2.0)
    np.testing.assert_allclose(mod.intensity[0], [0.5, 0.5, 0.5, 0.0])
    np.testing.assert_allclose(mod.intensity[1], 0.0)
    # Person-seconds: the walker's second in two cells, the stander's in one.
    assert mod.person_seconds.sum() == pytest.approx(2.0)
    assert mod.density[0, 2] == pytest.approx(0.5)
