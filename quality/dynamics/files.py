"""Maps of dynamics in files: CLiFF CSV and XML (the Örebro group's tools), and our NPZ.

- **CLiFF CSV** (test-bai-cpu/CLiFF-LHMP ``utils.read_cliff_map_data``): no header, one row
  per mixture component, ``x, y, motion_angle, velocity, cov1, cov2, cov3, cov4, weight,
  motion_ratio, observation_ratio``; ``(x, y)`` the location (a cell centre here),
  ``motion_angle`` in ``[0, 2 pi)``, ``cov1..cov4`` the (heading, speed) covariance row by
  row. We write every number with Python's shortest round-trip form, so a map written and
  read back has the same float64 values, and a file read and written again the same
  numbers. A CSV names no grid: the reader infers it from the locations (the smallest
  spacing between them; their lattice), or takes ``origin_xy``, ``resolution_m`` and
  ``shape`` to place them on a known one. It holds no counts: a map read from it has
  passages and person-seconds NaN (intensity unknown) and, as observation time, the
  observation ratio at listed locations and 0 elsewhere.
- **CLiFF XML** (tkucner/CLiFF-map-matlab ``SaveXML``; ksatyaki/mod_path_planning's maps):
  ``<map><parameters>`` with ``x_min x_max y_min y_max step radious wind``, then
  ``<locations>`` of ``<location>`` with ``<id>``, optional ``<p>`` (motion ratio) and
  ``<q>`` (observation ratio), ``<pose><x/><y/></pose>`` and one ``<distribution>`` per
  component: ``<P>`` weight, ``<M><th/><r/></M>``, ``<Cov><e_11/><e_12/><e_21/><e_22/>``.
  Locations are the grid points ``x_min + i step``; read only (the group's tools read CSV).
- **NPZ**: every array of :class:`~quality.dynamics.mod.MapOfDynamics`, exactly.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from quality.dynamics.mod import MapOfDynamics
from worlds.errors import InputError

CSV_COLUMNS = (
    "x",
    "y",
    "motion_angle",
    "velocity",
    "cov1",
    "cov2",
    "cov3",
    "cov4",
    "weight",
    "motion_ratio",
    "observation_ratio",
)
# Locations off the inferred lattice by more than this share of the spacing are refused.
LATTICE_TOLERANCE = 1e-6
TWO_PI = 2.0 * math.pi


def csv_rows(mod: MapOfDynamics) -> NDArray[np.float64]:
    """``(R, 11)`` CLiFF CSV rows of a map: components with weight > 0, x-major order."""
    iy, ix, k = np.nonzero(mod.weights > 0.0)
    order = np.lexsort((k, iy, ix))
    iy, ix, k = iy[order], ix[order], k[order]
    centres = mod.centres()[iy, ix]
    return np.column_stack(
        [
            centres,
            mod.means[iy, ix, k],
            mod.covs[iy, ix, k].reshape(-1, 4),
            mod.weights[iy, ix, k],
            mod.motion_ratio[iy, ix],
            mod.observation_ratio[iy, ix],
        ]
    )


def write_cliff_csv(path: str | Path, mod: MapOfDynamics) -> Path:
    """Write a map as a CLiFF CSV (no header); returns the path."""
    out = Path(path)
    rows = csv_rows(mod)
    out.write_text("".join(",".join(repr(float(v)) for v in row) + "\n" for row in rows))
    return out


def read_cliff_csv(
    path: str | Path,
    *,
    origin_xy: tuple[float, float] | None = None,
    resolution_m: float | None = None,
    shape: tuple[int, int] | None = None,
) -> MapOfDynamics:
    """Read a CLiFF CSV into a map (see the module docstring for what it cannot hold).

    Args:
        path: The file.
        origin_xy, resolution_m, shape: The grid to place the locations on (all three), or
            ``None`` to infer it from the locations.

    Raises:
        InputError: Naming the file and the column: a header, rows that are not 11
            numbers, non-finite values, locations off the lattice or outside the grid.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError("no such file", source=path, hint="give a CLiFF CSV map")
    try:
        table = np.loadtxt(path, delimiter=",", ndmin=2)
    except ValueError as exc:
        table, problem = None, str(exc)
    if table is None or table.shape[1] != len(CSV_COLUMNS):
        lines = [line for line in path.read_text().splitlines() if line.strip()]
        width = sorted({len(line.split(",")) for line in lines})
        if width == [len(CSV_COLUMNS)] and table is None:
            raise InputError(
                f"not a number ({problem})",
                source=path,
                field="x",
                hint=f"CLiFF CSVs have no header; columns {', '.join(CSV_COLUMNS)}",
            )
        raise InputError(
            f"rows must have {len(CSV_COLUMNS)} columns, got {width}",
            source=path,
            field="columns",
            hint=f"columns {', '.join(CSV_COLUMNS)}",
        )
    bad = ~np.isfinite(table)
    if bad.any():
        raise InputError(
            "is not finite", source=path, field=CSV_COLUMNS[int(np.nonzero(bad)[1][0])]
        )
    loc = table[:, :2]
    if origin_xy is None or resolution_m is None or shape is None:
        origin, res, grid_shape = _infer_grid(path, loc)
    else:
        origin, res, grid_shape = np.asarray(origin_xy, float), float(resolution_m), shape
    cells = _lattice_cells(path, loc, origin, res, grid_shape)
    components = table[:, 2:4], table[:, 4:8].reshape(-1, 2, 2), table[:, 8]
    return _assemble(cells, components, table[:, 9], table[:, 10], origin, res, grid_shape)


def read_cliff_xml(path: str | Path) -> MapOfDynamics:
    """Read a CLiFF XML map (see the module docstring).

    Raises:
        InputError: Naming the file and the element: not XML, missing parameters,
            locations outside the grid, non-numbers.
    """
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise InputError(f"cannot read as XML: {exc}", source=path) from None
    params = root.find("parameters")
    if params is None:
        raise InputError("missing element", source=path, field="parameters")
    x_min, x_max, y_min, y_max, step = (
        _number(path, params, name) for name in ("x_min", "x_max", "y_min", "y_max", "step")
    )
    if not step > 0.0 or x_max < x_min or y_max < y_min:
        raise InputError(
            f"grid x {x_min}..{x_max}, y {y_min}..{y_max}, step {step} is empty",
            source=path,
            field="parameters",
        )
    shape = (round((y_max - y_min) / step) + 1, round((x_max - x_min) / step) + 1)
    origin = np.array([x_min - step / 2.0, y_min - step / 2.0])
    loc, means, covs, weights, p, q = [], [], [], [], [], []
    for i, location in enumerate(root.iter("location")):
        where = f"locations.{i}"
        pose = location.find("pose")
        if pose is None:
            raise InputError("missing element", source=path, field=f"{where}.pose")
        xy = (_number(path, pose, "x", where), _number(path, pose, "y", where))
        p_i = _number(path, location, "p", where, default=1.0)
        q_i = _number(path, location, "q", where, default=1.0)
        for dist in location.findall("distribution"):
            m, c = dist.find("M"), dist.find("Cov")
            if m is None or c is None:
                raise InputError("missing M or Cov", source=path, field=f"{where}.distribution")
            loc.append(xy)
            means.append((_number(path, m, "th", where) % TWO_PI, _number(path, m, "r", where)))
            covs.append([_number(path, c, e, where) for e in ("e_11", "e_12", "e_21", "e_22")])
            weights.append(_number(path, dist, "P", where))
            p.append(p_i)
            q.append(q_i)
    loc_a = np.array(loc, dtype=float).reshape(-1, 2)
    cells = _lattice_cells(path, loc_a, origin, step, shape)
    components = (
        np.array(means, float).reshape(-1, 2),
        np.array(covs, float).reshape(-1, 2, 2),
        np.array(weights, float),
    )
    return _assemble(cells, components, np.array(p, float), np.array(q, float), origin, step, shape)


def save_npz(path: str | Path, mod: MapOfDynamics) -> Path:
    """Every array of the map, uncompressed; :func:`load_npz` reads it back exactly."""
    out = Path(path)
    fields = {f: getattr(mod, f) for f in mod.__dataclass_fields__}
    fields["resolution_m"] = np.float64(mod.resolution_m)
    with out.open("wb") as f:
        np.savez(f, **fields)
    return out


def load_npz(path: str | Path) -> MapOfDynamics:
    """A map saved by :func:`save_npz`; InputError naming the file and a missing array."""
    path = Path(path)
    try:
        data = np.load(path)
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read as NPZ: {exc}", source=path) from None
    with data:
        missing = [f for f in MapOfDynamics.__dataclass_fields__ if f not in data.files]
        if missing:
            raise InputError("missing array", source=path, field=missing[0])
        values = {f: data[f] for f in MapOfDynamics.__dataclass_fields__}
    values["resolution_m"] = float(values["resolution_m"])
    try:
        return MapOfDynamics(**values)
    except InputError as exc:
        raise exc.within(path) from None


def _number(path, element, name, where="parameters", default=None) -> float:
    child = element.find(name)
    if child is None or child.text is None:
        if default is not None:
            return default
        raise InputError("missing element", source=path, field=f"{where}.{name}")
    try:
        value = float(child.text)
    except ValueError:
        raise InputError(
            f"not a number: {child.text!r}", source=path, field=f"{where}.{name}"
        ) from None
    if not math.isfinite(value):
        raise InputError("is not finite", source=path, field=f"{where}.{name}")
    return value


def _infer_grid(path: Path, loc: NDArray) -> tuple[NDArray, float, tuple[int, int]]:
    """The lattice of the locations: spacing, origin (a half spacing below the lowest)."""
    if loc.shape[0] == 0:
        raise InputError("has no rows", source=path, field="x")
    gaps = np.concatenate([np.diff(np.unique(loc[:, 0])), np.diff(np.unique(loc[:, 1]))])
    gaps = gaps[gaps > 0.0]
    # Spacings of written decimals differ in the last bits: 12 significant digits.
    res = float(f"{gaps.min():.12g}") if gaps.size else 1.0
    low = loc.min(axis=0)
    span = np.round((loc.max(axis=0) - low) / res).astype(int) + 1
    return low - res / 2.0, res, (int(span[1]), int(span[0]))


def _lattice_cells(path, loc, origin, res, shape) -> NDArray[np.int64]:
    """``(R, 2)`` cells ``(iy, ix)`` of locations at cell centres; InputError off or outside."""
    f = (loc - origin) / res - 0.5
    idx = np.round(f).astype(np.int64)
    tolerance = LATTICE_TOLERANCE * max(1.0, float(np.abs(f).max(initial=0.0)))
    off = (np.abs(f - idx) > tolerance).any(axis=1)
    h, w = shape
    out = (idx[:, 0] < 0) | (idx[:, 0] >= w) | (idx[:, 1] < 0) | (idx[:, 1] >= h)
    for mask, problem in ((off, "lies off the grid's cell centres"), (out, "lies outside")):
        if mask.any():
            i = int(np.flatnonzero(mask)[0])
            raise InputError(
                f"location ({loc[i, 0]:g}, {loc[i, 1]:g}) {problem}",
                source=path,
                field="x",
                hint="give the grid the map was built on (origin, resolution, shape)",
            )
    return idx[:, ::-1]


def _assemble(cells, components, p, q, origin, res, shape) -> MapOfDynamics:
    """A map from component rows at cells, in row order within each cell."""
    means, covs, weights = components
    h, w = shape
    flat = cells[:, 0] * w + cells[:, 1]
    order = np.argsort(flat, kind="stable")
    flat_sorted = flat[order]
    first = np.searchsorted(flat_sorted, flat_sorted, side="left")
    slot = np.empty_like(flat)
    slot[order] = np.arange(flat.size) - first
    k = int(slot.max()) + 1 if slot.size else 1
    iy, ix = cells[:, 0], cells[:, 1]
    w_arr = np.zeros((h, w, k))
    m_arr = np.zeros((h, w, k, 2))
    c_arr = np.zeros((h, w, k, 2, 2))
    w_arr[iy, ix, slot] = weights
    m_arr[iy, ix, slot] = means
    c_arr[iy, ix, slot] = covs
    motion = np.zeros((h, w))
    observed = np.zeros((h, w))
    motion[iy, ix] = p
    observed[iy, ix] = q
    nan = np.full((h, w), np.nan)
    return MapOfDynamics(
        origin_xy=np.asarray(origin, float),
        resolution_m=float(res),
        observation_time_s=observed,
        passages=nan,
        person_seconds=nan,
        weights=w_arr,
        means=m_arr,
        covs=c_arr,
        motion_ratio=motion,
        observation_ratio=observed,
    )


def read_map(path: str | Path) -> MapOfDynamics:
    """A map of dynamics from any of its files, by suffix: ``.csv`` (CLiFF CSV), ``.xml``
    (CLiFF XML) or ``.npz`` (ours).

    Raises:
        InputError: A missing file or another suffix (field ``dynamics_map``).
    """
    file = Path(path)
    readers = {".csv": read_cliff_csv, ".xml": read_cliff_xml, ".npz": load_npz}
    reader = readers.get(file.suffix.lower())
    if reader is None or not file.is_file():
        raise InputError(
            f"no map of dynamics at {file}" if reader else f"{file}: not a map of dynamics",
            field="dynamics_map",
            hint="a CLiFF .csv or .xml, or the .npz that testbed dynamics-map writes",
        )
    return reader(file)
