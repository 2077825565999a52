"""Accuracy-vs-error evaluation: scan simulation, pair sampling with ICP label refinement,
the curves on small simulated worlds and one small real log pair, and the CSV."""

import csv
import typing

import numpy as np
import pytest
from helpers import box_world

from quality.coral.scan_pairs import PAIR_KINDS
from testbed.studies.coral import (
    ACCURACY_COLUMNS,
    EvalConfig,
    PairKind,
    SimScans,
    evaluate,
    load_scan_set,
    read_accuracy_csv,
    route_poses,
    sample_pairs,
    simulate_scans,
    write_accuracy_csv,
)
from worlds.catalog import resolve_world
from worlds.config import from_mapping
from worlds.errors import InputError
from worlds.se2 import relative

METHODS = ("coral", "p2p", "p2l", "ndt")
SIM = SimScans(spacing_m=0.2)
SMALL = EvalConfig(errors_m=(0.1, 0.5), max_pairs=12, sim=SIM)


@pytest.fixture(scope="module")
def box_scans():
    return simulate_scans(box_world(), SIM, np.random.default_rng(0))


def test_route_poses_are_evenly_spaced_along_the_polyline():
    waypoints = np.array([[0.0, 0.0, 9.0], [2.0, 0.0, 9.0], [2.0, 1.0, 9.0]])
    p = route_poses(waypoints, 0.5)
    np.testing.assert_allclose(p[:, :2], [[0, 0], [0.5, 0], [1, 0], [1.5, 0], [2, 0], [2, 0.5]])
    np.testing.assert_allclose(p[:, 2], [0, 0, 0, 0, np.pi / 2, np.pi / 2])


def test_sample_pairs_share_structure_and_keep_true_poses(box_scans):
    rng = np.random.default_rng(1)
    for kind in ("consecutive", "distant"):
        pairs = sample_pairs(box_scans, kind, SMALL, rng)
        assert 0 < len(pairs) <= SMALL.max_pairs
        for a, b in pairs:
            dist = np.hypot(*(b.pose_world[:2] - a.pose_world[:2]))
            assert dist >= (SMALL.distant_min_m - 0.05 if kind == "distant" else 0.0)
            # Simulated poses are exact: the ICP refinement barely moves them.
            original = next(
                s
                for s in box_scans.scans
                if s.stamp_s == b.stamp_s and np.allclose(s.points(), b.points())
            )
            assert np.hypot(*relative(original.pose_world, b.pose_world)[:2]) < 0.02


def test_evaluate_on_simulated_worlds_cross_environment(box_scans):
    corridor = simulate_scans(
        resolve_world("corridor"), SimScans(spacing_m=0.3), np.random.default_rng(2)
    )
    result = evaluate([box_scans], [corridor], SMALL)
    assert len(result.rows) == 4 * 2 * 2  # methods x kinds x errors
    assert {r.method for r in result.rows} == set(METHODS)
    assert all(r.n == SMALL.max_pairs for r in result.rows)
    assert all(r.train == "box_world" and r.test == "corridor" for r in result.rows)
    for r in result.rows:
        assert r.accuracy == pytest.approx(0.5 * (r.accuracy_aligned + r.accuracy_misaligned))
    assert result.accuracy("coral", "consecutive", 0.5) >= 0.9
    # Larger errors are easier to detect.
    assert result.accuracy("coral", "consecutive", 0.5) >= result.accuracy(
        "coral", "consecutive", 0.1
    )
    assert set(result.classifiers) == {(m, k) for m in METHODS for k in PAIR_KINDS}
    # One seed reproduces the curves exactly.
    assert evaluate([box_scans], [corridor], SMALL).rows == result.rows


def test_real_logs_cross_building(shared_data):
    laser = shared_data / "laser"
    rng = np.random.default_rng(0)
    intel = load_scan_set(str(laser / "intel-corrected.log.gz"), SIM, rng)
    aces = load_scan_set(str(laser / "aces-corrected.log.gz"), SIM, rng)
    config = EvalConfig(
        errors_m=(0.3,), pair_kinds=("consecutive",), max_pairs=40, methods=("coral",)
    )
    result = evaluate([intel], [aces], config)
    assert result.accuracy("coral", "consecutive", 0.3) >= 0.85


def test_csv_round_trip(tmp_path, box_scans):
    result = evaluate(
        [box_scans],
        [box_scans],
        EvalConfig(errors_m=(0.2,), max_pairs=5, pair_kinds=("consecutive",)),
    )
    path = write_accuracy_csv(result.rows, tmp_path / "accuracy.csv")
    with path.open() as f:
        assert tuple(next(csv.reader(f))) == ACCURACY_COLUMNS
    assert read_accuracy_csv(path) == result.rows


def test_bad_config_and_sources():
    with pytest.raises(InputError, match="pair_kinds"):
        EvalConfig(pair_kinds=("sideways",))
    with pytest.raises(InputError, match="methods"):
        EvalConfig(methods=("icp",))
    with pytest.raises(InputError):
        load_scan_set("no/such/log.gz", SIM, np.random.default_rng(0))
    with pytest.raises(InputError, match="unknown world"):
        load_scan_set("atlantis", SIM, np.random.default_rng(0))


def test_config_from_a_mapping_names_the_nested_field():
    assert typing.get_args(PairKind) == PAIR_KINDS
    config = from_mapping(EvalConfig, {"sim.spacing_m": 0.5, "perturbations": {"per_pair": 4}})
    assert config.sim.spacing_m == 0.5 and config.perturbations.per_pair == 4
    assert config.sim.lidar == SimScans().lidar
    with pytest.raises(InputError, match=r"coral_eval\.sim\.lidar\.beams"):
        from_mapping(EvalConfig, {"sim": {"lidar": {"beams": 0}}})
    with pytest.raises(InputError, match=r"coral_eval\.max_pairs"):
        EvalConfig(max_pairs=0)
    with pytest.raises(InputError, match=r"coral_eval\.methods"):
        EvalConfig(methods=())
