"""Accuracy-vs-error evaluation: pair sampling, ICP label refinement, the curves on small
simulated worlds and one small real log pair, CSV / figure output and the CLI."""

import csv

import numpy as np
import pytest
import typer
from helpers import box_world
from typer.testing import CliRunner

from quality.coral import Coral, coral
from quality.coral_eval import (
    ACCURACY_COLUMNS,
    PAIR_KINDS,
    EvalConfig,
    SimScans,
    error_offsets,
    evaluate,
    load_scan_set,
    pair_indices,
    plot_accuracy,
    plot_disagreement,
    read_accuracy_csv,
    refine_pose,
    route_poses,
    sample_pairs,
    simulate_scans,
    write_accuracy_csv,
)
from testbed.cli.coral import register
from worlds.catalog import resolve_world
from worlds.errors import InputError
from worlds.se2 import compose, relative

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


def test_pair_indices_known_answers():
    poses = np.column_stack([np.arange(8.0), np.zeros(8), np.zeros(8)])
    np.testing.assert_array_equal(pair_indices(poses, "consecutive", 3.0)[:2], [[0, 1], [1, 2]])
    np.testing.assert_array_equal(
        pair_indices(poses, "distant", 3.0), [[0, 3], [1, 4], [2, 5], [3, 6], [4, 7]]
    )


def test_error_offsets_have_the_asked_magnitudes():
    off = error_offsets(50, (0.05, 0.3, 1.0), np.random.default_rng(0))
    assert off.shape == (50, 3, 3)
    np.testing.assert_allclose(
        np.hypot(off[..., 0], off[..., 1]), np.tile([0.05, 0.3, 1.0], (50, 1))
    )
    assert np.all(off[..., 2] == 0.0)


def test_refine_pose_recovers_a_known_offset(box_scans):
    a, b = box_scans.scans[10], box_scans.scans[11]
    wrong = compose(b.pose_world, [0.06, -0.04, 0.015])
    fixed = refine_pose(a.points_world(), b.points(), wrong, gate_m=0.3)
    err = relative(b.pose_world, fixed)
    # From 7 cm / 0.9 deg off to within a centimetre and a quarter degree.
    assert np.hypot(err[0], err[1]) < 0.01 and abs(err[2]) < 0.005
    assert coral(a.points_world(), b.points_world()).valid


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


def test_csv_round_trip_and_figures(tmp_path, box_scans):
    result = evaluate(
        [box_scans],
        [box_scans],
        EvalConfig(errors_m=(0.2,), max_pairs=5, pair_kinds=("consecutive",)),
    )
    path = write_accuracy_csv(result.rows, tmp_path / "accuracy.csv")
    with path.open() as f:
        assert tuple(next(csv.reader(f))) == ACCURACY_COLUMNS
    assert read_accuracy_csv(path) == result.rows
    assert plot_accuracy(result.rows, tmp_path / "acc.png").stat().st_size > 0
    a, b = box_scans.scans[3], box_scans.scans[4]
    pa, pb = a.points_world(), b.points_world() + np.array([0.2, 0.1])
    png = plot_disagreement(pa, pb, Coral().score(pa, pb), tmp_path / "dis.png")
    assert png.stat().st_size > 0


def test_bad_config_and_sources():
    with pytest.raises(InputError, match="pair kinds"):
        EvalConfig(pair_kinds=("sideways",))
    with pytest.raises(InputError, match="methods"):
        EvalConfig(methods=("icp",))
    with pytest.raises(InputError):
        load_scan_set("no/such/log.gz", SIM, np.random.default_rng(0))
    with pytest.raises(InputError, match="unknown world"):
        load_scan_set("atlantis", SIM, np.random.default_rng(0))


def test_cli_writes_accuracy_csv_and_figure(tmp_path):
    app = typer.Typer()
    register(app)
    world = box_world().save(tmp_path / "box.yaml")
    out = tmp_path / "out"
    runner = CliRunner()
    res = runner.invoke(
        app, ["--train", str(world), "--test", str(world), "--max-pairs", "4", "--out", str(out)]
    )
    assert res.exit_code == 0, res.output
    rows = read_accuracy_csv(out / "accuracy.csv")
    assert {r.pair_kind for r in rows} == {"consecutive", "distant"}
    assert {r.method for r in rows} == set(METHODS)
    assert (out / "accuracy.png").is_file()
    assert (out / "classifier-coral-consecutive.json").is_file()
    assert "balanced accuracy" in res.output
    bad = runner.invoke(app, ["--train", str(tmp_path / "missing.log.gz"), "--test", str(world)])
    assert bad.exit_code == 2
    assert "not found" in bad.output
