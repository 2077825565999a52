"""``map-build`` files: the maps written and read back, one seed one map and mask, and logs
it refuses (nothing written)."""

from __future__ import annotations

import gzip
import json

import numpy as np
import pytest
from helpers import square_room_log
from PIL import Image

from quality.maps.build import POSE_DEFECTS, MapBuildConfig
from testbed.studies.log_maps import (
    MapBuildRun,
    defect_observability,
    log_maps,
    training_maps,
    write_log_maps,
)
from worlds.errors import InputError
from worlds.grid import load_map

RUN = MapBuildRun(build=MapBuildConfig(resolution_m=0.1, margin_m=0.5))


@pytest.fixture(scope="module")
def log_path(tmp_path_factory):
    return square_room_log(tmp_path_factory.mktemp("log") / "room.log.gz")


def test_writes_the_clean_and_the_damaged_map_with_its_mask(log_path, tmp_path):
    maps, files = write_log_maps(log_path, tmp_path, "loop_closure", RUN)
    names = sorted(f.name for f in files)
    assert names == sorted(
        [
            "room.yaml",
            "room-loop_closure.yaml",
            "room-loop_closure-mask.png",
            "room-loop_closure.json",
            "config.yaml",
        ]
    )
    assert load_map(tmp_path / "room.yaml") == maps.clean
    assert load_map(tmp_path / "room-loop_closure.yaml") == maps.damaged
    mask = np.asarray(Image.open(tmp_path / "room-loop_closure-mask.png"))[::-1] > 0
    np.testing.assert_array_equal(mask, maps.mask)
    np.testing.assert_array_equal(mask, maps.clean.cells != maps.damaged.cells)
    info = json.loads((tmp_path / "room-loop_closure.json").read_text())
    assert info["defect"] == "loop_closure" and info["defect_cells"] == int(mask.sum()) > 0


def test_same_seed_same_map_and_mask_other_seed_other_mask(log_path, tmp_path):
    one = log_maps(log_path, ("registration", "loop_closure"), RUN)
    two = log_maps(log_path, ("registration", "loop_closure"), RUN)
    other = log_maps(log_path, ("registration",), MapBuildRun(build=RUN.build, seed=1))
    for a, b in zip(one, two, strict=True):
        assert a.damaged == b.damaged
        np.testing.assert_array_equal(a.mask, b.mask)
    assert one[0].clean == other[0].clean
    assert not np.array_equal(one[0].mask, other[0].mask)
    write_log_maps(log_path, tmp_path / "a", "registration", RUN)
    write_log_maps(log_path, tmp_path / "b", "registration", RUN)
    for name in ("room.pgm", "room-registration.pgm", "room-registration-mask.png"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()


def test_refused_logs_and_defects_write_nothing(log_path, tmp_path):
    no_laser = tmp_path / "odom.log"
    no_laser.write_text("ODOM 0 0 0 0 0 0 0 host 0\nNEFF 3\n")
    empty = tmp_path / "empty.log"
    empty.write_text("")
    cut_line = square_room_log(tmp_path / "cut.log")
    cut_line.write_text(cut_line.read_text()[:700])
    cut_gz = tmp_path / "cut.log.gz"
    cut_gz.write_bytes(gzip.compress(gzip.decompress(log_path.read_bytes()))[:-200])
    cases = [
        (no_laser, None, "no FLASER lines"),
        (empty, None, "no FLASER lines"),
        (cut_line, None, "truncated"),
        (cut_gz, None, "cannot read the log"),
        (log_path, "melt", "unknown defect 'melt'"),
    ]
    for path, defect, message in cases:
        out = tmp_path / f"out-{path.name}-{defect}"
        with pytest.raises(InputError, match=message):
            write_log_maps(path, out, defect, RUN)
        assert not out.exists()


def test_training_maps_are_log_maps_at_each_seed(log_path):
    maps = training_maps(log_path, [0, 3], RUN)
    assert [m.corruption.defect for m in maps] == list(POSE_DEFECTS) * 2
    for seed, pair in ((0, maps[:2]), (3, maps[2:])):
        alone = log_maps(log_path, POSE_DEFECTS, MapBuildRun(build=RUN.build, seed=seed))
        for a, b in zip(pair, alone, strict=True):
            assert a.damaged == b.damaged and a.clean == b.clean
            np.testing.assert_array_equal(a.mask, b.mask)
    with pytest.raises(InputError, match="no seeds"):
        training_maps(log_path, [], RUN)


def test_defect_observability_rows_grow_with_context_and_place_a_score(log_path):
    rows = defect_observability(log_path, RUN, (0, 3), lambda grid: grid.occupied * 1.0)
    assert [(r.defect, r.context_cells) for r in rows] == [
        (d, c) for d in POSE_DEFECTS for c in (0.0, 3.0)
    ]
    maps = {m.corruption.defect: m for m in log_maps(log_path, POSE_DEFECTS, RUN)}
    for tight, wide in zip(rows[::2], rows[1::2], strict=True):
        assert tight.mask_cells == maps[tight.defect].mask.sum() > 0
        assert tight.observable_cells <= wide.observable_cells <= wide.mask_cells
        base_rate = tight.mask_cells / tight.domain_cells
        assert base_rate < tight.oracle_ap <= tight.oracle_ap_strata <= 1.0
        assert base_rate < tight.kinds_ap <= tight.oracle_ap_strata
        assert tight.kinds_ap == wide.kinds_ap
        assert tight.oracle_ap <= wide.oracle_ap
        assert 0.0 < tight.score_ap < 1.0 and 0.0 < tight.score_ap_observable < 1.0
