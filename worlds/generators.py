"""World generators, looked up by name: a shelf warehouse and a corridor building.

Each generator is a pure function of its parameters that returns a validated
:class:`~worlds.world.World`. Randomness (clutter) comes only from
``np.random.default_rng(seed)``, so equal parameters give equal worlds, and the resolved
parameters are recorded in ``World.meta``::

    world = generate("warehouse", aisles=8, seed=3)
    again = generate(world.meta["generator"], **world.meta["params"])  # == world

Every generated world keeps its waypoints at least :data:`MIN_CLEARANCE_M` from any
obstacle, and so does every straight segment between consecutive waypoints of every
route; :func:`waypoint_clearance` and :func:`route_clearance` measure this.

Coordinates are rounded to :data:`COORD_DECIMALS` decimals as they are made, so the
shipped YAML files read ``1.570796`` rather than ``1.5707963267948966`` and a saved and
reloaded world equals the generated one, whether or not the writer rounds to 1e-6.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from worlds.errors import InputError
from worlds.se2 import Pose2, transform_points, wrap_angle
from worlds.world import Box, World

# --- constants ---------------------------------------------------------------------------

# The robot the worlds are made for: a disc of this radius (m).
ROBOT_RADIUS_M = 0.25
# Waypoints and route segments keep this far from every obstacle (m): the robot radius
# plus 0.35 m for path following and localisation error.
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

_EAST, _NORTH, _WEST, _SOUTH = 0.0, np.pi / 2.0, np.pi, -np.pi / 2.0
_UNIT_SQUARE = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])


# --- parameters ----------------------------------------------------------------------------


class _Params(BaseModel):
    # Strict: ints are accepted for floats, but bools, strings and 6.0 for an int are not.
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


class WarehouseParams(_Params):
    """Parameters of :func:`warehouse`; the defaults build a 40.4 m x 33.8 m hall.

    Attributes:
        aisles: Number of aisles; there is a shelf row on both sides of each.
        aisle_width: Free width between two shelf rows (m).
        shelf_length: Length of every shelf row, i.e. of every aisle (m), along x.
        shelf_depth: Depth of a shelf row (m), along y. Rows are solid: fully stacked.
        end_area_length: Length of the open areas at both ends of the aisles (m), along x.
        side_passage_width: Width of the passages between the outer shelf rows and the
            north and south walls (m).
        pallets: Number of pallets scattered over the open end areas.
        clutter: Number of smaller loose boxes scattered along the side passages.
        seed: Seed of the clutter's random placement.
    """

    aisles: int = Field(6, ge=1)
    aisle_width: float = Field(2.5, ge=MIN_PASSAGE_WIDTH_M)
    shelf_length: float = Field(24.0, gt=0.0)
    shelf_depth: float = Field(1.2, gt=0.0)
    end_area_length: float = Field(8.0, ge=MIN_END_AREA_M)
    side_passage_width: float = Field(5.0, ge=MIN_PASSAGE_WIDTH_M)
    pallets: int = Field(12, ge=0)
    clutter: int = Field(16, ge=0)
    seed: int = Field(0, ge=0)


class CorridorParams(_Params):
    """Parameters of :func:`corridor`; the defaults build a 40.4 m x 14.4 m building.

    Attributes:
        corridors: Number of parallel corridors running east-west between the two rooms.
        corridor_length: Length of every corridor (m), along x.
        corridor_width: Free width of every corridor (m).
        corridor_spacing: Distance between the centre lines of neighbouring corridors (m).
        passages: Number of side passages joining each pair of neighbouring corridors;
            they are spread evenly along the corridors and aligned across them.
        passage_width: Free width of a side passage (m).
        room_length: Length of the rooms at both ends of the corridors (m), along x.
        room_margin: How far the rooms reach beyond the outer corridors (m), along y.
        room_boxes: Number of boxes in each room.
        seed: Seed of the boxes' random placement.
    """

    corridors: int = Field(2, ge=1)
    corridor_length: float = Field(24.0, gt=0.0)
    corridor_width: float = Field(2.0, ge=MIN_PASSAGE_WIDTH_M)
    corridor_spacing: float = Field(6.0, gt=0.0)
    passages: int = Field(1, ge=0)
    passage_width: float = Field(1.5, ge=MIN_PASSAGE_WIDTH_M)
    room_length: float = Field(8.0, ge=MIN_ROOM_LENGTH_M)
    room_margin: float = Field(3.0, ge=0.0)
    room_boxes: int = Field(3, ge=0)
    seed: int = Field(0, ge=0)


P = TypeVar("P", bound=_Params)


def _resolve(model: type[P], generator: str, params: dict[str, Any]) -> P:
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


# --- geometry helpers ----------------------------------------------------------------------


def box_distance(boxes: ArrayLike, points_xy: ArrayLike) -> NDArray[np.float64]:
    """Euclidean distance from points to oriented boxes (zero inside a box).

    Args:
        boxes: ``(K, 5)`` rows ``[x, y, yaw, length, width]`` (m, rad).
        points_xy: ``(M, 2)`` world points (m).

    Returns:
        ``(K, M)`` distances (m).
    """
    b = np.asarray(boxes, dtype=float).reshape(-1, 5)
    p = np.asarray(points_xy, dtype=float).reshape(-1, 2)
    dx = p[None, :, 0] - b[:, None, 0]
    dy = p[None, :, 1] - b[:, None, 1]
    c, s = np.cos(b[:, 2])[:, None], np.sin(b[:, 2])[:, None]
    du = np.maximum(np.abs(c * dx + s * dy) - b[:, None, 3] / 2.0, 0.0)
    dv = np.maximum(np.abs(-s * dx + c * dy) - b[:, None, 4] / 2.0, 0.0)
    return np.hypot(du, dv)


def segment_distance(segments: ArrayLike, points_xy: ArrayLike) -> NDArray[np.float64]:
    """Euclidean distance from points to line segments.

    Args:
        segments: ``(S, 2, 2)`` end points ``[[x0, y0], [x1, y1]]`` (m).
        points_xy: ``(M, 2)`` world points (m).

    Returns:
        ``(S, M)`` distances (m).
    """
    seg = np.asarray(segments, dtype=float).reshape(-1, 2, 2)
    p = np.asarray(points_xy, dtype=float).reshape(-1, 2)
    ax, ay = seg[:, 0, 0, None], seg[:, 0, 1, None]
    abx, aby = seg[:, 1, 0, None] - ax, seg[:, 1, 1, None] - ay
    apx, apy = p[None, :, 0] - ax, p[None, :, 1] - ay
    length_sq = abx * abx + aby * aby
    t = np.clip((apx * abx + apy * aby) / np.where(length_sq > 0.0, length_sq, 1.0), 0.0, 1.0)
    return np.hypot(apx - t * abx, apy - t * aby)


def segment_box_distance(segments: ArrayLike, boxes: ArrayLike) -> NDArray[np.float64]:
    """Exact distance between line segments and oriented boxes (zero where they meet).

    Disjoint convex sets are closest at a vertex of one of them, so the distance is the
    smallest of end point-to-box and corner-to-segment distances, unless the segment
    enters the box (a Liang-Barsky clip in the box frame), when it is zero.

    Args:
        segments: ``(S, 2, 2)`` end points (m).
        boxes: ``(K, 5)`` rows ``[x, y, yaw, length, width]`` (m, rad).

    Returns:
        ``(S, K)`` distances (m).
    """
    seg = np.asarray(segments, dtype=float).reshape(-1, 2, 2)
    b = np.asarray(boxes, dtype=float).reshape(-1, 5)
    ends = box_distance(b, seg.reshape(-1, 2)).reshape(len(b), len(seg), 2).min(axis=2).T
    half = np.stack([b[:, 3], b[:, 4]], axis=-1)[:, None, :] / 2.0
    corners = transform_points(b[:, :3], half * _UNIT_SQUARE)  # (K, 4, 2)
    to_corners = segment_distance(seg, corners.reshape(-1, 2)).reshape(len(seg), len(b), 4)
    dist = np.minimum(ends, to_corners.min(axis=2))
    # Segment end points and direction in each box's frame, (S, K).
    c, s = np.cos(b[:, 2])[None, :], np.sin(b[:, 2])[None, :]
    dx0 = seg[:, 0, 0, None] - b[None, :, 0]
    dy0 = seg[:, 0, 1, None] - b[None, :, 1]
    ddx = (seg[:, 1, 0] - seg[:, 0, 0])[:, None]
    ddy = (seg[:, 1, 1] - seg[:, 0, 1])[:, None]
    t_in, t_out = np.zeros(dist.shape), np.ones(dist.shape)
    for start, step, half in (
        (c * dx0 + s * dy0, c * ddx + s * ddy, b[None, :, 3] / 2.0),
        (-s * dx0 + c * dy0, -s * ddx + c * ddy, b[None, :, 4] / 2.0),
    ):
        moving = step != 0.0
        safe = np.where(moving, step, 1.0)
        t1, t2 = (-half - start) / safe, (half - start) / safe
        t_in = np.where(moving, np.maximum(t_in, np.minimum(t1, t2)), t_in)
        t_out = np.where(moving, np.minimum(t_out, np.maximum(t1, t2)), t_out)
        # A segment parallel to this axis stays outside if it starts outside.
        t_out = np.where(~moving & (np.abs(start) > half), -1.0, t_out)
    return np.where(t_in <= t_out, 0.0, dist)


def _bounds_distance(bounds: Sequence[float], points_xy: NDArray[np.float64]) -> NDArray:
    """Distance from points inside the bounds to the nearest bound (m), ``(M,)``."""
    x0, y0, x1, y1 = bounds
    p = points_xy.reshape(-1, 2)
    return np.min([p[:, 0] - x0, x1 - p[:, 0], p[:, 1] - y0, y1 - p[:, 1]], axis=0)


def waypoint_clearance(world: World) -> dict[str, float]:
    """Distance from each waypoint to the nearest obstacle or bound (m), by name."""
    if not world.waypoints:
        return {}
    names = list(world.waypoints)
    xy = world.poses(names)[:, :2]
    clearance = _bounds_distance(world.bounds, xy)
    if world.obstacles:
        clearance = np.minimum(clearance, box_distance(world.box_array(), xy).min(axis=0))
    return {n: float(d) for n, d in zip(names, clearance, strict=True)}


def route_clearance(world: World, route: str | None = None) -> NDArray[np.float64]:
    """Clearance of the straight segments between consecutive waypoints of a route.

    Args:
        world: The world.
        route: A route name; the default route when ``None``.

    Returns:
        ``(K - 1,)`` distance (m) from each segment to the nearest obstacle or bound;
        zero where a segment touches or crosses an obstacle.
    """
    xy = world.route_poses(route)[:, :2]
    segments = np.stack([xy[:-1], xy[1:]], axis=1)
    # Segments between in-bounds points are closest to a bound at an end point.
    ends = _bounds_distance(world.bounds, segments.reshape(-1, 2)).reshape(-1, 2).min(axis=1)
    if not world.obstacles:
        return ends
    return np.minimum(ends, segment_box_distance(segments, world.box_array()).min(axis=1))


# --- building blocks -----------------------------------------------------------------------


def _q(value: float) -> float:
    """Round a coordinate to the COORD_DECIMALS grid."""
    return round(float(value), COORD_DECIMALS)


def _q_yaw(yaw: float) -> float:
    """Round an angle to the grid, staying inside (-pi, pi] so loading keeps it as is."""
    step = 10.0**-COORD_DECIMALS
    q = _q(wrap_angle(yaw))
    if q > np.pi:
        q = _q(q - step)
    elif q <= -np.pi:
        q = _q(q + step)
    return q


def _pose(x: float, y: float, yaw: float) -> Pose2:
    return Pose2(_q(x), _q(y), _q_yaw(yaw))


def _rect(x0: float, y0: float, x1: float, y1: float, kind: str) -> Box:
    """An axis-aligned box from its extents (m)."""
    return Box(_q((x0 + x1) / 2.0), _q((y0 + y1) / 2.0), 0.0, _q(x1 - x0), _q(y1 - y0), kind)


def _outer_walls(width: float, height: float) -> list[Box]:
    """Four walls of WALL_THICKNESS_M just inside the bounds ``[0, width] x [0, height]``."""
    t = WALL_THICKNESS_M
    return [
        _rect(0.0, 0.0, width, t, "wall"),
        _rect(0.0, height - t, width, height, "wall"),
        _rect(0.0, t, t, height - t, "wall"),
        _rect(width - t, t, width, height - t, "wall"),
    ]


def _check_side(size_m: float, field: str) -> None:
    if size_m > MAX_WORLD_SIDE_M:
        raise InputError(
            f"the world would be {size_m:.1f} m across, more than {MAX_WORLD_SIDE_M:g} m",
            field=field,
            hint="use fewer or smaller aisles, corridors or open areas",
        )


def _route_segments(
    waypoints: dict[str, Pose2], routes: dict[str, tuple[str, ...]]
) -> NDArray[np.float64]:
    """All consecutive-waypoint segments of all routes, ``(S, 2, 2)`` (m)."""
    segments = [
        [[waypoints[a].x, waypoints[a].y], [waypoints[b].x, waypoints[b].y]]
        for names in routes.values()
        for a, b in itertools.pairwise(names)
    ]
    return np.array(segments, dtype=float).reshape(-1, 2, 2)


def _candidates(regions: Sequence[tuple[float, float, float, float]]) -> NDArray[np.float64]:
    """Candidate spots on a CANDIDATE_PITCH_M lattice over rectangles, ``(M, 2)`` (m)."""
    spots = []
    for x0, y0, x1, y1 in regions:
        xs = np.arange(x0 + CANDIDATE_PITCH_M / 2.0, x1, CANDIDATE_PITCH_M)
        ys = np.arange(y0 + CANDIDATE_PITCH_M / 2.0, y1, CANDIDATE_PITCH_M)
        gx, gy = np.meshgrid(xs, ys)
        spots.append(np.column_stack([gx.ravel(), gy.ravel()]))
    return np.concatenate(spots) if spots else np.zeros((0, 2))


def _scatter(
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
    spots = _candidates(regions)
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
        Box(_q(x), _q(y), _q_yaw(yaw), _q(length), _q(width), kind)
        for (x, y), yaw, (length, width) in zip(centres, yaws, sizes_m, strict=True)
    ]


def _random_sizes(
    rng: np.random.Generator, count: int, size_range_m: tuple[float, float]
) -> NDArray[np.float64]:
    """``(count, 2)`` side lengths drawn uniformly, in whole centimetres (m)."""
    return np.round(rng.uniform(*size_range_m, size=(count, 2)), SIZE_DECIMALS)


def _checked(world: World, generator: str) -> World:
    """Enforce the clearance every generated world promises."""
    tight = {
        n: d
        for n, d in waypoint_clearance(world).items()
        if d < MIN_CLEARANCE_M - CLEARANCE_TOLERANCE_M
    }
    if tight:
        name, d = min(tight.items(), key=lambda kv: kv[1])
        raise InputError(
            f"waypoint {name!r} has only {d:.2f} m clearance, less than {MIN_CLEARANCE_M} m",
            field=generator,
            hint="widen the aisles, corridors or open areas",
        )
    for route in world.routes:
        d = float(route_clearance(world, route).min())
        if d < MIN_CLEARANCE_M - CLEARANCE_TOLERANCE_M:
            raise InputError(
                f"route {route!r} passes {d:.2f} m from an obstacle, less than {MIN_CLEARANCE_M} m",
                field=generator,
                hint="widen the aisles, corridors or open areas",
            )
    return world


# --- the warehouse -------------------------------------------------------------------------


def warehouse(**params: Any) -> World:
    """A warehouse hall: long aisles between solid shelf rows, open areas all around.

    Layout (x east, y north; the hall spans ``[0, W] x [0, H]``)::

        +-------------------------------------------------------+
        | nw_corner            north_mid              ne_corner |  side passage
        |          ================================             |
        |   aisle_6_w ->        aisle 6        <- aisle_6_e     |
        |          ================================             |  shelf rows
        | west_mid                ...                east_mid   |
        |          ================================             |
        |   aisle_1_w ->        aisle 1        <- aisle_1_e     |
        |          ================================             |
        | sw_corner            south_mid              se_corner |  side passage
        +-------------------------------------------------------+
          end area                              end area

    The aisles are long, geometrically feature-poor corridors; pallets in the open end
    areas and loose clutter along the side passages give features outside them. A path between
    the two ends of an aisle can go straight through it or around, through the open
    areas. Clutter never blocks a route, an aisle or a waypoint.

    Args:
        **params: Fields of :class:`WarehouseParams`.

    Returns:
        The world, named ``warehouse``, with routes ``tour`` (all aisles, serpentine)
        and ``perimeter`` (around the shelves), and pairs from each aisle's west mouth
        to its east mouth plus three that must go around the shelves or pick an aisle.

    Raises:
        InputError: An unknown parameter or bad value (field ``warehouse.<name>``).
    """
    p = _resolve(WarehouseParams, "warehouse", params)
    t = WALL_THICKNESS_M
    rows = p.aisles + 1
    pitch = p.shelf_depth + p.aisle_width
    block_height = rows * p.shelf_depth + p.aisles * p.aisle_width
    width = _q(2.0 * (t + p.end_area_length) + p.shelf_length)
    height = _q(2.0 * (t + p.side_passage_width) + block_height)
    _check_side(width, "warehouse.shelf_length")
    _check_side(height, "warehouse.aisles")

    x_in0, y_in0, x_in1, y_in1 = t, t, width - t, height - t
    shelf_x0 = x_in0 + p.end_area_length
    shelf_x1 = shelf_x0 + p.shelf_length
    block_y0 = y_in0 + p.side_passage_width
    block_y1 = block_y0 + block_height
    row_y0 = block_y0 + pitch * np.arange(rows)
    shelves = [_rect(shelf_x0, y, shelf_x1, y + p.shelf_depth, "shelf") for y in row_y0.tolist()]
    structures = _outer_walls(width, height) + shelves

    # The ring around the shelves runs along the side passages' centre lines and as far
    # from the end walls.
    ring = min(p.side_passage_width, p.end_area_length) / 2.0
    xw, xe, xm = x_in0 + ring, x_in1 - ring, (x_in0 + x_in1) / 2.0
    ys, yn = y_in0 + p.side_passage_width / 2.0, y_in1 - p.side_passage_width / 2.0
    ym = (y_in0 + y_in1) / 2.0
    waypoints = {
        "sw_corner": _pose(xw, ys, _EAST),
        "south_mid": _pose(xm, ys, _EAST),
        "se_corner": _pose(xe, ys, _NORTH),
        "east_mid": _pose(xe, ym, _NORTH),
        "ne_corner": _pose(xe, yn, _WEST),
        "north_mid": _pose(xm, yn, _WEST),
        "nw_corner": _pose(xw, yn, _SOUTH),
        "west_mid": _pose(xw, ym, _SOUTH),
    }
    aisle_y = row_y0[:-1] + p.shelf_depth + p.aisle_width / 2.0
    for i, y in enumerate(aisle_y.tolist(), start=1):
        # Each mouth waypoint faces into its aisle.
        waypoints[f"aisle_{i}_w"] = _pose(shelf_x0 - MOUTH_OFFSET_M, y, _EAST)
        waypoints[f"aisle_{i}_e"] = _pose(shelf_x1 + MOUTH_OFFSET_M, y, _WEST)

    # The tour snakes through every aisle, turning in the end areas.
    tour = ["sw_corner"]
    for i in range(1, p.aisles + 1):
        ends = ("w", "e") if i % 2 else ("e", "w")
        tour += [f"aisle_{i}_{ends[0]}", f"aisle_{i}_{ends[1]}"]
    tour += ["ne_corner" if p.aisles % 2 else "nw_corner", "north_mid"]
    perimeter = ["sw_corner", "south_mid", "se_corner", "east_mid", "ne_corner"]
    perimeter += ["north_mid", "nw_corner", "west_mid", "sw_corner"]
    routes = {"tour": tuple(tour), "perimeter": tuple(perimeter)}
    pairs = [(f"aisle_{i}_w", f"aisle_{i}_e") for i in range(1, p.aisles + 1)]
    pairs += [("west_mid", "east_mid"), ("sw_corner", "ne_corner"), ("south_mid", "north_mid")]

    # Pallets stand in the open end areas, loose clutter along the side passages; none
    # inside the shelf block, so no aisle is ever blocked.
    end_areas = [(x_in0, y_in0, shelf_x0, y_in1), (shelf_x1, y_in0, x_in1, y_in1)]
    side_passages = [(shelf_x0, y_in0, shelf_x1, block_y0), (shelf_x0, block_y1, shelf_x1, y_in1)]
    lanes = _route_segments(waypoints, routes)
    rng = np.random.default_rng(p.seed)
    pallets = _scatter(
        rng,
        np.tile(PALLET_SIZE_M, (p.pallets, 1)),
        "pallet",
        end_areas,
        structures,
        lanes,
        "warehouse.pallets",
    )
    clutter = _scatter(
        rng,
        _random_sizes(rng, p.clutter, CLUTTER_SIZE_RANGE_M),
        "clutter",
        side_passages,
        structures + pallets,
        lanes,
        "warehouse.clutter",
    )
    world = World(
        name="warehouse",
        bounds=(0.0, 0.0, width, height),
        obstacles=tuple(structures + pallets + clutter),
        waypoints=waypoints,
        routes=routes,
        pairs=tuple(pairs),
        regions={
            f"aisle_{i}": (shelf_x0, y - p.aisle_width / 2.0, shelf_x1, y + p.aisle_width / 2.0)
            for i, y in enumerate(aisle_y.tolist(), start=1)
        },
        meta={"generator": "warehouse", "params": p.model_dump()},
    )
    return _checked(world, "warehouse")


# --- the corridor building -----------------------------------------------------------------


def corridor(**params: Any) -> World:
    """A building of long parallel corridors between two rooms, joined by side passages.

    Layout (x east, y north), two corridors and one passage::

        +-----------+==============================+-----------+
        |           |            solid wall        |           |
        |           +==============================+           |
        |   corridor_2_w ->     corridor 2    <- corridor_2_e  |
        |   west    +=============+ +==============+   east    |
        |   room    |    solid    |p|    solid     |   room    |
        |           +=============+ +==============+           |
        |   corridor_1_w ->     corridor 1    <- corridor_1_e  |
        |           +==============================+           |
        |           |            solid wall        |           |
        +-----------+==============================+-----------+

    Walls are solid boxes filling everything that is not a room, corridor or passage,
    so a corridor is featureless except near its ends and its junctions with the
    passages. Each room holds a few random boxes (seeded) as features.

    Args:
        **params: Fields of :class:`CorridorParams`.

    Returns:
        The world, named ``corridor``, with routes ``tour`` (every corridor, room to
        room) and, with two or more corridors and a passage, ``passages`` (zigzag
        through the junctions); pairs from each corridor's west mouth to its east
        mouth, room to room, and (with two or more corridors) corner to corner.

    Raises:
        InputError: An unknown parameter or bad value (field ``corridor.<name>``).
    """
    p = _resolve(CorridorParams, "corridor", params)
    n, half = p.corridors, p.corridor_width / 2.0
    if n > 1 and p.corridor_spacing < p.corridor_width + MIN_INNER_WALL_M:
        raise InputError(
            f"corridors {p.corridor_width:g} m wide need a spacing of at least "
            f"{p.corridor_width + MIN_INNER_WALL_M:g} m",
            field="corridor.corridor_spacing",
            hint="increase corridor_spacing or reduce corridor_width",
        )
    stretch = p.corridor_length / (p.passages + 1)
    if n > 1 and stretch < p.passage_width + MIN_INNER_WALL_M:
        raise InputError(
            f"{p.passages} passages {p.passage_width:g} m wide do not fit along "
            f"{p.corridor_length:g} m",
            field="corridor.passages",
            hint="use fewer or narrower passages, or longer corridors",
        )
    t = WALL_THICKNESS_M
    span = (n - 1) * p.corridor_spacing + p.corridor_width
    width = _q(2.0 * (t + p.room_length) + p.corridor_length)
    height = _q(2.0 * (t + p.room_margin) + span)
    _check_side(width, "corridor.corridor_length")
    _check_side(height, "corridor.corridors")

    x_in0, y_in0, x_in1, y_in1 = t, t, width - t, height - t
    cx0, cx1 = x_in0 + p.room_length, x_in0 + p.room_length + p.corridor_length
    cy = (y_in0 + p.room_margin + half + p.corridor_spacing * np.arange(n)).tolist()
    px = (cx0 + stretch * np.arange(1, p.passages + 1)).tolist() if n > 1 else []
    hp = p.passage_width / 2.0

    # Solid wall between the rooms: below, between and above the corridors; passages
    # cut the blocks between neighbouring corridors.
    fill = []
    if p.room_margin > 0.0:
        fill += [_rect(cx0, y_in0, cx1, cy[0] - half, "wall")]
        fill += [_rect(cx0, cy[-1] + half, cx1, y_in1, "wall")]
    cuts_x0 = [cx0] + [x + hp for x in px]
    cuts_x1 = [x - hp for x in px] + [cx1]
    for y_lo, y_hi in itertools.pairwise(cy):
        fill += [
            _rect(a, y_lo + half, b, y_hi - half, "wall")
            for a, b in zip(cuts_x0, cuts_x1, strict=True)
        ]
    structures = _outer_walls(width, height) + fill

    ym = (y_in0 + y_in1) / 2.0
    waypoints = {
        "west_room": _pose(x_in0 + p.room_length / 2.0, ym, _EAST),
        "east_room": _pose(x_in1 - p.room_length / 2.0, ym, _WEST),
    }
    for j, y in enumerate(cy, start=1):
        waypoints[f"corridor_{j}_w"] = _pose(cx0 - MOUTH_OFFSET_M, y, _EAST)
        waypoints[f"corridor_{j}_e"] = _pose(cx1 + MOUTH_OFFSET_M, y, _WEST)
    for j, y in enumerate(cy, start=1):
        for k, x in enumerate(px, start=1):
            # Junction waypoints face into their passage.
            waypoints[f"junction_{j}_{k}"] = _pose(x, y, _SOUTH if j == n else _NORTH)

    # The tour runs every corridor, alternating direction, room to room.
    tour = ["west_room"]
    for j in range(1, n + 1):
        if j % 2:
            tour += [f"corridor_{j}_w", f"corridor_{j}_e", "east_room"]
        else:
            tour += [f"corridor_{j}_e", f"corridor_{j}_w", "west_room"]
    if len(tour) < 5:
        tour += tour[-2::-1]  # and back again
    routes = {"tour": tuple(tour)}
    if px:
        zigzag = ["corridor_1_w"]
        for k in range(1, len(px) + 1):
            js = range(1, n + 1) if k % 2 else range(n, 0, -1)
            zigzag += [f"junction_{j}_{k}" for j in js]
        zigzag.append(f"corridor_{js[-1]}_e")
        routes["passages"] = tuple(zigzag)
    pairs = [(f"corridor_{j}_w", f"corridor_{j}_e") for j in range(1, n + 1)]
    pairs.append(("west_room", "east_room"))
    if n > 1:
        pairs.append(("corridor_1_w", f"corridor_{n}_e"))

    lanes = _route_segments(waypoints, routes)
    rng = np.random.default_rng(p.seed)
    boxes = []
    for x0, x1 in ((x_in0, cx0), (cx1, x_in1)):
        sizes = _random_sizes(rng, p.room_boxes, ROOM_BOX_SIZE_RANGE_M)
        room = [(x0, y_in0, x1, y_in1)]
        boxes += _scatter(
            rng, sizes, "clutter", room, structures + boxes, lanes, "corridor.room_boxes"
        )
    world = World(
        name="corridor",
        bounds=(0.0, 0.0, width, height),
        obstacles=tuple(structures + boxes),
        waypoints=waypoints,
        routes=routes,
        pairs=tuple(pairs),
        regions={
            f"corridor_{j}": (cx0, y - half, cx1, y + half) for j, y in enumerate(cy, start=1)
        },
        meta={"generator": "corridor", "params": p.model_dump()},
    )
    return _checked(world, "corridor")


# --- the registry --------------------------------------------------------------------------

GENERATORS: dict[str, Callable[..., World]] = {"warehouse": warehouse, "corridor": corridor}
# Each generator's validated parameters, with their defaults.
GENERATOR_PARAMS: dict[str, type[_Params]] = {
    "warehouse": WarehouseParams,
    "corridor": CorridorParams,
}


def generate(name: str, **params: Any) -> World:
    """Build a world with a registered generator.

    Args:
        name: A key of :data:`GENERATORS`.
        **params: The generator's parameters; unset ones take their defaults.

    Returns:
        The world; ``generate(w.meta["generator"], **w.meta["params"]) == w``.

    Raises:
        InputError: An unknown generator (field ``generator``) or a bad parameter
            (field ``<generator>.<parameter>``).
    """
    if name not in GENERATORS:
        raise InputError(
            f"unknown generator {name!r}",
            field="generator",
            hint=f"known: {', '.join(GENERATORS)}",
        )
    return GENERATORS[name](**params)
