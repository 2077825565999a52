"""World generators, looked up by name: a shelf warehouse and a corridor building.

Each generator is a pure function of its parameters that returns a validated
:class:`~worlds.world.World`. Randomness (clutter) comes only from
``np.random.default_rng(seed)``, so equal parameters give equal worlds, and the resolved
parameters are recorded in ``World.meta``::

    world = generate("warehouse", aisles=8, seed=3)
    again = generate(world.meta["generator"], **world.meta["params"])  # == world

Every generated world keeps its waypoints at least :data:`worlds.layout.MIN_CLEARANCE_M`
from any obstacle, and so does every straight segment between consecutive waypoints of
every route; :func:`waypoint_clearance` and :func:`route_clearance` measure this. The
building blocks (walls, boxes on a 1e-6 grid, clutter scattering) are in
:mod:`worlds.layout`, the distances in :mod:`worlds.distances`.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from worlds.distances import box_distance, segment_box_distance
from worlds.errors import InputError
from worlds.layout import (
    CLEARANCE_TOLERANCE_M,
    CLUTTER_SIZE_RANGE_M,
    EAST,
    MIN_CLEARANCE_M,
    MIN_END_AREA_M,
    MIN_INNER_WALL_M,
    MIN_PASSAGE_WIDTH_M,
    MIN_ROOM_LENGTH_M,
    MOUTH_OFFSET_M,
    NORTH,
    PALLET_SIZE_M,
    ROOM_BOX_SIZE_RANGE_M,
    SOUTH,
    WALL_THICKNESS_M,
    WEST,
    GeneratorParams,
    check_side,
    make_pose,
    outer_walls,
    random_sizes,
    rect,
    resolve_params,
    round_coord,
    route_segments,
    scatter,
)
from worlds.world import World

# --- parameters ----------------------------------------------------------------------------


class WarehouseParams(GeneratorParams):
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


class CorridorParams(GeneratorParams):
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


# --- clearance --------------------------------------------------------------------------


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
    p = resolve_params(WarehouseParams, "warehouse", params)
    t = WALL_THICKNESS_M
    rows = p.aisles + 1
    pitch = p.shelf_depth + p.aisle_width
    block_height = rows * p.shelf_depth + p.aisles * p.aisle_width
    width = round_coord(2.0 * (t + p.end_area_length) + p.shelf_length)
    height = round_coord(2.0 * (t + p.side_passage_width) + block_height)
    check_side(width, "warehouse.shelf_length")
    check_side(height, "warehouse.aisles")

    x_in0, y_in0, x_in1, y_in1 = t, t, width - t, height - t
    shelf_x0 = x_in0 + p.end_area_length
    shelf_x1 = shelf_x0 + p.shelf_length
    block_y0 = y_in0 + p.side_passage_width
    block_y1 = block_y0 + block_height
    row_y0 = block_y0 + pitch * np.arange(rows)
    shelves = [rect(shelf_x0, y, shelf_x1, y + p.shelf_depth, "shelf") for y in row_y0.tolist()]
    structures = outer_walls(width, height) + shelves

    # The ring around the shelves runs along the side passages' centre lines and as far
    # from the end walls.
    ring = min(p.side_passage_width, p.end_area_length) / 2.0
    xw, xe, xm = x_in0 + ring, x_in1 - ring, (x_in0 + x_in1) / 2.0
    ys, yn = y_in0 + p.side_passage_width / 2.0, y_in1 - p.side_passage_width / 2.0
    ym = (y_in0 + y_in1) / 2.0
    waypoints = {
        "sw_corner": make_pose(xw, ys, EAST),
        "south_mid": make_pose(xm, ys, EAST),
        "se_corner": make_pose(xe, ys, NORTH),
        "east_mid": make_pose(xe, ym, NORTH),
        "ne_corner": make_pose(xe, yn, WEST),
        "north_mid": make_pose(xm, yn, WEST),
        "nw_corner": make_pose(xw, yn, SOUTH),
        "west_mid": make_pose(xw, ym, SOUTH),
    }
    aisle_y = row_y0[:-1] + p.shelf_depth + p.aisle_width / 2.0
    for i, y in enumerate(aisle_y.tolist(), start=1):
        # Each mouth waypoint faces into its aisle.
        waypoints[f"aisle_{i}_w"] = make_pose(shelf_x0 - MOUTH_OFFSET_M, y, EAST)
        waypoints[f"aisle_{i}_e"] = make_pose(shelf_x1 + MOUTH_OFFSET_M, y, WEST)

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
    lanes = route_segments(waypoints, routes)
    rng = np.random.default_rng(p.seed)
    pallets = scatter(
        rng,
        np.tile(PALLET_SIZE_M, (p.pallets, 1)),
        "pallet",
        end_areas,
        structures,
        lanes,
        "warehouse.pallets",
    )
    clutter = scatter(
        rng,
        random_sizes(rng, p.clutter, CLUTTER_SIZE_RANGE_M),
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
    p = resolve_params(CorridorParams, "corridor", params)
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
    width = round_coord(2.0 * (t + p.room_length) + p.corridor_length)
    height = round_coord(2.0 * (t + p.room_margin) + span)
    check_side(width, "corridor.corridor_length")
    check_side(height, "corridor.corridors")

    x_in0, y_in0, x_in1, y_in1 = t, t, width - t, height - t
    cx0, cx1 = x_in0 + p.room_length, x_in0 + p.room_length + p.corridor_length
    cy = (y_in0 + p.room_margin + half + p.corridor_spacing * np.arange(n)).tolist()
    px = (cx0 + stretch * np.arange(1, p.passages + 1)).tolist() if n > 1 else []
    hp = p.passage_width / 2.0

    # Solid wall between the rooms: below, between and above the corridors; passages
    # cut the blocks between neighbouring corridors.
    fill = []
    if p.room_margin > 0.0:
        fill += [rect(cx0, y_in0, cx1, cy[0] - half, "wall")]
        fill += [rect(cx0, cy[-1] + half, cx1, y_in1, "wall")]
    cuts_x0 = [cx0] + [x + hp for x in px]
    cuts_x1 = [x - hp for x in px] + [cx1]
    for y_lo, y_hi in itertools.pairwise(cy):
        fill += [
            rect(a, y_lo + half, b, y_hi - half, "wall")
            for a, b in zip(cuts_x0, cuts_x1, strict=True)
        ]
    structures = outer_walls(width, height) + fill

    ym = (y_in0 + y_in1) / 2.0
    waypoints = {
        "west_room": make_pose(x_in0 + p.room_length / 2.0, ym, EAST),
        "east_room": make_pose(x_in1 - p.room_length / 2.0, ym, WEST),
    }
    for j, y in enumerate(cy, start=1):
        waypoints[f"corridor_{j}_w"] = make_pose(cx0 - MOUTH_OFFSET_M, y, EAST)
        waypoints[f"corridor_{j}_e"] = make_pose(cx1 + MOUTH_OFFSET_M, y, WEST)
    for j, y in enumerate(cy, start=1):
        for k, x in enumerate(px, start=1):
            # Junction waypoints face into their passage.
            waypoints[f"junction_{j}_{k}"] = make_pose(x, y, SOUTH if j == n else NORTH)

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

    lanes = route_segments(waypoints, routes)
    rng = np.random.default_rng(p.seed)
    boxes = []
    for x0, x1 in ((x_in0, cx0), (cx1, x_in1)):
        sizes = random_sizes(rng, p.room_boxes, ROOM_BOX_SIZE_RANGE_M)
        room = [(x0, y_in0, x1, y_in1)]
        boxes += scatter(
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
GENERATOR_PARAMS: dict[str, type[GeneratorParams]] = {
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
