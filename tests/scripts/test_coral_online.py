"""scripts/coral_online.py: the trouble events of a run and the ROC-AUC helper."""

import importlib.util
import math
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def online():
    spec = importlib.util.spec_from_file_location(
        "coral_online", REPO / "scripts" / "coral_online.py"
    )
    module = importlib.util.module_from_spec(spec)
    # Registered first: its dataclasses look their module up while being built.
    sys.modules["coral_online"] = module
    spec.loader.exec_module(module)
    yield module
    del sys.modules["coral_online"]


def _run(true_x, est_x):
    """A run along x: true and estimated poses, and the position error."""
    true_x, est_x = np.asarray(true_x, float), np.asarray(est_x, float)
    zeros = np.zeros_like(true_x)
    return SimpleNamespace(
        pose_true=np.column_stack([true_x, zeros, zeros]),
        pose_est=np.column_stack([est_x, zeros, zeros]),
        error_m=np.abs(est_x - true_x),
    )


def test_events_separate_an_offset_a_jump_and_a_growth(online):
    true_x = 0.05 * np.arange(8)
    # A constant 0.4 m offset, then a 0.2 m jump back at step 5.
    est_x = true_x + np.array([0.4, 0.4, 0.4, 0.4, 0.4, 0.2, 0.2, 0.2])
    error, growth, jump = online.step_events(_run(true_x, est_x), 0.3, 0.1, 2, 0.05, lag=1)
    np.testing.assert_array_equal(error.mask, [1, 1, 1, 1, 1, 0, 0, 0])
    # The error fell: no growth anywhere.
    assert not growth.mask.any()
    # Only the step whose estimated motion differs from the true one is a jump.
    np.testing.assert_array_equal(jump.mask, [0, 0, 0, 0, 0, 1, 0, 0])


def test_jump_with_a_lag_spans_that_many_steps(online):
    true_x = 0.05 * np.arange(6)
    # The estimate drifts 3 cm a step: each step alone is under the 5 cm jump threshold.
    est_x = true_x + 0.03 * np.arange(6)
    run = _run(true_x, est_x)
    *_, one = online.step_events(run, 0.3, 0.1, 2, 0.05, lag=1)
    *_, two = online.step_events(run, 0.3, 0.1, 2, 0.05, lag=2)
    assert not one.mask.any()
    np.testing.assert_array_equal(two.mask, [0, 0, 1, 1, 1, 1])
    _, growth, _ = online.step_events(run, 0.3, 0.05, 2, 0.05, lag=1)
    np.testing.assert_array_equal(growth.mask, [0, 0, 1, 1, 1, 1])


def test_auroc_ranks_and_needs_both_classes(online):
    positive = np.array([False, False, True, True])
    assert online.auroc(positive, np.array([0.1, 0.2, 0.8, 0.9])) == 1.0
    assert online.auroc(positive, np.array([0.9, 0.8, 0.2, 0.1])) == 0.0
    assert math.isnan(online.auroc(np.ones(4, bool), np.arange(4.0)))
