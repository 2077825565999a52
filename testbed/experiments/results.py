"""A run's results folder: the resolved spec beside the numbers, in files other tools read.

``config.yaml`` (the resolved :class:`~testbed.experiments.spec.ExperimentConfig`),
``summary.json`` (a :class:`~testbed.experiments.records.RunSummary`, strict JSON),
``steps.csv`` (one row per control step, columns :data:`STEPS_COLUMNS`),
``groundtruth.tum`` / ``estimate.tum`` (``evo_ape tum groundtruth.tum estimate.tum``
gives the same APE), ``run.npz`` (every array of the run; with actors also ``contact``
and the tracks as ``actors_people_xy``, ``actors_people_radius_m``, ``actors_forklifts``),
``run.png`` and ``index.html`` (the run as a web page).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from testbed.experiments.metrics import write_tum
from testbed.experiments.records import RunResult
from testbed.experiments.spec import ExperimentConfig
from testbed.sim.records import ActorTracks
from worlds.config import to_plain
from worlds.records import write_json

STEPS_COLUMNS = (
    "t_s",
    "x",
    "y",
    "yaw",
    "x_est",
    "y_est",
    "yaw_est",
    "cov_xx",
    "cov_xy",
    "cov_yy",
    "cov_yawyaw",
    "n_particles",
    "error_m",
    "coral_p_aligned",
)

RESULT_FILES = (
    "config.yaml",
    "summary.json",
    "steps.csv",
    "groundtruth.tum",
    "estimate.tum",
    "run.npz",
    "run.png",
)


def write_spec(config: object, path: str | Path) -> Path:
    """Write a resolved spec (any stage config) as YAML; returns the path."""
    out = Path(path)
    out.write_text(yaml.safe_dump(to_plain(config), sort_keys=False))
    return out


def save_results(
    result: RunResult, config: ExperimentConfig, out_dir: str | Path, page: bool = True
) -> Path:
    """Write a run's results folder (see :data:`RESULT_FILES`); returns the folder.

    Args:
        result: The run.
        config: The configuration it ran with (written resolved, as ``config.yaml``).
        out_dir: Folder to write into; created if missing, files in it overwritten.
        page: Also write ``index.html``, the run as a web page
            (:func:`~testbed.figures.pages.write_run_page`); a comparison's runs leave it
            to the comparison's own page.
    """
    from testbed.figures.pages import write_run_page
    from testbed.figures.runs import plot_run  # matplotlib: imported only when plotting

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_spec(config, out / "config.yaml")
    summary = result.summary()
    write_json(out / "summary.json", summary)
    _write_steps(result, out / "steps.csv")
    write_tum(out / "groundtruth.tum", result.t_s, result.pose_true)
    write_tum(out / "estimate.tum", result.t_s, result.pose_est)
    arrays = {name: getattr(result, name) for name in RunResult.ARRAYS}
    if result.actors is not None:
        arrays["contact"] = result.contact
        arrays.update({f"actors_{n}": getattr(result.actors, n) for n in ActorTracks.ARRAYS})
    np.savez_compressed(out / "run.npz", **arrays)
    plot_run(
        result.world,
        result.grid,
        result.t_s,
        result.pose_true,
        result.pose_est,
        result.cov,
        result.error_m,
        out / "run.png",
        title=f"{result.world.name}: {result.outcome}, "
        f"APE rmse {summary.ape_rmse_m:.3f} m over {result.distance_m:.1f} m",
        actors=result.actors,
    )
    if page:
        write_run_page(out, result.grid)
    return out


def _write_steps(result: RunResult, path: Path) -> None:
    """One row per step; repr gives the shortest text that reads back to the same float."""
    cov = result.cov
    columns = [
        result.t_s[:, None],
        result.pose_true,
        result.pose_est,
        np.stack([cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1], cov[:, 2, 2]], axis=-1),
    ]
    rows = np.concatenate(columns, axis=1).tolist()
    lines = [",".join(STEPS_COLUMNS)] + [
        ",".join([*map(repr, row), str(n), repr(e), repr(c)])
        for row, n, e, c in zip(
            rows,
            result.n_particles.tolist(),
            result.error_m.tolist(),
            result.coral_p_aligned.tolist(),
            strict=True,
        )
    ]
    path.write_text("\n".join(lines) + "\n")
