"""Tests for testbed.experiments.metrics: known answers, TUM round trips, input errors, and evo."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from helpers import noisy_estimate, random_track
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from testbed.experiments.metrics import (
    ape,
    path_pairs,
    read_tum,
    rpe_per_metre,
    statistics,
    write_tum,
)
from worlds.errors import InputError
from worlds.se2 import wrap_angle

# Spacing of the straight synthetic tracks (m); a power of two so path sums are exact.
STEP_M = 0.25


def straight_track(n: int, step_m: float = STEP_M) -> NDArray[np.float64]:
    """``n`` poses along +x, ``step_m`` apart, heading 0."""
    x = np.arange(n) * step_m
    return np.column_stack([x, np.zeros(n), np.zeros(n)])


# --- statistics ---------------------------------------------------------------------------


def test_statistics_known_answer() -> None:
    s = statistics([3.0, 4.0])
    assert s.rmse == pytest.approx(math.sqrt(12.5))
    assert s.to_dict() == pytest.approx(
        {
            "rmse": math.sqrt(12.5),
            "mean": 3.5,
            "median": 3.5,
            "std": 0.5,
            "min": 3.0,
            "max": 4.0,
            "sse": 25.0,
        }
    )
    assert list(s.to_dict()) == ["rmse", "mean", "median", "std", "min", "max", "sse"]


@pytest.mark.parametrize("bad", [[], [1.0, np.nan], [[1.0, 2.0]]])
def test_statistics_rejects_bad_errors(bad: list) -> None:
    with pytest.raises(InputError, match="errors"):
        statistics(bad)


# --- APE ------------------------------------------------------------------------------------


def test_constant_offset_gives_ape_of_the_offset_and_zero_rpe() -> None:
    gt = random_track(np.random.default_rng(1), 300)
    est = gt + np.array([0.1, 0.0, 0.0])
    result = ape(gt, est)
    stats = result.stats()
    assert stats["translation_m"].rmse == pytest.approx(0.1, abs=1e-12)
    assert stats["translation_m"].max == pytest.approx(0.1, abs=1e-12)
    assert stats["heading_rad"].max == 0.0
    rpe = rpe_per_metre(gt, est)
    assert len(rpe.pairs) > 10
    np.testing.assert_allclose(rpe.translation_m, 0.0, atol=1e-12)
    np.testing.assert_allclose(rpe.heading_rad, 0.0, atol=1e-12)


def test_ape_heading_error_across_the_wrap() -> None:
    gt = np.array([[1.0, 2.0, math.pi - 0.1]])
    est = np.array([[1.0, 2.0, -math.pi + 0.1]])
    result = ape(gt, est)
    assert result.heading_rad[0] == pytest.approx(0.2, abs=1e-12)
    assert result.translation_m[0] == 0.0
    # Symmetric in sign.
    assert ape(est, gt).heading_rad[0] == pytest.approx(0.2, abs=1e-12)


def test_ape_leaves_inputs_alone_and_returns_read_only_arrays() -> None:
    gt = random_track(np.random.default_rng(2), 50)
    est = noisy_estimate(np.random.default_rng(3), gt)
    gt_before, est_before = gt.copy(), est.copy()
    result = ape(gt, est)
    np.testing.assert_array_equal(gt, gt_before)
    np.testing.assert_array_equal(est, est_before)
    with pytest.raises(ValueError, match="read-only"):
        result.translation_m[0] = 1.0


# --- RPE ------------------------------------------------------------------------------------


def test_path_pairs_are_consecutive_and_at_least_delta_long() -> None:
    # Steps of 0.25 m but a 0.6 m delta: each pair needs three steps (0.75 m).
    pairs, path = path_pairs(straight_track(11)[:, :2], 0.6)
    np.testing.assert_array_equal(pairs, [[0, 3], [3, 6], [6, 9]])
    np.testing.assert_allclose(path, 0.75)


def test_linear_scale_drift_gives_a_constant_rpe_per_metre() -> None:
    # The estimate overshoots every metre of travel by 5 cm: its error grows linearly
    # along the run, so every 1 m pair carries the same 5 cm.
    gt = straight_track(41)  # 10 m
    s = gt[:, 0]
    est = np.column_stack([1.05 * s, np.zeros_like(s), np.zeros_like(s)])
    rpe = rpe_per_metre(gt, est, delta_m=1.0)
    np.testing.assert_array_equal(
        rpe.pairs, np.column_stack([np.arange(0, 40, 4), np.arange(4, 41, 4)])
    )
    np.testing.assert_allclose(rpe.path_m, 1.0)
    np.testing.assert_allclose(rpe.translation_m, 0.05, atol=1e-12)
    np.testing.assert_allclose(rpe.heading_rad, 0.0, atol=1e-12)
    assert rpe.stats()["translation_m"].rmse == pytest.approx(0.05, abs=1e-12)
    # APE, by contrast, grows along the run to 5 % of 10 m.
    assert ape(gt, est).translation_m[-1] == pytest.approx(0.5, abs=1e-12)


def test_linear_heading_drift_gives_a_constant_rpe_heading_per_metre() -> None:
    # Right positions, but the heading drifts by 0.02 rad per metre travelled.
    gt = straight_track(41)
    est = gt.copy()
    est[:, 2] = 0.02 * gt[:, 0]
    rpe = rpe_per_metre(gt, est, delta_m=1.0)
    assert len(rpe.pairs) == 10
    np.testing.assert_allclose(rpe.heading_rad, 0.02, atol=1e-12)


def test_rpe_half_metre_pairs_halve_the_error() -> None:
    gt = straight_track(41)
    s = gt[:, 0]
    est = np.column_stack([1.05 * s, np.zeros_like(s), np.zeros_like(s)])
    rpe = rpe_per_metre(gt, est, delta_m=0.5)
    assert len(rpe.pairs) == 20
    np.testing.assert_allclose(rpe.translation_m, 0.025, atol=1e-12)


def test_rpe_needs_a_path_of_at_least_delta() -> None:
    gt = straight_track(4)  # 0.75 m
    with pytest.raises(InputError, match="delta_m"):
        rpe_per_metre(gt, gt, delta_m=1.0)
    with pytest.raises(InputError, match="delta_m"):
        rpe_per_metre(gt, gt, delta_m=0.0)


# --- input errors ---------------------------------------------------------------------------


def test_mismatched_lengths_are_an_input_error() -> None:
    with pytest.raises(InputError, match="estimate") as err:
        ape(straight_track(5), straight_track(4))
    assert err.value.field == "estimate"
    with pytest.raises(InputError, match="estimate"):
        rpe_per_metre(straight_track(5), straight_track(4))


@pytest.mark.parametrize(
    ("gt", "est", "field"),
    [
        (np.zeros((3, 2)), np.zeros((3, 3)), "groundtruth"),
        (np.zeros((3, 3)), np.zeros(3), "estimate"),
        (np.zeros((0, 3)), np.zeros((0, 3)), "groundtruth"),
    ],
)
def test_bad_shapes_are_an_input_error(gt: NDArray, est: NDArray, field: str) -> None:
    with pytest.raises(InputError) as err:
        ape(gt, est)
    assert err.value.field == field


@pytest.mark.parametrize("field", ["groundtruth", "estimate"])
def test_nan_is_an_input_error_naming_the_field_and_pose(field: str) -> None:
    gt, est = straight_track(5), straight_track(5)
    (gt if field == "groundtruth" else est)[2, 1] = np.nan
    with pytest.raises(InputError, match="pose 2") as err:
        ape(gt, est)
    assert err.value.field == field


# --- TUM files ------------------------------------------------------------------------------


def test_tum_round_trip_is_exact(tmp_path: Path) -> None:
    rng = np.random.default_rng(4)
    poses = random_track(rng, 200)
    poses[:4, 2] = [math.pi, -math.pi + 1e-12, math.pi - 1e-12, 0.0]
    stamps = 1_700_000_000.0 + 0.05 * np.arange(len(poses))
    path = write_tum(tmp_path / "gt.tum", stamps, poses)
    stamps_back, poses_back = read_tum(path)
    np.testing.assert_array_equal(stamps_back, stamps)
    np.testing.assert_array_equal(poses_back[:, :2], poses[:, :2])
    assert np.max(np.abs(wrap_angle(poses_back[:, 2] - poses[:, 2]))) < 1e-9
    assert np.all((poses_back[:, 2] > -math.pi) & (poses_back[:, 2] <= math.pi))
    first = path.read_text().splitlines()[1].split()
    assert len(first) == 8
    assert float(first[3]) == 0.0  # z


def test_ape_from_tum_files_equals_ape_from_arrays(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    gt = random_track(rng, 300)
    est = noisy_estimate(rng, gt)
    stamps = 0.1 * np.arange(len(gt))
    _, gt_back = read_tum(write_tum(tmp_path / "gt.tum", stamps, gt))
    _, est_back = read_tum(write_tum(tmp_path / "est.tum", stamps, est))
    direct, via_files = ape(gt, est).stats(), ape(gt_back, est_back).stats()
    for key in ("translation_m", "heading_rad"):
        assert via_files[key].to_dict() == pytest.approx(direct[key].to_dict(), abs=1e-12)
    assert via_files["translation_m"].rmse == direct["translation_m"].rmse


def test_read_tum_takes_comments_tabs_and_3d_quaternions(tmp_path: Path) -> None:
    yaw, pitch, roll = 2.5, 0.2, -0.3
    qx, qy, qz, qw = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat()
    path = tmp_path / "other.tum"
    path.write_text(
        "# written by someone else\n"
        "\n"
        f"1.0 0.5 -0.5 1.2 {qx} {qy} {qz} {qw}\n"
        f"  # indented comment\n"
        f"2.0\t1.5\t0.5\t0.0\t0\t0\t{2 * math.sin(0.35)}\t{2 * math.cos(0.35)}\n"  # |q| = 2
    )
    stamps, poses = read_tum(path)
    np.testing.assert_array_equal(stamps, [1.0, 2.0])
    np.testing.assert_allclose(poses[:, :2], [[0.5, -0.5], [1.5, 0.5]])
    np.testing.assert_allclose(poses[:, 2], [yaw, 0.7], atol=1e-12)


@pytest.mark.parametrize(
    ("line", "problem"),
    [
        ("1.0 0 0 0 0 0 0", "expected 8 values"),
        ("1.0 0 0 0 0 0 0 1 9", "expected 8 values"),
        ("1.0 0 zero 0 0 0 0 1", "not a number"),
        ("1.0 0 nan 0 0 0 0 1", "NaN"),
        ("1.0 0 0 0 0 0 0 0", "zero length"),
    ],
)
def test_malformed_tum_line_names_file_and_line(tmp_path: Path, line: str, problem: str) -> None:
    path = tmp_path / "bad.tum"
    path.write_text(f"# header\n0.0 0 0 0 0 0 0 1\n{line}\n")
    with pytest.raises(InputError, match=problem) as err:
        read_tum(path)
    assert err.value.source == str(path)
    assert "line 3:" in str(err.value)
    assert str(path) in str(err.value)


def test_missing_or_empty_tum_file(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="file not found"):
        read_tum(tmp_path / "nope.tum")
    empty = tmp_path / "empty.tum"
    empty.write_text("# only a header\n")
    with pytest.raises(InputError, match="no poses"):
        read_tum(empty)


def test_write_tum_rejects_mismatched_stamps(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="stamps_s"):
        write_tum(tmp_path / "x.tum", np.arange(3.0), straight_track(4))
    with pytest.raises(InputError, match="poses"):
        write_tum(tmp_path / "x.tum", np.arange(4.0), np.zeros((4, 2)))


# --- cross-check against evo (skipped unless evo is installed) -------------------------------


def test_matches_evo_ape_and_rpe(tmp_path: Path) -> None:
    pytest.importorskip("evo")
    from evo.core import metrics as evo_metrics
    from evo.tools import file_interface

    rng = np.random.default_rng(6)
    gt = random_track(rng, 400)
    est = noisy_estimate(rng, gt)
    stamps = 0.1 * np.arange(len(gt))
    # Read our own files with evo's reader: this checks the file format too.
    ref = file_interface.read_tum_trajectory_file(write_tum(tmp_path / "gt.tum", stamps, gt))
    traj = file_interface.read_tum_trajectory_file(write_tum(tmp_path / "est.tum", stamps, est))
    rel = evo_metrics.PoseRelation

    ours_ape = ape(gt, est)
    for relation, ours in (
        (rel.translation_part, ours_ape.translation_m),
        (rel.rotation_angle_rad, ours_ape.heading_rad),
    ):
        metric = evo_metrics.APE(relation)
        metric.process_data((ref, traj))
        np.testing.assert_allclose(ours, metric.error, atol=1e-7)
        stats = metric.get_all_statistics()
        assert statistics(ours).to_dict() == pytest.approx(stats, abs=1e-7)

    ours_rpe = rpe_per_metre(gt, est, delta_m=1.0)
    for relation, ours in (
        (rel.translation_part, ours_rpe.translation_m),
        (rel.rotation_angle_rad, ours_rpe.heading_rad),
    ):
        metric = evo_metrics.RPE(
            relation,
            delta=1.0,
            delta_unit=evo_metrics.Unit.meters,
            all_pairs=False,
            pairs_from_reference=True,
        )
        metric.process_data((ref, traj))
        np.testing.assert_array_equal(ours_rpe.pairs[:, 1], metric.delta_ids)
        np.testing.assert_allclose(ours, metric.error, atol=1e-7)
