"""A map of dynamics: per cell, how many people pass and which way they go.

:func:`build_map` turns tracks (times, ids, positions) into a :class:`MapOfDynamics` on an
axis-aligned grid of ``resolution_m`` cells:

- **Observation time** per cell (s): how long the cell was watched. For a trajectory file
  that is the file's time span over every cell of the grid (the camera saw the scene);
  a robot or a simulator passes its own ``observation_time_s``. Cells never watched are
  *unknown* (intensity NaN), unlike cells watched and found empty (intensity 0).
- **Intensity** (people per m² per second): passages through the cell (a person's entry
  into it; a person standing still counts once) per cell area per second watched.
  **Density** (people per m²): person-seconds in the cell per cell area per second watched,
  the mean number of people standing on a square metre there.
- **Flow**: a CLiFF-style semi-wrapped Gaussian mixture over (heading, speed) per cell
  (:mod:`quality.dynamics.flow`), fitted on the moving samples (speed at least
  :data:`MOVING_SPEED_MPS`), with CLiFF's two trusts: ``motion_ratio`` (the share of the
  watched time someone moved through the cell) and ``observation_ratio`` (the cell's
  watched time over the longest watched time of the map).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from quality.dynamics.flow import TWO_PI, fit_mixture
from quality.dynamics.samples import motion_samples
from worlds.errors import InputError
from worlds.records import frozen_array

# Slower than this a person is standing, not flowing (m/s): below a slow stroll, above
# the jitter of annotated positions.
MOVING_SPEED_MPS = 0.1
# A cell needs this many seconds of moving people before a mixture is fitted to it
# (CLiFF asks for at least three samples; at UCY's 2.5 Hz that is 1.2 s).
MIN_MOVING_S = 1.2
# Pieces of a segment are at most this share of a cell, so no crossed cell is skipped.
STEP_PER_CELL = 0.25
# Rows further apart than this many sampling periods are not joined (a lost track).
MAX_GAP_STEPS = 2.5
# Components per cell, at most (a crossing of two two-way aisles has four flows).
MAX_COMPONENTS = 4


@dataclass(frozen=True, eq=False)
class MapOfDynamics:
    """Intensity and flow per cell of an axis-aligned grid; arrays read-only.

    Cell ``(iy, ix)`` covers ``[x0 + ix r, x0 + (ix + 1) r) x [y0 + iy r, ...)`` with
    ``(x0, y0) = origin_xy`` and ``r = resolution_m``; its *location* (the point a CLiFF
    file names) is its centre.

    Args:
        origin_xy: ``(2,)`` world position of the grid's lower-left corner (m).
        resolution_m: Cell side (m).
        observation_time_s: ``(H, W)`` seconds each cell was watched (0: unknown).
        passages: ``(H, W)`` people entering each cell.
        person_seconds: ``(H, W)`` time people spent in each cell (s).
        weights: ``(H, W, K)`` mixture weights (rows sum to 1, or 0 without a flow).
        means: ``(H, W, K, 2)`` component means ``(heading rad in [0, 2 pi) as CLiFF's
            files have it, speed m/s)``.
        covs: ``(H, W, K, 2, 2)`` component covariances over (heading, speed).
        motion_ratio: ``(H, W)`` CLiFF's trust in the motion pattern, in ``[0, 1]``.
        observation_ratio: ``(H, W)`` CLiFF's trust in the observation, in ``[0, 1]``.
    """

    origin_xy: NDArray[np.float64]
    resolution_m: float
    observation_time_s: NDArray[np.float64]
    passages: NDArray[np.float64]
    person_seconds: NDArray[np.float64]
    weights: NDArray[np.float64]
    means: NDArray[np.float64]
    covs: NDArray[np.float64]
    motion_ratio: NDArray[np.float64]
    observation_ratio: NDArray[np.float64]

    def __post_init__(self) -> None:
        for f in self.__dataclass_fields__:
            if f != "resolution_m":
                object.__setattr__(self, f, frozen_array(getattr(self, f)))
        h, w = self.observation_time_s.shape
        k = self.weights.shape[-1]
        shapes = {
            "passages": (h, w),
            "person_seconds": (h, w),
            "weights": (h, w, k),
            "means": (h, w, k, 2),
            "covs": (h, w, k, 2, 2),
            "motion_ratio": (h, w),
            "observation_ratio": (h, w),
        }
        for name, shape in shapes.items():
            if getattr(self, name).shape != shape:
                raise InputError(
                    f"has shape {getattr(self, name).shape}, expected {shape}", field=name
                )
        if not (np.isfinite(self.resolution_m) and self.resolution_m > 0.0):
            raise InputError(f"must be positive, got {self.resolution_m!r}", field="resolution_m")

    @property
    def shape(self) -> tuple[int, int]:
        return self.observation_time_s.shape  # type: ignore[return-value]

    @property
    def extent_xy(self) -> tuple[float, float, float, float]:
        """``(x_min, y_min, x_max, y_max)`` of the grid (m)."""
        h, w = self.shape
        x0, y0 = self.origin_xy
        return float(x0), float(y0), x0 + w * self.resolution_m, y0 + h * self.resolution_m

    @property
    def known(self) -> NDArray[np.bool_]:
        """``(H, W)`` cells that were watched at all."""
        return self.observation_time_s > 0.0

    @property
    def intensity(self) -> NDArray[np.float64]:
        """``(H, W)`` passages per m² per second watched; NaN where unknown."""
        with np.errstate(invalid="ignore", divide="ignore"):
            rate = self.passages / (self.resolution_m**2 * self.observation_time_s)
        return np.where(self.known, rate, np.nan)

    @property
    def density(self) -> NDArray[np.float64]:
        """``(H, W)`` mean people per m² while watched; NaN where unknown."""
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = self.person_seconds / (self.resolution_m**2 * self.observation_time_s)
        return np.where(self.known, mean, np.nan)

    def centres(self) -> NDArray[np.float64]:
        """``(H, W, 2)`` world positions of the cell centres (the CLiFF locations)."""
        h, w = self.shape
        iy, ix = np.mgrid[0:h, 0:w]
        return self.origin_xy + (np.stack([ix, iy], -1) + 0.5) * self.resolution_m

    def cells_of(self, points_xy: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
        """``(..., 2)`` cell indices ``(iy, ix)`` of world points and whether they are inside."""
        p = (np.asarray(points_xy, dtype=float) - self.origin_xy) / self.resolution_m
        ix, iy = np.floor(p[..., 0]).astype(np.int64), np.floor(p[..., 1]).astype(np.int64)
        h, w = self.shape
        inside = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
        return np.stack([np.clip(iy, 0, h - 1), np.clip(ix, 0, w - 1)], -1), inside

    def upstream_terms(self) -> NDArray[np.float64]:
        """``(3, H, W)``: ``sum_k pi_k``, ``sum_k pi_k cos theta_k``, ``sum_k pi_k sin theta_k``.

        The upstream cost of moving at heading ``alpha`` is then
        ``sum_k pi_k (1 - cos(theta_k - alpha)) = m - c cos(alpha) - s sin(alpha)``.
        """
        theta = self.means[..., 0]
        return np.stack(
            [
                self.weights.sum(-1),
                (self.weights * np.cos(theta)).sum(-1),
                (self.weights * np.sin(theta)).sum(-1),
            ]
        )


def build_map(
    t_s: ArrayLike,
    ids: ArrayLike,
    xy_m: ArrayLike,
    *,
    resolution_m: float = 1.0,
    extent_xy: tuple[float, float, float, float] | None = None,
    observation_time_s: ArrayLike | None = None,
    max_components: int = MAX_COMPONENTS,
) -> MapOfDynamics:
    """Build a map of dynamics from tracks.

    Args:
        t_s: ``(N,)`` times (s).
        ids: ``(N,)`` person ids.
        xy_m: ``(N, 2)`` positions (m).
        resolution_m: Cell side (m); CLiFF maps use 0.5 to 1 m.
        extent_xy: ``(x_min, y_min, x_max, y_max)`` of the grid (m); default the tracks'
            bounding box grown to whole cells. Samples outside are dropped.
        observation_time_s: ``(H, W)`` seconds each cell was watched, or one number for
            every cell; default the tracks' time span everywhere.
        max_components: Most mixture components per cell.

    Raises:
        InputError: No rows, a bad resolution or extent, or an observation-time array of
            the wrong shape or with negative cells.
    """
    if not (np.isfinite(resolution_m) and resolution_m > 0.0):
        raise InputError(
            f"must be a positive cell size (m), got {resolution_m!r}", field="resolution_m"
        )
    t = np.asarray(t_s, dtype=float).reshape(-1)
    xy = np.asarray(xy_m, dtype=float).reshape(-1, 2)
    if t.size < 2:
        raise InputError(f"need at least two rows, got {t.size}", field="tracks")
    step = _sampling_period(t, np.asarray(ids).reshape(-1))
    samples = motion_samples(t, ids, xy, STEP_PER_CELL * resolution_m, MAX_GAP_STEPS * step)
    origin, shape = _grid(xy, resolution_m, extent_xy)
    h, w = shape
    if observation_time_s is None:
        watched = np.full(shape, float(samples.span_s[1] - samples.span_s[0]))
    else:
        watched = np.array(observation_time_s, dtype=float)
        if watched.ndim == 0:
            watched = np.full(shape, float(watched))
        if watched.shape != shape or not (np.isfinite(watched).all() and (watched >= 0).all()):
            raise InputError(
                f"must be a finite (H, W) = {shape} array >= 0 (s), got shape {watched.shape}",
                field="observation_time_s",
            )
    ixy = np.floor((samples.xy_m - origin) / resolution_m).astype(np.int64)
    inside = (ixy[:, 0] >= 0) & (ixy[:, 0] < w) & (ixy[:, 1] >= 0) & (ixy[:, 1] < h)
    cell = np.where(inside, ixy[:, 1] * w + ixy[:, 0], -1)
    # A passage starts where a track's sample lies in another cell than its previous one.
    new = np.ones(len(samples), dtype=bool)
    new[1:] = (cell[1:] != cell[:-1]) | (samples.track[1:] != samples.track[:-1])
    n = h * w
    keep = cell >= 0
    passages = np.bincount(cell[new & keep], minlength=n).astype(float).reshape(shape)
    person_s = np.bincount(cell[keep], samples.dt_s[keep], n).reshape(shape)
    moving = keep & (samples.speed_mps >= MOVING_SPEED_MPS)
    moving_s = np.bincount(cell[moving], samples.dt_s[moving], n)
    motion_ratio = _motion_ratio(samples.t_s[moving], cell[moving], step, n)
    with np.errstate(invalid="ignore", divide="ignore"):
        motion_ratio = np.where(watched.reshape(-1) > 0, motion_ratio / watched.reshape(-1), 0.0)
    fitted = moving & (moving_s[np.maximum(cell, 0)] >= MIN_MOVING_S)
    pi, mean, cov = fit_mixture(
        cell[fitted],
        samples.heading_rad[fitted],
        samples.speed_mps[fitted],
        samples.dt_s[fitted],
        n,
        max_components,
    )
    mean[..., 0] = np.where(pi > 0.0, np.mod(mean[..., 0], TWO_PI), 0.0)
    longest = watched.max()
    return MapOfDynamics(
        origin_xy=origin,
        resolution_m=float(resolution_m),
        observation_time_s=watched,
        passages=passages,
        person_seconds=person_s,
        weights=pi.reshape(h, w, -1),
        means=mean.reshape(h, w, -1, 2),
        covs=cov.reshape(h, w, -1, 2, 2),
        motion_ratio=np.clip(motion_ratio, 0.0, 1.0).reshape(shape),
        observation_ratio=watched / longest if longest > 0 else np.zeros(shape),
    )


def _sampling_period(t: NDArray, ids: NDArray) -> float:
    """Median time between a person's consecutive rows (s); 1 s for single-row tracks."""
    order = np.lexsort((t, ids))
    same = ids[order][1:] == ids[order][:-1]
    gaps = np.diff(t[order])[same]
    gaps = gaps[gaps > 0]
    return float(np.median(gaps)) if gaps.size else 1.0


def _grid(xy: NDArray, res: float, extent: tuple | None) -> tuple[NDArray, tuple[int, int]]:
    if extent is None:
        lo = np.floor(xy.min(axis=0) / res) * res
        hi = (np.floor(xy.max(axis=0) / res) + 1.0) * res
    else:
        e = np.asarray(extent, dtype=float).reshape(-1)
        if e.size != 4 or not np.isfinite(e).all() or e[2] <= e[0] or e[3] <= e[1]:
            raise InputError(
                f"must be (x_min, y_min, x_max, y_max) with max > min, got {extent!r}",
                field="extent_xy",
            )
        lo, hi = e[:2], e[2:]
    shape = np.maximum(np.ceil((hi - lo) / res - 1e-9), 1).astype(int)
    return lo, (int(shape[1]), int(shape[0]))


def _motion_ratio(t: NDArray, cell: NDArray, slot_s: float, n: int) -> NDArray:
    """``(n,)`` seconds during which at least one person moved in each cell.

    Time is cut into slots of the sampling period; a slot counts once per cell however
    many people moved there in it.
    """
    if t.size == 0:
        return np.zeros(n)
    slot = np.floor(t / slot_s).astype(np.int64)
    pairs = np.unique(np.stack([cell, slot - slot.min()], 1), axis=0)
    return np.bincount(pairs[:, 0], minlength=n) * slot_s
