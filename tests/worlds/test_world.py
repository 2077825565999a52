"""World construction, validation, geometry queries and YAML round trips."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from worlds.errors import InputError
from worlds.se2 import Pose2
from worlds.world import (
    BOUNDS_TOLERANCE_M,
    Box,
    World,
    boxes_contain,
    load_world,
    world_from_dict,
)

BOUNDS = (0.0, 0.0, 10.0, 8.0)


def small_world(**overrides: object) -> World:
    """A 10 m x 8 m room with one rotated box, three waypoints, two routes and a pair.

    Every value has at most six decimals, so it survives the YAML rounding exactly.
    """
    fields: dict[str, object] = {
        "name": "room",
        "bounds": BOUNDS,
        "obstacles": (
            Box(5.0, 4.0, 0.5, 2.0, 1.0, "shelf"),
            Box(1.0, 7.5, 0.0, 2.0, 1.0, "wall"),  # touches the top bound exactly
        ),
        "waypoints": {
            "a": Pose2(1.0, 1.0, 0.0),
            "b": Pose2(9.0, 1.0, 1.5),
            "c": Pose2(9.0, 7.0, -2.25),
        },
        "routes": {"tour": ("a", "b", "c"), "back": ("c", "a")},
        "pairs": (("a", "c"), ("b", "a")),
        "regions": {"east": (6.5, 0.0, 10.0, 8.0), "corner": (0.0, 0.0, 2.0, 2.0)},
        "wall_height_m": 2.5,
        "meta": {"generator": "test", "seed": 3, "params": {"k": [1, 2]}},
    }
    fields.update(overrides)
    return World(**fields)  # type: ignore[arg-type]


def assert_field(exc: InputError, field: str) -> None:
    assert exc.field == field
    assert f"field '{field}'" in str(exc)


# --- construction and validation -----------------------------------------------------


def test_small_world_is_valid() -> None:
    w = small_world()
    assert w.size_m == (10.0, 8.0)
    assert w.box_array().shape == (2, 5)
    np.testing.assert_array_equal(w.box_array()[0], [5.0, 4.0, 0.5, 2.0, 1.0])


def test_empty_world_is_valid() -> None:
    w = World("empty", BOUNDS)
    assert w.box_array().shape == (0, 5)
    assert w.free_mask([[1.0, 1.0]]).tolist() == [True]


@pytest.mark.parametrize(
    "bounds",
    [
        (0.0, 0.0, 0.0, 8.0),  # zero width
        (0.0, 0.0, 10.0, 0.0),  # zero height
        (5.0, 0.0, 1.0, 8.0),  # x_max < x_min
        (0.0, 3.0, 10.0, -1.0),  # y_max < y_min
        (0.0, 0.0, np.nan, 8.0),
        (np.nan, 0.0, 10.0, 8.0),
        (0.0, 0.0, np.inf, 8.0),
        (-np.inf, 0.0, 10.0, 8.0),
    ],
)
def test_bad_bounds(bounds: tuple[float, ...]) -> None:
    with pytest.raises(InputError, match="bounds") as info:
        World("w", bounds)  # type: ignore[arg-type]
    assert_field(info.value, "bounds")


@pytest.mark.parametrize("height", [0.0, -1.0, np.nan])
def test_bad_wall_height(height: float) -> None:
    with pytest.raises(InputError) as info:
        World("w", BOUNDS, wall_height_m=height)
    assert_field(info.value, "wall_height_m")


@pytest.mark.parametrize(
    ("box", "field"),
    [
        (Box(9.5, 4.0, 0.0, 2.0, 1.0), "obstacles.1"),  # sticks out on the right
        (Box(-0.1, 4.0, 0.0, 0.1, 0.1), "obstacles.1"),  # centre outside
        (Box(5.0, 7.9, 0.0, 1.0, 1.0), "obstacles.1"),  # sticks out at the top
        # Axis-aligned it would fit (x in [8, 10]); rotated 45 degrees its corner reaches
        # x = 9 + sqrt(2) ~ 10.41.
        (Box(9.0, 4.0, np.pi / 4, 2.0, 2.0), "obstacles.1"),
        # A long thin box rotated 90 degrees: its length now runs along y past y_max.
        (Box(5.0, 4.0, np.pi / 2, 9.0, 0.5), "obstacles.1"),
        (Box(5.0, 4.0, np.nan, 1.0, 1.0), "obstacles.1"),
        (Box(np.nan, 4.0, 0.0, 1.0, 1.0), "obstacles.1"),
        (Box(5.0, 4.0, 0.0, np.inf, 1.0), "obstacles.1"),
        (Box(5.0, 4.0, 0.0, 0.0, 1.0), "obstacles.1.size"),
        (Box(5.0, 4.0, 0.0, 1.0, -1.0), "obstacles.1.size"),
    ],
)
def test_bad_obstacle(box: Box, field: str) -> None:
    ok = Box(2.0, 2.0, 0.0, 1.0, 1.0)
    with pytest.raises(InputError) as info:
        World("w", BOUNDS, obstacles=(ok, box))
    assert_field(info.value, field)


def test_rotated_box_fitting_by_its_corners_is_accepted() -> None:
    # Rotated 45 degrees, a 2 x 2 box at (8.6, 4) reaches x = 8.6 + sqrt(2) = 10.014: out.
    with pytest.raises(InputError):
        World("w", BOUNDS, obstacles=(Box(8.6, 4.0, np.pi / 4, 2.0, 2.0),))
    # At (8.58, 4) it reaches 9.994: in.
    World("w", BOUNDS, obstacles=(Box(8.58, 4.0, np.pi / 4, 2.0, 2.0),))


def test_obstacle_may_touch_bounds_within_tolerance() -> None:
    # A 2 m box centred at x = 9 + d has its right edge at x_max + d.
    World("w", BOUNDS, obstacles=(Box(9.0 + 0.5 * BOUNDS_TOLERANCE_M, 4.0, 0.0, 2.0, 1.0),))
    with pytest.raises(InputError, match="outside the bounds"):
        World("w", BOUNDS, obstacles=(Box(9.0 + 2 * BOUNDS_TOLERANCE_M, 4.0, 0.0, 2.0, 1.0),))


@pytest.mark.parametrize(
    "pose",
    [
        Pose2(5.0, 4.0, 0.0),  # the box centre
        Pose2(5.0 + 0.9 * np.cos(0.5), 4.0 + 0.9 * np.sin(0.5), 1.0),  # along its length
        Pose2(1.0, 7.0, 0.0),  # on the edge of the wall box (boundary counts as inside)
    ],
)
def test_waypoint_inside_obstacle(pose: Pose2) -> None:
    with pytest.raises(InputError, match="inside obstacle") as info:
        small_world(waypoints={"a": Pose2(1.0, 1.0, 0.0), "x": pose}, routes={}, pairs=())
    assert_field(info.value, "waypoints.x")


def test_waypoint_inside_obstacle_names_the_obstacle() -> None:
    with pytest.raises(InputError, match="inside obstacle 1"):
        small_world(waypoints={"x": Pose2(1.0, 7.6, 0.0)}, routes={}, pairs=())


@pytest.mark.parametrize(
    "pose",
    [Pose2(-0.1, 1.0, 0.0), Pose2(10.1, 1.0, 0.0), Pose2(1.0, -1e-3, 0.0), Pose2(1.0, 8.5, 0.0)],
)
def test_waypoint_outside_bounds(pose: Pose2) -> None:
    with pytest.raises(InputError, match="outside the bounds") as info:
        small_world(waypoints={"a": Pose2(1.0, 1.0, 0.0), "far": pose}, routes={}, pairs=())
    assert_field(info.value, "waypoints.far")


def test_waypoint_on_bounds_is_accepted() -> None:
    w = World("w", BOUNDS, waypoints={"corner": Pose2(10.0, 8.0, 0.0), "o": Pose2(0, 0, 0)})
    assert set(w.waypoints) == {"corner", "o"}


@pytest.mark.parametrize(
    "pose", [Pose2(np.nan, 1.0, 0.0), Pose2(1.0, np.nan, 0.0), Pose2(1.0, 1.0, np.nan)]
)
def test_waypoint_nan(pose: Pose2) -> None:
    with pytest.raises(InputError, match="NaN") as info:
        small_world(waypoints={"a": Pose2(1.0, 1.0, 0.0), "bad": pose}, routes={}, pairs=())
    assert_field(info.value, "waypoints.bad")


def test_route_with_unknown_waypoint() -> None:
    with pytest.raises(InputError, match="unknown waypoint 'zz'") as info:
        small_world(routes={"tour": ("a", "b"), "oops": ("a", "zz")})
    assert_field(info.value, "routes.oops")
    assert "a, b, c" in str(info.value)  # the hint lists the known names


def test_route_too_short() -> None:
    with pytest.raises(InputError, match="at least two") as info:
        small_world(routes={"solo": ("a",)})
    assert_field(info.value, "routes.solo")


@pytest.mark.parametrize(("pair", "index"), [(("a", "nope"), 1), (("nope", "a"), 1)])
def test_pair_with_unknown_waypoint(pair: tuple[str, str], index: int) -> None:
    with pytest.raises(InputError, match="unknown waypoint 'nope'") as info:
        small_world(pairs=(("a", "b"), pair))
    assert_field(info.value, f"pairs.{index}")


# --- geometry --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "rect",
    [(2.0, 1.0, 2.0, 3.0), (0.0, 0.0, 11.0, 1.0), (-0.5, 0.0, 1.0, 1.0), (3.0, 5.0, 4.0, 4.0)],
)
def test_bad_region(rect: tuple[float, float, float, float]) -> None:
    with pytest.raises(InputError) as info:
        small_world(regions={"r": rect})
    assert_field(info.value, "regions.r")


def test_in_regions() -> None:
    w = small_world()
    points = [[7.0, 4.0], [1.0, 1.0], [4.0, 4.0], [2.0, 2.0], [10.0, 8.0]]
    np.testing.assert_array_equal(w.in_regions(points), [True, True, False, True, True])
    np.testing.assert_array_equal(w.in_regions(points, ["corner"]), [0, 1, 0, 1, 0])
    assert not small_world(regions={}).in_regions(points).any()
    with pytest.raises(InputError, match="unknown region 'aisle'"):
        w.in_regions(points, ["aisle"])


def test_box_corners_counter_clockwise() -> None:
    c = Box(1.0, 2.0, np.pi / 2, 4.0, 2.0).corners()
    np.testing.assert_allclose(c, [[2.0, 0.0], [2.0, 4.0], [0.0, 4.0], [0.0, 0.0]], atol=1e-12)
    # Shoelace area is positive for counter-clockwise order and equals length * width.
    x, y = c[:, 0], c[:, 1]
    area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    assert area == pytest.approx(8.0)


@pytest.mark.parametrize(
    ("point", "inside"),
    [
        ((0.0, 0.0), True),
        ((0.7, 0.7), True),  # along the length axis: u = 0.99
        ((-0.7, -0.7), True),
        ((0.75, 0.75), False),  # u = 1.06 > 1
        ((0.9, 0.0), False),  # inside the unrotated box, outside the rotated one
        ((0.0, 0.9), False),
        ((0.3, -0.3), True),  # across the width axis: v = -0.42
        ((0.4, -0.4), False),  # v = -0.57 < -0.5
    ],
)
def test_rotated_box_contains(point: tuple[float, float], inside: bool) -> None:
    box = Box(0.0, 0.0, np.pi / 4, 2.0, 1.0)  # length along (1, 1) / sqrt(2)
    assert box.contains([point]).tolist() == [inside]


def test_box_contains_boundary_and_offset_centre() -> None:
    box = Box(1.0, 2.0, np.pi / 2, 4.0, 2.0)  # spans x in [0, 2], y in [0, 4]
    pts = [[1.0, 3.9], [1.9, 2.0], [2.5, 2.0], [1.0, 4.5], [0.1, 3.9], [-0.1, 2.0], [3.0, 1.0]]
    assert box.contains(pts).tolist() == [True, True, False, False, True, False, False]


def test_axis_aligned_box_includes_its_boundary() -> None:
    box = Box(1.0, 2.0, 0.0, 2.0, 4.0)  # x in [0, 2], y in [0, 4]
    edges = [[0.0, 0.0], [2.0, 4.0], [0.0, 2.0], [1.0, 4.0], [2.0, 0.0]]
    assert box.contains(edges).all()
    just_out = [[np.nextafter(2.0, 3.0), 2.0], [1.0, -1e-12]]
    assert not box.contains(just_out).any()


def test_boxes_contain_shape_and_values() -> None:
    boxes = np.array([[0.0, 0.0, 0.0, 2.0, 2.0], [5.0, 5.0, np.pi / 4, 2.0, 0.2]])
    pts = np.array([[0.5, 0.5], [5.5, 5.5], [5.5, 4.5], [9.0, 9.0]])
    got = boxes_contain(boxes, pts)
    assert got.shape == (2, 4)
    assert got.tolist() == [[True, False, False, False], [False, True, False, False]]
    assert boxes_contain(np.zeros((0, 5)), pts).shape == (0, 4)


def test_free_mask() -> None:
    w = small_world()
    pts = [
        [1.0, 1.0],  # free
        [5.0, 4.0],  # shelf centre
        [1.0, 7.2],  # in the wall box
        [-0.5, 1.0],  # outside the bounds
        [3.0, 9.0],  # outside the bounds
        [0.0, 0.0],  # on the bounds: free
        [10.0, 8.0],  # on the bounds, clear of the wall box
        [5.0 + 0.9 * np.cos(0.5), 4.0 + 0.9 * np.sin(0.5)],  # inside the rotated shelf
        [5.9, 4.45],  # inside the unrotated shelf, outside the rotated one
    ]
    assert w.free_mask(pts).tolist() == [True, False, False, False, False, True, True, False, True]


def test_route_poses_default_is_first_route() -> None:
    w = small_world(routes={"back": ("c", "a"), "tour": ("a", "b", "c")})
    assert w.default_route == "back"
    np.testing.assert_array_equal(w.route_poses(), [[9.0, 7.0, -2.25], [1.0, 1.0, 0.0]])
    np.testing.assert_array_equal(
        w.route_poses("tour"), [[1.0, 1.0, 0.0], [9.0, 1.0, 1.5], [9.0, 7.0, -2.25]]
    )


def test_route_poses_errors() -> None:
    with pytest.raises(InputError, match="unknown route 'nope'") as info:
        small_world().route_poses("nope")
    assert_field(info.value, "routes")
    with pytest.raises(InputError, match="has no routes") as info:
        small_world(routes={}).route_poses()
    assert_field(info.value, "routes")


def test_poses_known_and_unknown() -> None:
    w = small_world()
    np.testing.assert_array_equal(w.poses(["b", "a"]), [[9.0, 1.0, 1.5], [1.0, 1.0, 0.0]])
    with pytest.raises(InputError, match="unknown waypoint 'q'") as info:
        w.poses(["a", "q"])
    assert_field(info.value, "waypoints")


# --- YAML ------------------------------------------------------------------------------


def test_yaml_round_trip(tmp_path: Path) -> None:
    w = small_world()
    path = w.save(tmp_path / "sub" / "room.yaml")
    assert path == tmp_path / "sub" / "room.yaml"
    loaded = load_world(path)
    assert loaded == w
    assert list(loaded.routes) == ["tour", "back"]  # order (and so the default) survives
    # Saving the loaded world gives the same file.
    assert loaded.save(tmp_path / "again.yaml").read_text() == path.read_text()


def test_yaml_round_trip_keeps_yaw_pi_exactly(tmp_path: Path) -> None:
    w = small_world(waypoints={"a": Pose2(1.0, 1.0, np.pi)}, routes={}, pairs=())
    loaded = load_world(w.save(tmp_path / "w.yaml"))
    assert loaded.waypoints["a"].yaw == np.pi


def test_yaml_round_trip_of_wall_along_bound(tmp_path: Path) -> None:
    # A 24 m wall rotated to run along the left edge, touching x = 0 exactly.
    w = World("hall", (0.0, 0.0, 10.0, 30.0), obstacles=(Box(0.5, 15.0, np.pi / 2, 24.0, 1.0),))
    loaded = load_world(w.save(tmp_path / "hall.yaml"))
    assert loaded == w


def test_yaml_wraps_yaws_on_load(tmp_path: Path) -> None:
    path = tmp_path / "w.yaml"
    doc = {
        "name": "w",
        "bounds": [0, 0, 10, 10],
        "obstacles": [{"center": [5, 5], "size": [1, 1], "yaw": 7.0}],
        "waypoints": {"a": [1, 1, 4.0]},
    }
    path.write_text(yaml.safe_dump(doc))
    w = load_world(path)
    assert w.waypoints["a"].yaw == pytest.approx(4.0 - 2 * np.pi)
    assert w.obstacles[0].yaw == pytest.approx(7.0 - 2 * np.pi)
    assert w.obstacles[0].kind == "obstacle"
    assert w.wall_height_m == 2.0


def test_malformed_yaml_names_file_and_line(tmp_path: Path) -> None:
    path = tmp_path / "broken.yaml"
    path.write_text("name: w\nbounds: [0, 0, 10, 10]\n  wall_height_m: 2.0\n")
    with pytest.raises(InputError, match="malformed YAML at line 3") as info:
        load_world(path)
    assert info.value.source == str(path)
    assert str(path) in str(info.value)


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nope.yaml"
    with pytest.raises(InputError, match="file not found") as info:
        load_world(path)
    assert info.value.source == str(path)
    assert str(path) in str(info.value)


def test_directory_is_not_a_world_file(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="file not found"):
        load_world(tmp_path)


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "w.yaml"
    path.write_text(text)
    return path


GOOD = "name: w\nbounds: [0, 0, 10, 10]\n"


@pytest.mark.parametrize(
    ("text", "field"),
    [
        (GOOD + "colour: red\n", "colour"),  # unknown key
        (GOOD + "obstacles:\n  - {center: [5, 5], size: [1, 1], color: red}\n", "obstacles.0"),
        ("name: w\nbounds: [0, 0, 10]\n", "bounds"),  # three numbers
        ("name: w\nbounds: [0, 0, 10, 10, 3]\n", "bounds"),  # five numbers
        ("name: w\nbounds: wide\n", "bounds"),
        (GOOD + "obstacles:\n  - {center: [5, 5], size: big}\n", "obstacles.0.size"),
        (GOOD + "obstacles:\n  - {center: [5, 5], size: [1, x]}\n", "obstacles.0.size"),
        (GOOD + "obstacles:\n  - {size: [1, 1]}\n", "obstacles.0.center"),
        (GOOD + "wall_height_m: tall\n", "wall_height_m"),
        (GOOD + "routes: {r: 3}\n", "routes.r"),
        (GOOD + "pairs: [[a, b, c]]\n", "pairs.0"),
        ("bounds: [0, 0, 10, 10]\n", "name"),  # required key missing
        (GOOD + "waypoints: {a: [1, 1, .nan]}\n", "waypoints.a"),
        (GOOD + "waypoints: {a: [.nan, 1, 0]}\n", "waypoints.a"),
        (GOOD + "waypoints: {a: [1, .inf, 0]}\n", "waypoints.a"),
        ("name: w\nbounds: [0, 0, .nan, 10]\n", "bounds"),
        (GOOD + "obstacles:\n  - {center: [5, 5], size: [1, 1], yaw: .nan}\n", "obstacles.0"),
        ("", "(document)"),  # empty file
        ("- just\n- a list\n", "(document)"),
    ],
)
def test_bad_yaml_names_file_and_field(tmp_path: Path, text: str, field: str) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(InputError) as info:
        load_world(path)
    exc = info.value
    assert exc.source == str(path)
    assert exc.field is not None
    # Pydantic may name the exact tuple item (``waypoints.a.2``); the field must be it or
    # lie under it.
    assert exc.field == field or exc.field.startswith(field + ".")
    assert str(path) in str(exc)
    assert f"field '{exc.field}'" in str(exc)


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("name: w\nbounds: [0, 0, 0, 10]\n", "bounds"),
        (GOOD + "obstacles:\n  - {center: [9.8, 5], size: [1, 1]}\n", "obstacles.0"),
        (
            GOOD + "obstacles:\n  - {center: [5, 5], size: [2, 2]}\nwaypoints: {a: [5, 5, 0]}\n",
            "waypoints.a",
        ),
        (GOOD + "waypoints: {a: [1, 1, 0]}\nroutes: {r: [a, b]}\n", "routes.r"),
        (GOOD + "waypoints: {a: [1, 1, 0]}\npairs: [[a, b]]\n", "pairs.0"),
    ],
)
def test_semantic_yaml_errors_name_the_file(tmp_path: Path, text: str, field: str) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(InputError) as info:
        load_world(path)
    assert info.value.source == str(path)
    assert_field(info.value, field)
    assert str(info.value).startswith(str(path))


def test_world_from_dict_without_source_has_no_source() -> None:
    with pytest.raises(InputError) as info:
        world_from_dict({"name": "w", "bounds": [0, 0, -1, 1]})
    assert info.value.source is None
    assert_field(info.value, "bounds")
