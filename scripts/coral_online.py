"""Does online CorAl introspection flag the steps where localisation goes wrong?

Drives the shipped warehouse with the lidar cropped to 6 m (the robot then gets 0.3 to 1 m
of error inside the aisles) for several seeds, with ``ExperimentConfig.coral_classifier``
set: every step scores the new scan against the previous one, both placed at the MCL
estimates, and flags ``p_aligned < 0.5``. With ``--lag L`` the script instead runs its own
:class:`~testbed.localisation.coral_monitor.CoralMonitor` that compares each scan with the one ``L``
steps back. The classifier is trained first on scans simulated along the training world's
route (default: the warehouse itself) with the same lidar, spaced like ``L`` control steps
at cruise speed, or on CARMEN logs.

For each event the table gives its share of the steps, the ROC-AUC of ``1 - p_aligned``
as a score for it, and the flag rate on the steps with and without it:

* ``error > E``: the position error of the step is above ``E`` (default 0.3 m);
* ``growth > G``: the position error grew by more than ``G`` (default 0.1 m) over the
  last ``window`` steps (default 10, i.e. 1 s);
* ``jump > J``: the estimate's motion between the two compared scans (``lag`` steps
  apart) differs from the true motion by more than ``J`` (default 0.05 m). This is what
  CorAl between two scans can see: a constant offset moves both scans together and keeps
  them aligned.

Run from the repository root (about half a minute per seed)::

    .venv/bin/python scripts/coral_online.py --seeds 0 1 2 3 4
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from quality.coral.classifier import load_classifier
from quality.granger import auroc
from testbed.experiments.records import CORAL_FLAG, RunResult
from testbed.experiments.runner import run_experiment
from testbed.experiments.spec import ExperimentConfig
from testbed.localisation.coral_monitor import CoralMonitor
from testbed.studies.coral import train_monitor_classifier
from worlds import LidarSpec, Scan
from worlds.se2 import relative

OUT = Path("results/coral_online")


@dataclass(frozen=True)
class Event:
    """One kind of localisation trouble, as a per-step mask (see the module docstring)."""

    name: str
    mask: NDArray[np.bool_]


def step_events(
    run: RunResult, error_m: float, growth_m: float, window: int, jump_m: float, lag: int
) -> list[Event]:
    """The trouble events of every step of a run (see the module docstring)."""
    err = run.error_m
    growth = np.full(len(err), np.nan)
    growth[window:] = err[window:] - err[:-window]
    d_est = relative(run.pose_est[:-lag], run.pose_est[lag:])
    d_true = relative(run.pose_true[:-lag], run.pose_true[lag:])
    jump = np.concatenate([np.full(lag, np.nan), np.hypot(*(d_est - d_true)[:, :2].T)])
    return [
        Event(f"error > {error_m:g} m", err > error_m),
        Event(f"growth > {growth_m:g} m / {window} steps", growth > growth_m),
        Event(f"jump > {jump_m:g} m", jump > jump_m),
    ]


def drive(
    base: ExperimentConfig, lidar: LidarSpec, seed: int, classifier: Path, lag: int
) -> tuple[RunResult, NDArray[np.float64]]:
    """One run and its per-step P(aligned).

    With ``lag`` 1 this is the closed loop's own monitor (``coral_classifier`` in the
    config); otherwise a :class:`CoralMonitor` with that lag watches the run.
    """
    if lag == 1:
        run = run_experiment(
            dataclasses.replace(base, lidar=lidar, seed=seed, coral_classifier=str(classifier))
        )
        return run, run.coral_p_aligned
    monitor = CoralMonitor(load_classifier(classifier), CORAL_FLAG, lag=lag)
    p: list[float] = []

    def observe(scan: Scan, pose_est: NDArray[np.float64]) -> None:
        p.append(monitor.update(scan, pose_est).p_aligned)

    run = run_experiment(dataclasses.replace(base, lidar=lidar, seed=seed), observe=observe)
    return run, np.array(p)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--world", default="warehouse")
    parser.add_argument("--lidar-range", type=float, default=6.0)
    parser.add_argument("--train", nargs="+", default=["warehouse"], help="worlds or logs")
    parser.add_argument("--classifier", type=Path, help="use this classifier, do not train")
    parser.add_argument("--error", type=float, default=0.3, help="error event threshold (m)")
    parser.add_argument("--growth", type=float, default=0.1, help="growth threshold (m)")
    parser.add_argument("--window", type=int, default=10, help="growth window (steps)")
    parser.add_argument("--jump", type=float, default=0.05, help="jump threshold (m)")
    parser.add_argument("--lag", type=int, default=1, help="compare with the scan L steps back")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()

    base = ExperimentConfig(world=args.world)
    lidar = dataclasses.replace(base.lidar, max_range_m=args.lidar_range)
    classifier = args.classifier
    if classifier is None:
        # The compared scans are ``lag`` control steps apart, at cruise speed.
        spacing = args.lag * base.control.max_speed_mps * base.dt_s
        classifier = train_monitor_classifier(
            args.train, lidar, spacing, args.out / "classifier-coral-consecutive.json", 0
        )
        print(f"trained {classifier} on {', '.join(args.train)} (spacing {spacing:g} m)")

    per_event: dict[str, list[tuple[NDArray[np.bool_], NDArray[np.float64]]]] = {}
    print(f"{'seed':>4} {'steps':>6} {'APE mean':>9} {'err>0.3':>8} {'flagged':>8}")
    for seed in args.seeds:
        run, p_aligned = drive(base, lidar, seed, classifier, args.lag)
        scored = np.isfinite(p_aligned)
        badness = 1.0 - p_aligned
        events = step_events(run, args.error, args.growth, args.window, args.jump, args.lag)
        for event in events:
            ok = scored & np.isfinite(run.error_m)
            per_event.setdefault(event.name, []).append((event.mask[ok], badness[ok]))
        flagged = p_aligned[scored] < CORAL_FLAG
        print(
            f"{seed:4d} {scored.sum():6d} {run.error_m.mean():8.3f}m "
            f"{np.mean(run.error_m > args.error):8.1%} {flagged.mean():8.1%}"
        )

    print(
        f"\nall seeds {args.seeds}, lag {args.lag}: 1 - p_aligned as a score, "
        f"flag = p_aligned < {CORAL_FLAG}"
    )
    print(f"{'event':30s} {'share':>7} {'ROC-AUC':>8} {'flag|event':>11} {'flag|no event':>14}")
    for name, parts in per_event.items():
        mask = np.concatenate([m for m, _ in parts])
        score = np.concatenate([s for _, s in parts])
        flag = score > 1.0 - CORAL_FLAG
        print(
            f"{name:30s} {mask.mean():7.1%} {auroc(mask, score):8.3f} "
            f"{flag[mask].mean():11.1%} {flag[~mask].mean():14.1%}"
        )


if __name__ == "__main__":
    main()
