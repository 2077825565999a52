"""Replayed real people: interpolation and transform known answers, appearing and leaving,
both lidars, the in-obstacle report and bad input."""

import warnings

import numpy as np
import pytest
from helpers import room_walls

from testbed.io.trajectories import read_tracks
from testbed.sim.actor_config import ActorsSpec, ReplaySpec
from testbed.sim.actor_set import ActorSet, build_actors
from testbed.sim.replay import ReplayedTracks, ReplayInObstacleWarning, tracks_in_obstacles
from testbed.sim.simulator import Simulator
from worlds import LidarSpec, OccupancyGrid
from worlds.errors import InputError
from worlds.world import Box, World

# time, id, x, y: person 1 walks east then north; person 2 appears at 1.5 s, leaves at 3 s.
ROWS = """time,id,x,y
0.0,1,0.0,0.0
1.0,1,1.0,0.0
2.0,1,1.0,2.0
1.5,2,4.0,4.0
3.0,2,7.0,4.0
"""


def _room(width=10.0, height=10.0, *extra):
    return World("room", (0.0, 0.0, width, height), obstacles=(*room_walls(width, height), *extra))


def _replay(tmp_path, world=None, rows=ROWS, **transform):
    path = tmp_path / "tracks.csv"
    path.write_text(rows)
    world = world or World("open", (-20.0, -20.0, 20.0, 20.0))
    spec = ActorsSpec(replay=(ReplaySpec(file=str(path), **transform),))
    return ReplayedTracks(spec, world, OccupancyGrid.from_world(world, 0.05))


def _at(replay, t_s, dt_s=0.25):
    frame = replay.reset(np.zeros(2))
    for _ in range(round(t_s / dt_s)):
        frame = replay.step(dt_s, np.zeros(2), np.zeros(2))
    return frame


def test_people_are_interpolated_between_their_rows_and_exist_only_within_them(tmp_path):
    replay = _replay(tmp_path)
    assert replay.n_people == 2
    f = _at(replay, 0.5)
    assert np.allclose(f.people_xy[0], [0.5, 0.0], atol=1e-12)
    assert np.allclose(f.people_vel[0], [1.0, 0.0], atol=1e-12)
    assert np.isnan(f.people_xy[1]).all() and np.array_equal(f.people_vel[1], [0.0, 0.0])
    f = _at(replay, 1.75)
    assert np.allclose(f.people_xy, [[1.0, 1.5], [4.5, 4.0]], atol=1e-12)
    assert np.allclose(f.people_vel, [[0.0, 2.0], [2.0, 0.0]], atol=1e-12)
    f = _at(replay, 2.5)  # person 1 has left, person 2 walks on
    assert np.isnan(f.people_xy[0]).all()
    assert np.allclose(f.people_xy[1], [6.0, 4.0], atol=1e-12)
    assert np.isnan(_at(replay, 3.25).people_xy).all()  # everybody gone
    assert np.array_equal(f.people_radius_m, [0.35, 0.35])


def test_the_transform_turns_moves_and_retimes_the_tracks(tmp_path):
    # yaw 90 deg: file (1, 0) -> (0, 1), then + offset; the file's 0 s plays at 2 s and its
    # 1 s half a second later (twice as fast).
    replay = _replay(
        tmp_path, offset_m=(5.0, -3.0), yaw_rad=np.pi / 2, time_offset_s=2.0, time_scale=2.0
    )
    assert np.isnan(_at(replay, 1.75).people_xy).all()
    f = _at(replay, 2.5)
    assert np.allclose(f.people_xy[0], [5.0, -2.0], atol=1e-12)
    assert np.allclose(f.people_vel[0], [-4.0, 0.0], atol=1e-12)  # 2 m/s north in the file
    f = _at(replay, 2.25)
    assert np.allclose(f.people_xy[0], [5.0, -2.5], atol=1e-12)
    assert np.allclose(f.people_vel[0], [0.0, 2.0], atol=1e-12)


def test_a_ucy_file_replays_its_rows_exactly_at_their_times(shared_data):
    path = shared_data / "people" / "ucy-crowds_zara01.txt"
    world = World("hall", (-1.0, -1.0, 17.0, 14.0))
    spec = ActorsSpec(replay=(ReplaySpec(file=str(path)),))
    replay = ReplayedTracks(spec, world, OccupancyGrid.from_world(world, 0.1))
    tracks = read_tracks(path)
    assert replay.n_people == len(tracks.people) == 148
    # At a row's own time (10 frames = 0.4 s after the file's first), the replay puts each
    # person present on its row: the rows of frame 250 at 10 s.
    frame = replay.reset(np.zeros(2))
    for _ in range(25):
        frame = replay.step(0.4, np.zeros(2), np.zeros(2))
    rows = np.isclose(tracks.t_s, tracks.t_s.min() + 10.0)
    present = np.isfinite(frame.people_xy[:, 0])
    rank = np.searchsorted(tracks.people, tracks.ids[rows])
    assert set(rank) <= set(np.flatnonzero(present)) and rows.sum() >= 3
    # 25 * 0.4 s rounds to 10 s within 1e-15 s; people walk ~1 m/s.
    np.testing.assert_allclose(frame.people_xy[rank], tracks.xy_m[rows], rtol=0, atol=1e-12)


def test_same_files_same_people_and_reset_starts_over(tmp_path):
    a, b = _replay(tmp_path), _replay(tmp_path)
    run = [f.people_xy for f in (_at(a, t) for t in (0.5, 1.75, 2.5))]
    again = [f.people_xy for f in (_at(b, t) for t in (0.5, 1.75, 2.5))]
    for x, y in zip(run, again, strict=True):
        assert np.array_equal(x, y, equal_nan=True)


@pytest.mark.parametrize("backend", ["grid", "pybullet"])
def test_both_lidars_see_replayed_people_while_they_are_there(tmp_path, backend):
    # Person 1 stands 2 m ahead of the lidar from 0 to 1 s; person 2 comes later elsewhere.
    rows = "time,id,x,y\n0,1,4,5\n1,1,4,5\n5,2,8,8\n6,2,8,8\n"
    world = _room()
    replay = _replay(tmp_path, world, rows)
    lidar = LidarSpec(beams=90, backend=backend, range_noise_std_m=0.0, min_range_m=0.0)
    ahead = np.argmin(np.abs(lidar.angles()))
    with Simulator(world, lidar, actors=replay) as sim:
        sim.reset([2.0, 5.0, 0.0])
        seen = sim.scan().ranges_m[ahead]
        for _ in range(15):
            sim.step(0.0, 0.0, 0.1)
        gone = sim.scan().ranges_m[ahead]
    tol = 1e-9 if backend == "grid" else 5e-3  # analytic circle; Bullet's convex cast
    assert abs(seen - (2.0 - 0.35)) < tol
    assert gone == pytest.approx(7.8, abs=0.05)  # the wall behind


def test_positions_inside_an_obstacle_are_reported_not_dropped(tmp_path):
    # Person 1 walks at 0.5 m/s through a pillar at (5, 5), 4.5 m to 5.5 m: 20 rows of 121,
    # from 5.0 s (rows on the 0.05 m cells' centres, none on an edge).
    pillar = Box(5.0, 5.0, 0.0, 1.0, 1.0, "clutter")
    rows = "time,id,x,y\n" + "".join(f"{t / 10},1,{2.025 + t / 20},5\n" for t in range(121))
    world = _room(10.0, 10.0, pillar)
    with pytest.warns(ReplayInObstacleWarning, match=r"of 121 replayed positions \(1 people\)"):
        replay = _replay(tmp_path, world, rows)
    report = replay.report
    assert (report.rows, report.people, report.first_id) == (20, 1, 0)
    assert report.first_s == pytest.approx(5.0, abs=1e-12)
    # The run's tracks give the same count (summary.json's person_steps_in_obstacles).
    frames = [replay.reset(np.zeros(2))] + [
        replay.step(0.1, np.zeros(2), np.zeros(2)) for _ in range(130)
    ]
    t = np.arange(len(frames)) * 0.1
    grid = OccupancyGrid.from_world(world, 0.05)
    run = tracks_in_obstacles(t, np.array([f.people_xy for f in frames]), grid)
    assert run.rows == report.rows and run.first_s == pytest.approx(5.0, abs=1e-12)


def test_a_clean_replay_warns_nothing(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert _replay(tmp_path).report.rows == 0


def test_a_transform_that_puts_a_track_outside_the_world_is_refused(tmp_path):
    with pytest.raises(InputError, match="outside the world's bounds") as err:
        _replay(tmp_path, _room(), offset_m=(9.0, 0.0))
    assert err.value.field == "actors.replay.0.offset_m"


def test_unknown_columns_name_the_file_and_the_column(tmp_path):
    with pytest.raises(InputError, match="unknown column") as err:
        _replay(tmp_path, columns=("time", "id", "x", "height"))
    assert err.value.field == "height" and "tracks.csv" in str(err.value)


def test_replay_replaces_simulated_people_but_drives_forklifts_among_them(tmp_path):
    with pytest.raises(InputError, match="replayed people replace simulated ones"):
        ActorsSpec(people=3, replay=(ReplaySpec(file="x.csv"),))
    path = tmp_path / "tracks.csv"
    path.write_text(ROWS)
    world = World("open", (-20.0, -20.0, 20.0, 20.0))
    spec = ActorsSpec(
        replay=(ReplaySpec(file=str(path)),), forklifts=1, paths=(((-10.0, -10.0), (10.0, -10.0)),)
    )
    actors = build_actors(spec, world, OccupancyGrid.from_world(world, 0.1))
    assert isinstance(actors, ActorSet)
    frame = actors.reset(np.zeros(2))
    assert frame.people_xy.shape == (2, 2) and frame.forklifts.shape == (1, 5)
