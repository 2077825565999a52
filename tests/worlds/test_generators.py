"""World generators: layout promises, clearance, determinism, provenance, errors."""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy import ndimage

import worlds
from worlds.distances import box_distance, segment_box_distance
from worlds.errors import InputError
from worlds.generators import GENERATORS, generate, route_clearance, waypoint_clearance
from worlds.layout import CLEARANCE_TOLERANCE_M, MIN_CLEARANCE_M
from worlds.robot import RobotSpec
from worlds.se2 import Pose2
from worlds.world import Box, World, load_world

DATA_DIR = Path(worlds.__file__).parent / "data"
# Step for sampling points along a segment (m).
SAMPLE_STEP_M = 0.05
# Cell size for the reachability check (m).
REACH_CELL_M = 0.1

VARIANTS: list[tuple[str, dict[str, Any]]] = [
    ("warehouse", {}),
    ("warehouse", {"aisles": 8, "aisle_width": 3.0, "seed": 3}),
    ("warehouse", {"aisles": 1, "seed": 2}),
    # The tightest warehouse the parameter bounds allow, without clutter.
    (
        "warehouse",
        {
            "aisles": 3,
            "aisle_width": 1.2,
            "shelf_depth": 0.6,
            "shelf_length": 10,
            "end_area_length": 2,
            "side_passage_width": 1.2,
            "pallets": 0,
            "clutter": 0,
        },
    ),
    ("corridor", {}),
    ("corridor", {"corridors": 3, "passages": 2, "corridor_width": 1.5, "seed": 5}),
    ("corridor", {"corridors": 1}),
    ("corridor", {"passages": 0, "room_boxes": 6, "seed": 9}),
    (
        "corridor",
        {
            "corridors": 4,
            "passages": 3,
            "corridor_width": 1.2,
            "passage_width": 1.2,
            "corridor_spacing": 3.0,
            "room_margin": 0.0,
            "room_length": 3.0,
            "room_boxes": 0,
        },
    ),
]
VARIANT_IDS = [
    f"{name}-{'-'.join(f'{k}={v}' for k, v in kw.items()) or 'default'}" for name, kw in VARIANTS
]


@functools.cache
def _cached(name: str, frozen_params: tuple[tuple[str, Any], ...]) -> World:
    return generate(name, **dict(frozen_params))


def world_of(name: str, **params: Any) -> World:
    """Generate once per session: worlds are immutable in practice and tests only read."""
    return _cached(name, tuple(sorted(params.items())))


def segment_samples(a: Pose2, b: Pose2) -> np.ndarray:
    """Points every SAMPLE_STEP_M along the segment a -> b, ``(N, 2)``."""
    n = max(2, int(np.ceil(np.hypot(b.x - a.x, b.y - a.y) / SAMPLE_STEP_M)) + 1)
    t = np.linspace(0.0, 1.0, n)[:, None]
    return (1.0 - t) * [a.x, a.y] + t * [b.x, b.y]


def walled_length(world: World, start: str, goal: str, kind: str, offset_m: float) -> float:
    """Length (m) of the straight segment start -> goal with ``kind`` boxes on both sides.

    The segment must be free; a sample counts where the points ``offset_m`` to its left
    and right both lie inside boxes of that kind.
    """
    a, b = world.waypoints[start], world.waypoints[goal]
    pts = segment_samples(a, b)
    assert world.free_mask(pts).all(), f"{start} -> {goal} is not free"
    d = np.array([b.x - a.x, b.y - a.y])
    normal = np.array([-d[1], d[0]]) / np.linalg.norm(d)
    boxes = np.stack([o.as_row() for o in world.obstacles if o.kind == kind])
    walled = np.ones(len(pts), bool)
    for side in (1.0, -1.0):
        walled &= box_distance(boxes, pts + side * offset_m * normal).min(axis=0) == 0.0
    return float(walled.mean() * np.linalg.norm(d))


def components(world: World, blocked: tuple[float, ...] = ()) -> dict[str, int]:
    """Connected free region of each waypoint for the robot's disc, on a fine grid.

    Args:
        world: The world.
        blocked: An extra ``(x0, y0, x1, y1)`` rectangle treated as occupied.

    Returns:
        A label per waypoint name; 0 means the waypoint's cell is not free. Two
        waypoints with the same non-zero label are connected.
    """
    x0, y0, x1, y1 = world.bounds
    xs = np.arange(x0 + REACH_CELL_M / 2, x1, REACH_CELL_M)
    ys = np.arange(y0 + REACH_CELL_M / 2, y1, REACH_CELL_M)
    gx, gy = np.meshgrid(xs, ys)
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    # A cell counts as free when the robot fits anywhere in it.
    free = box_distance(world.box_array(), pts).min(axis=0) > RobotSpec().radius_m + REACH_CELL_M
    if blocked:
        bx0, by0, bx1, by1 = blocked
        inside = (pts[:, 0] >= bx0) & (pts[:, 0] <= bx1) & (pts[:, 1] >= by0) & (pts[:, 1] <= by1)
        free &= ~inside
    labels, _ = ndimage.label(free.reshape(gx.shape))
    xy = world.poses(list(world.waypoints))[:, :2]
    rows = ((xy[:, 1] - y0) / REACH_CELL_M).astype(int)
    cols = ((xy[:, 0] - x0) / REACH_CELL_M).astype(int)
    return dict(zip(world.waypoints, labels[rows, cols].tolist(), strict=True))


def connected(labels: dict[str, int], start: str, goal: str) -> bool:
    return labels[start] != 0 and labels[start] == labels[goal]


def shelf_block(world: World) -> tuple[float, float, float, float]:
    """Bounding rectangle of the shelf rows, ``(x0, y0, x1, y1)``."""
    corners = np.concatenate([b.corners() for b in world.obstacles if b.kind == "shelf"])
    return (*corners.min(axis=0), *corners.max(axis=0))


# --- geometry helpers --------------------------------------------------------------------


def test_waypoint_and_route_clearance_on_a_small_world() -> None:
    w = World(
        "room",
        (0.0, 0.0, 10.0, 6.0),
        obstacles=(Box(5.0, 3.0, 0.0, 2.0, 2.0, "shelf"),),
        waypoints={"a": Pose2(1.0, 1.5, 0.0), "b": Pose2(9.0, 1.5, 0.0), "c": Pose2(9.0, 5.0, 0.0)},
        routes={"r": ("a", "b", "c")},
    )
    assert waypoint_clearance(w) == pytest.approx({"a": 1.0, "b": 1.0, "c": 1.0})
    # a -> b passes 0.5 m below the box; b -> c runs 1 m from the right bound.
    np.testing.assert_allclose(route_clearance(w, "r"), [0.5, 1.0])


# --- every generated world ---------------------------------------------------------------


def test_registry() -> None:
    assert list(GENERATORS) == ["warehouse", "corridor"]


@pytest.mark.parametrize(("name", "params"), VARIANTS, ids=VARIANT_IDS)
def test_world_contract(name: str, params: dict[str, Any]) -> None:
    w = world_of(name, **params)
    assert w.name == name
    clearance = waypoint_clearance(w)
    assert set(clearance) == set(w.waypoints)
    assert min(clearance.values()) >= MIN_CLEARANCE_M - CLEARANCE_TOLERANCE_M
    yaws = np.array([p.yaw for p in w.waypoints.values()])
    assert np.all((yaws > -np.pi) & (yaws <= np.pi))
    assert len(w.routes[w.default_route]) >= 5
    for route, names in w.routes.items():
        assert set(names) <= set(w.waypoints)
        # Consecutive waypoints are joined by straight, free segments a robot fits along.
        assert route_clearance(w, route).min() >= MIN_CLEARANCE_M - CLEARANCE_TOLERANCE_M
    assert len(w.pairs) >= 2
    labels = components(w)
    for start, goal in w.pairs:
        assert {start, goal} <= set(w.waypoints)
        assert start != goal
        assert connected(labels, start, goal)
    assert all(b.length > 0 and b.width > 0 for b in w.obstacles)


@pytest.mark.parametrize(("name", "params"), VARIANTS, ids=VARIANT_IDS)
def test_meta_reproduces_the_world(name: str, params: dict[str, Any]) -> None:
    w = world_of(name, **params)
    assert w.meta["generator"] == name
    resolved = w.meta["params"]
    assert {k: resolved[k] for k in params} == params
    assert "seed" in resolved
    assert generate(w.meta["generator"], **resolved) == w


@pytest.mark.parametrize(("name", "params"), VARIANTS, ids=VARIANT_IDS)
def test_yaml_round_trip_is_exact(name: str, params: dict[str, Any], tmp_path: Path) -> None:
    w = world_of(name, **params)
    assert load_world(w.save(tmp_path / f"{name}.yaml")) == w


@pytest.mark.parametrize("name", ["warehouse", "corridor"])
def test_shipped_files_equal_the_generated_defaults(name: str) -> None:
    assert load_world(DATA_DIR / f"{name}.yaml") == world_of(name)


@pytest.mark.parametrize("name", ["warehouse", "corridor"])
def test_same_seed_same_world_other_seed_other_clutter(name: str) -> None:
    w = world_of(name)
    assert generate(name) == w
    other = world_of(name, seed=1)
    assert other != w

    def split(world: World) -> tuple[list[Box], list[Box]]:
        loose = [b for b in world.obstacles if b.kind in ("pallet", "clutter")]
        return [b for b in world.obstacles if b not in loose], loose

    fixed, loose = split(w)
    fixed_other, loose_other = split(other)
    assert fixed == fixed_other  # walls and shelves do not depend on the seed
    assert w.waypoints == other.waypoints
    assert len(loose) == len(loose_other) > 0
    assert not {(b.x, b.y) for b in loose} & {(b.x, b.y) for b in loose_other}


def test_ints_are_accepted_for_floats() -> None:
    assert generate("warehouse", aisle_width=3) == generate("warehouse", aisle_width=3.0)
    assert generate("corridor", room_margin=np.float64(2.0), corridors=np.int64(2)) == generate(
        "corridor", room_margin=2.0
    )


# --- the warehouse -----------------------------------------------------------------------


def test_warehouse_default_layout() -> None:
    w = world_of("warehouse")
    p = w.meta["params"]
    width, height = w.size_m
    assert width >= 40.0 and height >= 30.0
    shelves = sorted((b for b in w.obstacles if b.kind == "shelf"), key=lambda b: b.y)
    assert len(shelves) == p["aisles"] + 1
    corners = np.stack([b.corners() for b in shelves])  # (rows, 4, 2)
    # An aisle runs where two neighbouring rows overlap in x; it is >= 20 m long and as
    # wide as promised.
    overlap = np.minimum(corners[:-1, :, 0].max(1), corners[1:, :, 0].max(1)) - np.maximum(
        corners[:-1, :, 0].min(1), corners[1:, :, 0].min(1)
    )
    assert np.all(overlap >= 20.0)
    gaps = corners[1:, :, 1].min(1) - corners[:-1, :, 1].max(1)
    np.testing.assert_allclose(gaps, p["aisle_width"])
    walls = [b for b in w.obstacles if b.kind == "wall"]
    assert len(walls) == 4
    # One region per aisle, exactly the free space between two rows.
    assert list(w.regions) == [f"aisle_{i}" for i in range(1, p["aisles"] + 1)]
    rects = np.array(list(w.regions.values()))
    np.testing.assert_allclose(rects[:, 1], corners[:-1, :, 1].max(1))
    np.testing.assert_allclose(rects[:, 3], corners[1:, :, 1].min(1))
    np.testing.assert_allclose(rects[:, 2] - rects[:, 0], p["shelf_length"])
    assert set(w.routes) == {"tour", "perimeter"}
    assert len(w.pairs) >= 4


@pytest.mark.parametrize(
    "params", [{}, {"aisles": 8, "aisle_width": 3.0, "seed": 3}], ids=["default", "wide"]
)
def test_warehouse_pairs_cross_aisles_with_a_detour_around(params: dict[str, Any]) -> None:
    w = world_of("warehouse", **params)
    p = w.meta["params"]
    offset = (p["aisle_width"] + p["shelf_depth"]) / 2.0  # the middle of the shelf rows beside
    crossing = [
        (s, g)
        for s, g in w.pairs
        if w.free_mask(segment_samples(w.waypoints[s], w.waypoints[g])).all()
    ]
    through_aisle = [(s, g) for s, g in crossing if walled_length(w, s, g, "shelf", offset) >= 20.0]
    assert len(through_aisle) >= 4
    # With the shelf block walled off, each of those pairs is still connected: the
    # longer way round, through the open areas.
    labels = components(w, blocked=shelf_block(w))
    for s, g in through_aisle:
        assert connected(labels, s, g)


def test_warehouse_pair_across_the_shelves_is_not_straight() -> None:
    w = world_of("warehouse")
    a, b = w.waypoints["south_mid"], w.waypoints["north_mid"]
    assert not w.free_mask(segment_samples(a, b)).all()
    assert connected(components(w), "south_mid", "north_mid")


def test_warehouse_clutter_stays_out_of_the_aisles() -> None:
    w = world_of("warehouse")
    x0, y0, x1, y1 = shelf_block(w)
    loose = [b for b in w.obstacles if b.kind in ("pallet", "clutter")]
    kinds = {b.kind for b in loose}
    assert kinds == {"pallet", "clutter"}
    assert len(loose) == w.meta["params"]["pallets"] + w.meta["params"]["clutter"]
    corners = np.concatenate([b.corners() for b in loose])
    inside = (
        (corners[:, 0] > x0) & (corners[:, 0] < x1) & (corners[:, 1] > y0) & (corners[:, 1] < y1)
    )
    assert not inside.any()
    # Loose boxes touch nothing: none of their edges meets another box.
    rows = w.box_array()
    for i, b in enumerate(w.obstacles):
        if b.kind in ("pallet", "clutter"):
            c = b.corners()
            edges = np.stack([c, np.roll(c, -1, axis=0)], axis=1)  # (4, 2, 2)
            assert segment_box_distance(edges, np.delete(rows, i, axis=0)).min() > 0.0


# --- the corridor building ---------------------------------------------------------------


def test_corridor_default_layout() -> None:
    w = world_of("corridor")
    p = w.meta["params"]
    half = p["corridor_width"] / 2.0
    for j in range(1, p["corridors"] + 1):
        # Walls on both sides for at least 20 m, minus the passages' openings.
        length = walled_length(w, f"corridor_{j}_w", f"corridor_{j}_e", "wall", half + 0.1)
        assert length >= 20.0
        assert length <= p["corridor_length"] + 0.1
    assert all(b.kind in ("wall", "clutter") for b in w.obstacles)
    assert sum(b.kind == "clutter" for b in w.obstacles) == 2 * p["room_boxes"]
    # One region per corridor, spanning it mouth to mouth and wall to wall.
    assert list(w.regions) == [f"corridor_{j}" for j in range(1, p["corridors"] + 1)]
    for j, (x0, y0, x1, y1) in enumerate(w.regions.values(), start=1):
        assert x1 - x0 == pytest.approx(p["corridor_length"])
        assert y1 - y0 == pytest.approx(p["corridor_width"])
        assert w.in_regions([w.waypoints[f"corridor_{j}_w"].as_array()[:2]]).sum() == 0
    assert set(w.routes) == {"tour", "passages"}
    assert len(w.pairs) >= 3
    # The passages route climbs through the junctions: it uses the passage.
    assert any(n.startswith("junction_") for n in w.routes["passages"])


def test_corridor_is_featureless_between_its_ends_and_junctions() -> None:
    w = world_of("corridor")
    p = w.meta["params"]
    a, b = w.waypoints["corridor_1_w"], w.waypoints["corridor_1_e"]
    pts = segment_samples(a, b)
    inside = (pts[:, 0] > a.x + 1.0) & (pts[:, 0] < b.x - 1.0)
    junction = np.abs(pts[:, 0] - w.waypoints["junction_1_1"].x) < p["passage_width"] / 2 + 0.1
    # Away from the passage, the clearance is exactly the corridor's half width.
    clear = box_distance(w.box_array(), pts[inside & ~junction]).min(axis=0)
    np.testing.assert_allclose(clear, p["corridor_width"] / 2.0)


# --- errors ------------------------------------------------------------------------------


def test_unknown_generator() -> None:
    with pytest.raises(InputError) as info:
        generate("office")
    assert info.value.field == "generator"
    assert info.value.hint == "known: warehouse, corridor"


@pytest.mark.parametrize(
    ("name", "params", "field"),
    [
        ("warehouse", {"aisle_count": 3}, "warehouse.aisle_count"),
        ("corridor", {"aisles": 3}, "corridor.aisles"),
        ("warehouse", {"aisle_width": 1.0}, "warehouse.aisle_width"),
        ("warehouse", {"aisle_width": -2.5}, "warehouse.aisle_width"),
        ("warehouse", {"aisle_width": float("nan")}, "warehouse.aisle_width"),
        ("warehouse", {"aisle_width": "wide"}, "warehouse.aisle_width"),
        ("warehouse", {"aisles": "six"}, "warehouse.aisles"),
        ("warehouse", {"aisles": 2.5}, "warehouse.aisles"),
        ("warehouse", {"aisles": True}, "warehouse.aisles"),
        ("warehouse", {"aisles": 0}, "warehouse.aisles"),
        ("warehouse", {"aisles": 60}, "warehouse.aisles"),  # too many to fit 200 m
        ("warehouse", {"shelf_length": 0}, "warehouse.shelf_length"),
        ("warehouse", {"shelf_length": 500.0}, "warehouse.shelf_length"),
        ("warehouse", {"end_area_length": 1.0}, "warehouse.end_area_length"),
        ("warehouse", {"pallets": 500}, "warehouse.pallets"),
        ("warehouse", {"clutter": 500}, "warehouse.clutter"),
        ("warehouse", {"seed": -1}, "warehouse.seed"),
        ("corridor", {"corridor_width": 1.1}, "corridor.corridor_width"),
        ("corridor", {"corridor_spacing": 2.1}, "corridor.corridor_spacing"),
        ("corridor", {"passages": 20}, "corridor.passages"),
        ("corridor", {"room_length": 2.0}, "corridor.room_length"),
        ("corridor", {"room_boxes": 200}, "corridor.room_boxes"),
        ("corridor", {"corridors": 40}, "corridor.corridors"),
    ],
)
def test_bad_parameter_names_its_field(name: str, params: dict[str, Any], field: str) -> None:
    with pytest.raises(InputError) as info:
        generate(name, **params)
    assert info.value.field == field
    assert f"field '{field}'" in str(info.value)
