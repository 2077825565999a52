"""Building blocks of the world generators: sizes, parameter checks, boxes, clutter.

Constants carry their units and the reason for their value. Coordinates are rounded to
:data:`COORD_DECIMALS` decimals as they are made (:func:`round_coord`), so the shipped YAML
files read ``1.570796`` rather than ``1.5707963267948966`` and a saved and reloaded world
equals the generated one.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, ValidationError

from worlds.distances import box_distance, segment_distance
from worlds.errors import InputError
from worlds.se2 import Pose2, wrap_angle
from worlds.world import Box

# --- constants ---------------------------------------------------------------------------

# Waypoints and route segments keep this far from every obstacle (m): the robot's radius
# (worlds.robot.RobotSpec, 0.25 m) plus 0.35 m for path following and localisation error.
MIN_CLEARANCE_M = 0.6
# Aisles, corridors, passages and doors are at least this wide (m), so a robot on their
# centre line has MIN_CLEARANCE_M on both sides.
MIN_PASSAGE_WIDTH_M = 2.0 * MIN_CLEARANCE_M
# Thickness of the outer walls, drawn inside the bounds (m).
WALL_THICKNESS_M = 0.2
# Waypoints at the ends of an aisle or corridor stand this far outside its mouth (m).
MOUTH_OFFSET_M = 1.0
# Open areas at the ends of aisles must hold the mouth waypoints with MIN_CLEARANCE_M (m).
MIN_END_AREA_M = 2.0 * MOUTH_OFFSET_M
# Rooms at corridor ends must hold a mouth waypoint and a room waypoint (m).
MIN_ROOM_LENGTH_M = 3.0
# Wall left between parallel corridors and between side passages (m).
MIN_INNER_WALL_M = 0.2
# Larger worlds make rasterised maps and ray casting slow; nothing we run needs them (m).
MAX_WORLD_SIDE_M = 200.0
# Clutter keeps this far from every route segment (m): routes stay open with room to spare.
LANE_CLEARANCE_M = 1.0
# Clutter keeps this far from walls, shelves and other clutter (m), so boxes never overlap.
STRUCTURE_GAP_M = 0.2
ITEM_GAP_M = 0.3
# Spacing of the candidate spots clutter is drawn from (m); finer only costs time.
CANDIDATE_PITCH_M = 0.1
# A EUR pallet, length x width (m).
PALLET_SIZE_M = (1.2, 0.8)
# Side lengths of loose clutter in the warehouse and of boxes in rooms (m).
CLUTTER_SIZE_RANGE_M = (0.3, 0.8)
ROOM_BOX_SIZE_RANGE_M = (0.5, 1.5)
# Coordinates are generated on a 1e-6 m / 1e-6 rad grid: readable files, exact round
# trips even through a writer that rounds to six decimals. Random sizes use whole cm.
COORD_DECIMALS = 6
SIZE_DECIMALS = 2
# Rounding to that grid can shave this much off a clearance (m); checks allow for it.
CLEARANCE_TOLERANCE_M = 1e-5

EAST, NORTH, WEST, SOUTH = 0.0, np.pi / 2.0, np.pi, -np.pi / 2.0


# --- parameters ----------------------------------------------------------------------------


class GeneratorParams(BaseModel):
    # Strict: ints are accepted for floats, but bools, strings and 6.0 for an int are not.
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


P = TypeVar("P", bound=GeneratorParams)


def resolve_params(model: type[P], generator: str, params: dict[str, Any]) -> P:
    """Validate keyword parameters, naming the bad one as ``<generator>.<parameter>``."""
    plain = {k: v.item() if isinstance(v, np.generic) else v for k, v in params.items()}
    try:
        return model(**plain)
    except ValidationError as exc:
        err = exc.errors()[0]
        key = ".".join(str(part) for part in err["loc"])
        hint: str | None = None
        if err["type"] == "extra_forbidden":
            hint = f"known parameters: {', '.join(model.model_fields)}"
        elif key in model.model_fields:
            hint = f"default: {model.model_fields[key].default!r}"
        raise InputError(
            f"{err['msg']} (got {err.get('input')!r})"[:300],
            field=f"{generator}.{key}",
            hint=hint,
        ) from None


# --- building blocks -----------------------------------------------------------------------


def round_coord(value: float) -> float:
    """Round a coordinate to the COORD_DECIMALS grid."""
    return round(float(value), COORD_DECIMALS)


def round_yaw(yaw: float) -> float:
    """Round an angle to the grid, staying inside (-pi, pi] so loading keeps it as is."""
    step = 10.0**-COORD_DECIMALS
    q = round_coord(wrap_angle(yaw))
    if q > np.pi:
        q = round_coord(q - step)
    elif q <= -np.pi:
        q = round_coord(q + step)
    return q


def make_pose(x: float, y: float, yaw: float) -> Pose2:
    return Pose2(round_coord(x), round_coord(y), round_yaw(yaw))


def rect(x0: float, y0: float, x1: float, y1: float, kind: str) -> Box:
    """An axis-aligned box from its extents (m)."""
    return Box(
        round_coord((x0 + x1) / 2.0),
        round_coord((y0 + y1) / 2.0),
        0.0,
        round_coord(x1 - x0),
        round_coord(y1 - y0),
        kind,
    )


def outer_walls(width: float, height: float) -> list[Box]:
    """Four walls of WALL_THICKNESS_M just inside the bounds ``[0, width] x [0, height]``."""
    t = WALL_THICKNESS_M
    return [
        rect(0.0, 0.0, width, t, "wall"),
        rect(0.0, height - t, width, height, "wall"),
        rect(0.0, t, t, height - t, "wall"),
        rect(width - t, t, width, height - t, "wall"),
    ]


def check_side(size_m: float, field: str) -> None:
    if size_m > MAX_WORLD_SIDE_M:
        raise InputError(
            f"the world would be {size_m:.1f} m across, more than {MAX_WORLD_SIDE_M:g} m",
            field=field,
            hint="use fewer or smaller aisles, corridors or open areas",
        )


def route_segments(
    waypoints: dict[str, Pose2], routes: dict[str, tuple[str, ...]]
) -> NDArray[np.float64]:
    """All consecutive-waypoint segments of all routes, ``(S, 2, 2)`` (m)."""
    segments = [
        [[waypoints[a].x, waypoints[a].y], [waypoints[b].x, waypoints[b].y]]
        for names in routes.values()
        for a, b in itertools.pairwise(names)
    ]
    return np.array(segments, dtype=float).reshape(-1, 2, 2)


def candidates(regions: Sequence[tuple[float, float, float, float]]) -> NDArray[np.float64]:
    """Candidate spots on a CANDIDATE_PITCH_M lattice over rectangles, ``(M, 2)`` (m)."""
    spots = []
    for x0, y0, x1, y1 in regions:
        xs = np.arange(x0 + CANDIDATE_PITCH_M / 2.0, x1, CANDIDATE_PITCH_M)
        ys = np.arange(y0 + CANDIDATE_PITCH_M / 2.0, y1, CANDIDATE_PITCH_M)
        gx, gy = np.meshgrid(xs, ys)
        spots.append(np.column_stack([gx.ravel(), gy.ravel()]))
    return np.concatenate(spots) if spots else np.zeros((0, 2))


def scatter(
    rng: np.random.Generator,
    sizes_m: NDArray[np.float64],
    kind: str,
    regions: Sequence[tuple[float, float, float, float]],
    structures: Sequence[Box],
    lanes: NDArray[np.float64],
    field: str,
) -> list[Box]:
    """Place boxes at random spots where they block nothing.

    Each box's circumscribed circle keeps STRUCTURE_GAP_M from the structures,
    LANE_CLEARANCE_M from the lanes and ITEM_GAP_M from the boxes placed before it.
    Boxes are placed one at a time (there are a handful), each drawn uniformly from the
    candidate spots still free for it; yaws are uniform.

    Args:
        rng: The generator's random source.
        sizes_m: ``(N, 2)`` length and width of each box (m).
        kind: Obstacle kind of the boxes.
        regions: ``(x0, y0, x1, y1)`` rectangles the box centres are drawn from (m).
        structures: Boxes already in the world.
        lanes: ``(S, 2, 2)`` segments to keep clear (m).
        field: The parameter to blame when the boxes do not fit.

    Returns:
        The new boxes.
    """
    if len(sizes_m) == 0:
        return []
    radii = np.hypot(sizes_m[:, 0], sizes_m[:, 1]) / 2.0
    spots = candidates(regions)
    rows = np.stack([b.as_row() for b in structures])
    free = box_distance(rows, spots).min(axis=0) - STRUCTURE_GAP_M
    # Drop spots no box fits at before the (costlier) lane distances.
    keep = free >= radii.min()
    spots, free = spots[keep], free[keep]
    if len(lanes):
        free = np.minimum(free, segment_distance(lanes, spots).min(axis=0) - LANE_CLEARANCE_M)
    free_item = np.full(len(spots), np.inf)
    centres = np.zeros((len(sizes_m), 2))
    for i, r in enumerate(radii):
        ok = np.flatnonzero((free >= r) & (free_item >= r + ITEM_GAP_M))
        if ok.size == 0:
            raise InputError(
                f"no free spot left for {kind} {i + 1} of {len(sizes_m)}",
                field=field,
                hint="ask for fewer, or make the open areas larger",
            )
        centres[i] = spots[ok[rng.integers(ok.size)]]
        gap = np.hypot(spots[:, 0] - centres[i, 0], spots[:, 1] - centres[i, 1]) - r
        free_item = np.minimum(free_item, gap)
    yaws = rng.uniform(0.0, np.pi, len(sizes_m))
    return [
        Box(
            round_coord(x),
            round_coord(y),
            round_yaw(yaw),
            round_coord(length),
            round_coord(width),
            kind,
        )
        for (x, y), yaw, (length, width) in zip(centres, yaws, sizes_m, strict=True)
    ]


def random_sizes(
    rng: np.random.Generator, count: int, size_range_m: tuple[float, float]
) -> NDArray[np.float64]:
    """``(count, 2)`` side lengths drawn uniformly, in whole centimetres (m)."""
    return np.round(rng.uniform(*size_range_m, size=(count, 2)), SIZE_DECIMALS)
