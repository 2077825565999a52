"""CLiFF CSV and XML, and the NPZ: a built map survives CSV and NPZ exactly, a file in the
group's layout loads (grid inferred, components per location), bad files are refused by name."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import combine_lanes, walker_lane

from quality.dynamics.files import (
    csv_rows,
    load_npz,
    read_cliff_csv,
    read_cliff_xml,
    save_npz,
    write_cliff_csv,
)
from quality.dynamics.mod import build_map
from worlds.errors import InputError

# Rows in the layout of test-bai-cpu/CLiFF-LHMP's maps (5 significant digits, a 0.5 m
# lattice off the origin, angles in [0, 2 pi), two components at one location); made up.
THEIR_CSV = """\
-5.746,-4.643,3.9736,0.9864,0.13359,0.17457,0.17457,1.1367,0.83333,1,0.086957
-5.746,-4.143,3.8651,0.444,0.30692,0.16409,0.16409,0.10441,0.71429,1,0.10145
-5.246,-4.643,3.7225,0.47562,0.20314,0.095033,0.095033,0.12253,0.55427,1,0.26087
-5.246,-4.643,6.1398,1.2117,3.2772,-1.7833,-1.7833,1.1107,0.44573,1,0.26087
-4.246,-3.643,0.76554,0.9245,0.055212,0.004377,0.004377,0.016463,0.57778,1,0.65217
"""

THEIR_XML = """<?xml version="1.0" encoding="utf-8"?>
<map version="0.1"><parameters><x_min>0</x_min><x_max>2</x_max><y_min>-1</y_min>
<y_max>0</y_max><step>1</step><radious>1</radious><wind>1</wind></parameters>
<locations>
<location><id>1</id><p>0.5</p><q>0.25</q><pose><x>1</x><y>-1</y></pose>
<distribution><Cluster>1</Cluster><P>0.7</P><M><th>-1.5708</th><r>1.1</r></M>
<Cov><e_11>0.1</e_11><e_12>0.01</e_12><e_21>0.01</e_21><e_22>0.2</e_22></Cov></distribution>
<distribution><Cluster>2</Cluster><P>0.3</P><M><th>1.5708</th><r>0.9</r></M>
<Cov><e_11>0.3</e_11><e_12>0</e_12><e_21>0</e_21><e_22>0.4</e_22></Cov></distribution>
</location>
<location><id>2</id><pose><x>2</x><y>0</y></pose>
<distribution><P>1</P><M><th>0</th><r>1</r></M>
<Cov><e_11>0.1</e_11><e_12>0</e_12><e_21>0</e_21><e_22>0.1</e_22></Cov></distribution>
</location></locations></map>
"""


@pytest.fixture
def built():
    rng = np.random.default_rng(3)
    east = walker_lane((0.0, 1.5), 0.0, 1.0, 20, 6.0, 0, rng)
    west = walker_lane((6.0, 1.5), np.pi, 1.2, 15, 6.0, 50, rng)
    north = walker_lane((2.7, 0.0), np.pi / 2, 1.1, 15, 3.0, 100, rng)
    return build_map(*combine_lanes(east, west, north), resolution_m=0.5)


def test_csv_round_trip_is_exact(tmp_path, built):
    path = write_cliff_csv(tmp_path / "map.csv", built)
    back = read_cliff_csv(
        path, origin_xy=built.origin_xy, resolution_m=built.resolution_m, shape=built.shape
    )
    k = back.weights.shape[-1]
    np.testing.assert_array_equal(back.weights, built.weights[..., :k])
    assert (built.weights[..., k:] == 0).all()
    np.testing.assert_array_equal(back.means, built.means[..., :k, :])
    np.testing.assert_array_equal(back.covs, built.covs[..., :k, :, :])
    listed = built.weights.sum(-1) > 0
    np.testing.assert_array_equal(back.motion_ratio[listed], built.motion_ratio[listed])
    np.testing.assert_array_equal(back.observation_ratio[listed], built.observation_ratio[listed])
    # Written again: the same text.
    assert write_cliff_csv(tmp_path / "again.csv", back).read_text() == path.read_text()


def test_a_csv_in_their_layout_loads_on_its_inferred_grid(tmp_path):
    path = tmp_path / "theirs.csv"
    path.write_text(THEIR_CSV)
    mod = read_cliff_csv(path)
    assert mod.resolution_m == pytest.approx(0.5)
    assert mod.shape == (3, 4)
    np.testing.assert_allclose(mod.centres()[0, 0], [-5.746, -4.643])
    np.testing.assert_array_equal((mod.weights > 0).sum(-1)[0], [1, 2, 0, 0])
    # Values as read, in the row order of the file; the read map writes the same numbers.
    np.testing.assert_array_equal(mod.means[0, 1, 1], [6.1398, 1.2117])
    np.testing.assert_array_equal(mod.covs[0, 1, 1].reshape(-1), [3.2772, -1.7833, -1.7833, 1.1107])
    np.testing.assert_allclose(csv_rows(mod), np.loadtxt(path, delimiter=","), rtol=1e-12)
    assert np.isnan(mod.intensity).all()


def test_the_upstream_terms_of_a_read_map_weigh_its_components(tmp_path):
    path = tmp_path / "theirs.csv"
    path.write_text(THEIR_CSV)
    m, c, s = read_cliff_csv(path).upstream_terms()[:, 0, 1]
    w, th = np.array([0.55427, 0.44573]), np.array([3.7225, 6.1398])
    assert (m, c, s) == pytest.approx((w.sum(), (w * np.cos(th)).sum(), (w * np.sin(th)).sum()))


def test_their_xml_loads(tmp_path):
    path = tmp_path / "theirs.xml"
    path.write_text(THEIR_XML)
    mod = read_cliff_xml(path)
    assert mod.shape == (2, 3) and mod.resolution_m == 1.0
    np.testing.assert_allclose(mod.centres()[0, 1], [1.0, -1.0])
    np.testing.assert_allclose(mod.weights[0, 1], [0.7, 0.3])
    np.testing.assert_allclose(mod.means[0, 1, 0], [2 * np.pi - 1.5708, 1.1])
    np.testing.assert_allclose(mod.covs[0, 1, 0], [[0.1, 0.01], [0.01, 0.2]])
    assert (mod.motion_ratio[0, 1], mod.observation_ratio[0, 1]) == (0.5, 0.25)
    # Without <p> and <q> the trusts are 1; the location at (2, 0) is cell (1, 2).
    assert (mod.weights[1, 2, 0], mod.motion_ratio[1, 2]) == (1.0, 1.0)


def test_npz_round_trip_is_exact(tmp_path, built):
    back = load_npz(save_npz(tmp_path / "map.npz", built))
    for f in built.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(back, f), getattr(built, f))


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("x,y,motion_angle\n1,2,3\n", "11 columns"),
        (",".join(["x"] * 11) + "\n" + ",".join(["1"] * 11) + "\n", "not a number"),
        ("1,2,3\n", "11 columns"),
        ("0,0,0,1,1,0,0,1,1,1,1\n0.3,0,0,1,1,0,0,1,1,1,1\n1,0,0,1,1,0,0,1,1,1,1\n", "off the grid"),
    ],
)
def test_bad_csvs_are_refused_with_the_file(tmp_path, text, match):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(InputError, match=match) as err:
        read_cliff_csv(path)
    assert err.value.source == str(path)


def test_bad_xml_is_refused_with_the_element(tmp_path):
    path = tmp_path / "bad.xml"
    path.write_text("<map><locations/></map>")
    with pytest.raises(InputError) as err:
        read_cliff_xml(path)
    assert err.value.field == "parameters"
