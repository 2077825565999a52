"""Trajectory files: the UCY file reads with its time base, THÖR-style CSVs with and without a
header and a column map, units scale, and unknown or missing columns are refused by name."""

from __future__ import annotations

import numpy as np
import pytest

from testbed.io.trajectories import UCY_FRAME_PERIOD_S, Tracks, read_tracks
from worlds.errors import InputError


def test_ucy_students003_reads_with_the_readme_counts_and_time_base(shared_data):
    tracks = read_tracks(shared_data / "people" / "ucy-students003.txt")
    assert len(tracks) == 17953
    assert tracks.people.size == 434
    # Annotated every tenth frame at 25 Hz: 0.4 s between a person's rows.
    assert tracks.time_step_s() == pytest.approx(0.4, abs=1e-9)
    assert tracks.t_s.min() == 0.0


def test_eth_ucy_rows_sort_by_person_then_time(tmp_path):
    path = tmp_path / "a.txt"
    path.write_text("10\t2\t1.0\t2.0\n0\t2\t0.0\t2.0\n0\t1\t5.0\t5.0\n")
    tracks = read_tracks(path)
    np.testing.assert_array_equal(tracks.ids, [1, 2, 2])
    np.testing.assert_allclose(tracks.t_s, [0.0, 0.0, 10 * UCY_FRAME_PERIOD_S])
    np.testing.assert_allclose(tracks.xy_m[1:], [[0.0, 2.0], [1.0, 2.0]])
    assert np.isnan(tracks.speed_mps).all()
    assert not tracks.xy_m.flags.writeable


def test_thor_csv_without_header_keeps_speed_and_angle(tmp_path):
    path = tmp_path / "thor.csv"
    path.write_text("0.0,7,1.0,2.0,1.2,0.5\n0.4,7,1.4,2.2,1.1,0.6\n")
    tracks = read_tracks(path)
    np.testing.assert_allclose(tracks.t_s, [0.0, 0.4])
    np.testing.assert_allclose(tracks.speed_mps, [1.2, 1.1])
    np.testing.assert_allclose(tracks.angle_rad, [0.5, 0.6])


def test_header_names_the_columns_and_units_scale(tmp_path):
    path = tmp_path / "atc.csv"
    path.write_text(
        "timestamp,person_id,x,y,z,velocity,motion_angle,facing_angle\n"
        "1000,3,1000,2000,1500,1200,0.1,0.2\n1500,3,1500,2000,1500,1000,0.1,0.2\n"
    )
    tracks = read_tracks(path, time_unit_s=1e-3, length_unit_m=1e-3)
    np.testing.assert_allclose(tracks.t_s, [1.0, 1.5])
    np.testing.assert_allclose(tracks.xy_m, [[1.0, 2.0], [1.5, 2.0]])
    np.testing.assert_allclose(tracks.speed_mps, [1.2, 1.0])


def test_obsmat_layout_takes_y_from_the_fifth_column_and_speed_from_vx_vy(tmp_path):
    path = tmp_path / "obsmat.txt"
    path.write_text("6 1 1.0 0.0 3.0 0.3 0.0 0.4\n")
    tracks = read_tracks(path, "obsmat", frame_period_s=1 / 15)
    np.testing.assert_allclose(tracks.xy_m, [[1.0, 3.0]])
    np.testing.assert_allclose(tracks.t_s, [0.4])
    np.testing.assert_allclose(tracks.speed_mps, [0.5])


def test_unknown_header_column_names_file_and_field(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("time,id,x,y,mood\n0,1,0,0,3\n")
    with pytest.raises(InputError) as err:
        read_tracks(path)
    assert err.value.field == "mood"
    assert err.value.source == str(path)


def test_unknown_column_in_a_column_map_and_unknown_layout_are_refused(tmp_path):
    path = tmp_path / "a.txt"
    path.write_text("0 1 0 0\n")
    with pytest.raises(InputError) as err:
        read_tracks(path, ("frame", "id", "x", "height"))
    assert err.value.field == "height"
    with pytest.raises(InputError, match="unknown layout"):
        read_tracks(path, "sdd")


@pytest.mark.parametrize(
    ("columns", "field"),
    [(("frame", "id", "x", "-"), "y"), (("frame", "time", "id", "x", "y"), "time")],
)
def test_missing_or_doubled_time_columns_are_refused(tmp_path, columns, field):
    path = tmp_path / "a.txt"
    path.write_text(" ".join(["0"] * len(columns)) + "\n")
    with pytest.raises(InputError) as err:
        read_tracks(path, columns)
    assert err.value.field == field


def test_ragged_rows_and_non_numbers_are_refused(tmp_path):
    ragged = tmp_path / "r.txt"
    ragged.write_text("0 1 0 0\n1 1 0\n")
    with pytest.raises(InputError, match="row 2 has 3 columns"):
        read_tracks(ragged)
    words = tmp_path / "w.csv"
    words.write_text("0,1,0,0\n1,1,a,0\n")
    with pytest.raises(InputError, match="not a number"):
        read_tracks(words)


def test_from_arrays_and_time_step():
    tracks = Tracks.from_arrays(
        np.array([0.2, 0.0, 0.1]), np.array([4, 4, 4]), np.zeros((3, 2)), "sim"
    )
    np.testing.assert_allclose(tracks.t_s, [0.0, 0.1, 0.2])
    assert tracks.time_step_s() == pytest.approx(0.1)
    assert tracks.track_starts.tolist() == [True, False, False]
