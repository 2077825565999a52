"""Build a map of dynamics from trajectory files and write it: ``testbed dynamics-map``.

The same from the simulator: :func:`map_from_runs` builds the map from the actors logged
over closed-loop runs (:func:`actor_tracks`), every run a recording of the whole world.

``run()`` is four steps: read the files (:func:`testbed.io.trajectories.read_tracks`), put
them on one clock, build the map (:func:`quality.dynamics.mod.build_map`), write the CLiFF
CSV, the NPZ, the figure and ``summary.json``. Several files are several recordings of one
scene: each file's clock is shifted to start after the previous one ends (so no track
joins across files, and the slots of the motion ratio stay apart) and every cell counts as
watched for the sum of the files' spans.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from quality.dynamics.files import save_npz, write_cliff_csv
from quality.dynamics.flow import TWO_PI
from quality.dynamics.mod import MapOfDynamics, build_map
from testbed.io.trajectories import Tracks, read_tracks
from testbed.sim.records import ActorTracks
from worlds.records import write_json

OUTPUT_FILES = {
    "csv": "dynamics-cliff.csv",
    "npz": "dynamics.npz",
    "figure": "dynamics.png",
    "summary": "summary.json",
}
# Gap put between the clocks of consecutive files (s): longer than any track's gap.
FILE_GAP_S = 60.0
# Compass sectors of the flow summary, counter-clockwise from east.
SECTORS = ("E", "NE", "N", "NW", "W", "SW", "S", "SE")
# Cells listed in the summary, busiest first.
TOP_CELLS = 5


@dataclass(frozen=True)
class DynamicsMapSummary:
    """What ``summary.json`` holds.

    Args:
        inputs: The trajectory files.
        rows, people: Rows read and distinct people (over all files).
        observed_s: Seconds every cell counts as watched (the files' spans summed).
        resolution_m, shape, extent_xy: The grid: cell side (m), ``(H, W)``, and
            ``(x_min, y_min, x_max, y_max)`` (m).
        cells_visited: Cells someone passed through.
        cells_with_flow: Cells with a fitted mixture; ``components`` counts cells by how
            many components they hold (index = count).
        intensity_max, intensity_mean_visited: People per m² per second.
        flow_sectors: Share of the flow per compass sector of :data:`SECTORS`: the mixture
            weights times the cell's moving-people time, by component heading.
        busiest: The :data:`TOP_CELLS` cells of highest intensity: centre, intensity, and
            heading (deg, counter-clockwise from +x), speed and weight of their strongest
            component.
        seconds: Wall time of reading and building (s).
        outputs: The files written.
    """

    inputs: tuple[str, ...]
    rows: int
    people: int
    observed_s: float
    resolution_m: float
    shape: tuple[int, int]
    extent_xy: tuple[float, float, float, float]
    cells_visited: int
    cells_with_flow: int
    components: tuple[int, ...]
    intensity_max: float
    intensity_mean_visited: float
    flow_sectors: dict[str, float]
    busiest: tuple[dict[str, float], ...]
    seconds: float
    outputs: dict[str, str]


def run(
    paths: list[Path],
    out: Path,
    *,
    resolution_m: float = 1.0,
    columns: tuple[str, ...] | str | None = None,
    frame_period_s: float | None = None,
) -> DynamicsMapSummary:
    """Read trajectory files, build their map of dynamics and write it to ``out``.

    Args:
        paths: Trajectory files (:func:`~testbed.io.trajectories.read_tracks`).
        out: Folder to write :data:`OUTPUT_FILES` into.
        resolution_m: Cell side of the map (m).
        columns: A column map or layout name for every file (``None``: per file).
        frame_period_s: Seconds per frame for frame-numbered files (``None``: UCY's).

    Raises:
        InputError: From the reader (file and column) or the map builder (field).
    """
    t0 = time.perf_counter()
    extra = {} if frame_period_s is None else {"frame_period_s": frame_period_s}
    tracks = [read_tracks(p, columns, **extra) for p in paths]
    t, ids, xy, observed = _one_clock(tracks)
    mod = build_map(t, ids, xy, resolution_m=resolution_m, observation_time_s=observed)
    seconds = time.perf_counter() - t0
    out.mkdir(parents=True, exist_ok=True)
    files = {k: str(out / name) for k, name in OUTPUT_FILES.items()}
    write_cliff_csv(files["csv"], mod)
    save_npz(files["npz"], mod)
    from testbed.figures.dynamics import plot_dynamics  # matplotlib: only when writing

    names = ", ".join(p.name for p in paths)
    plot_dynamics(mod, files["figure"], f"map of dynamics: {names}", xy)
    people = len(np.unique(ids))
    inputs = tuple(str(p) for p in paths)
    summary = summarise(mod, inputs, len(t), people, observed, seconds, files)
    write_json(files["summary"], summary)
    return summary


def actor_tracks(t_s: np.ndarray, actors: ActorTracks) -> Tracks:
    """The people of a run as tracks: ``(T,)`` step times and the run's ``(T, P, 2)``
    positions, person ``p``'s id ``p``; steps where a person is absent are left out."""
    n_steps, n_people = actors.people_xy.shape[:2]
    xy = actors.people_xy.reshape(-1, 2)
    here = np.isfinite(xy).all(axis=1)
    t = np.repeat(np.asarray(t_s, dtype=float), n_people)
    ids = np.tile(np.arange(n_people), n_steps)
    return Tracks.from_arrays(t[here], ids[here], xy[here], source="actors")


def map_from_runs(
    runs: list[tuple[np.ndarray, ActorTracks]],
    resolution_m: float,
    extent_xy: tuple[float, float, float, float],
) -> MapOfDynamics:
    """A map of dynamics of the people of several runs (``(t_s, actors)`` each).

    The runs are put on one clock as the files of :func:`run` are (no track joins across
    runs) and the simulator saw every person all the time, so every cell counts as
    watched for the runs' summed duration. ``extent_xy`` is the world's
    ``(x_min, y_min, x_max, y_max)`` (m), so the map covers the robot's map.
    """
    t, ids, xy, observed = _one_clock([actor_tracks(t_s, a) for t_s, a in runs])
    return build_map(
        t, ids, xy, resolution_m=resolution_m, extent_xy=extent_xy, observation_time_s=observed
    )


def _one_clock(tracks: list[Tracks]) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """All rows on one clock with distinct ids; and the summed span (s)."""
    t, ids, xy = [], [], []
    start, next_id, observed = 0.0, 0, 0.0
    for tr in tracks:
        first, last = tr.span_s
        t.append(tr.t_s - first + start)
        _, local = np.unique(tr.ids, return_inverse=True)
        ids.append(local + next_id)
        xy.append(tr.xy_m)
        next_id += int(local.max(initial=-1)) + 1
        start += (last - first) + FILE_GAP_S
        observed += last - first
    return np.concatenate(t), np.concatenate(ids), np.concatenate(xy), observed


def summarise(
    mod: MapOfDynamics,
    inputs: tuple[str, ...],
    rows: int,
    people: int,
    observed_s: float,
    seconds: float,
    outputs: dict[str, str],
) -> DynamicsMapSummary:
    """The summary of a built map (see :class:`DynamicsMapSummary`)."""
    intensity = mod.intensity
    visited = mod.passages > 0
    n_comp = (mod.weights > 0).sum(-1)
    moving_s = mod.motion_ratio * mod.observation_time_s
    share = mod.weights * moving_s[..., None]
    sector = np.floor(np.mod(mod.means[..., 0] + TWO_PI / 16, TWO_PI) / (TWO_PI / 8)).astype(int)
    totals = np.bincount(sector[share > 0], share[share > 0], len(SECTORS))
    totals = totals / max(totals.sum(), 1e-300)
    order = np.argsort(-np.nan_to_num(intensity, nan=-1.0), axis=None)[:TOP_CELLS]
    centres = mod.centres()
    busiest = []
    for flat in order:  # five cells
        iy, ix = np.unravel_index(flat, mod.shape)
        top = {"x": centres[iy, ix, 0], "y": centres[iy, ix, 1], "intensity": intensity[iy, ix]}
        if mod.weights[iy, ix, 0] > 0:
            top |= {
                "heading_deg": float(np.degrees(mod.means[iy, ix, 0, 0])),
                "speed_mps": float(mod.means[iy, ix, 0, 1]),
                "weight": float(mod.weights[iy, ix, 0]),
            }
        busiest.append({k: float(v) for k, v in top.items()})
    return DynamicsMapSummary(
        inputs=inputs,
        rows=rows,
        people=people,
        observed_s=float(observed_s),
        resolution_m=mod.resolution_m,
        shape=mod.shape,
        extent_xy=mod.extent_xy,
        cells_visited=int(visited.sum()),
        cells_with_flow=int((n_comp > 0).sum()),
        components=tuple(int(c) for c in np.bincount(n_comp.reshape(-1))),
        intensity_max=float(np.nanmax(intensity)) if np.isfinite(intensity).any() else 0.0,
        intensity_mean_visited=float(intensity[visited].mean()) if visited.any() else 0.0,
        flow_sectors={s: float(v) for s, v in zip(SECTORS, totals, strict=True)},
        busiest=tuple(busiest),
        seconds=seconds,
        outputs=outputs,
    )
