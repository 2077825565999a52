"""Resolve what a user types for a world into a :class:`World`.

Everywhere a command takes a world, it accepts:

* a shipped world by name (``warehouse``, ``corridor``: the YAML files in ``worlds/data``);
* a generator with parameters (``warehouse:aisles=8,aisle_width=2.5,seed=3``);
* a world YAML file;
* a ROS ``map_server`` YAML file or a bare map image (read at :data:`IMAGE_RESOLUTION_M`),
  whose occupied cells become box obstacles and whose unknown space becomes solid boxes
  the lidar sees through (:meth:`~worlds.grid.OccupancyGrid.to_world`); free islands the
  main free space does not reach count as unknown (:func:`~worlds.grid.known_free_space`),
  and a places file beside the map (:mod:`worlds.places`) gives its waypoints, routes and
  pairs.

and everywhere a command takes a map (an :class:`OccupancyGrid`), :func:`resolve_grid`
accepts a ROS map YAML, a bare map image or any of the world specs above (rasterised).
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import yaml

from worlds.errors import InputError
from worlds.generators import GENERATORS, generate
from worlds.grid import (
    SAVE_FREE_THRESH,
    SAVE_OCCUPIED_THRESH,
    OccupancyGrid,
    known_free_space,
    load_image,
    load_map,
    surface_view,
)
from worlds.places import load_places, places_path
from worlds.world import World, load_world, read_yaml, world_from_dict

DATA_DIR = Path(__file__).parent / "data"
# Bare map images :func:`resolve_grid` reads with the map_server rule.
IMAGE_SUFFIXES = (".png", ".pgm", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
# map_server thresholds (free, occupied) of a bare image: the ROS defaults, except for
# images whose grey levels are known not to be map_server levels. intel_map.png (the data
# README): >= 250 free, 216-249 unknown, <= 215 occupied.
ROS_THRESHOLDS = (SAVE_FREE_THRESH, SAVE_OCCUPIED_THRESH)
IMAGE_THRESHOLDS = {"intel_map.png": (0.02, 0.155)}
# Cell size of a bare map image given as a world (m): the data README's value for the
# shared real maps, which have no YAML.
IMAGE_RESOLUTION_M = 0.05


def shipped_worlds() -> dict[str, Path]:
    """Shipped world files by name."""
    return {p.stem: p for p in sorted(DATA_DIR.glob("*.yaml"))}


def parse_generator_spec(spec: str) -> tuple[str, dict[str, object]]:
    """Split ``name:key=value,...`` into the generator name and typed parameters.

    Values are read as YAML scalars, so ``8`` is an int, ``2.5`` a float, ``true`` a bool.
    """
    name, _, rest = spec.partition(":")
    params: dict[str, object] = {}
    for item in filter(None, (s.strip() for s in rest.split(","))):
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise InputError(
                f"cannot read generator parameter {item!r}",
                source=spec,
                field=name,
                hint="write key=value pairs separated by commas, e.g. warehouse:aisles=8,seed=3",
            )
        try:
            params[key.strip()] = yaml.safe_load(value)
        except yaml.YAMLError:
            raise InputError(f"cannot read value {value!r}", source=spec, field=key) from None
    return name, params


def resolve_world(spec: str | Path) -> World:
    """Turn a world name, generator spec or file path into a :class:`World`."""
    text = str(spec)
    name = text.partition(":")[0]
    if ":" in text and name in GENERATORS:
        gen_name, params = parse_generator_spec(text)
        try:
            return generate(gen_name, **params)
        except InputError as exc:
            raise exc.within(text) from None
    shipped = shipped_worlds()
    if text in shipped:
        return load_world(shipped[text])
    path = Path(text)
    if path.suffix.lower() in IMAGE_SUFFIXES:
        return map_world(path)
    if path.suffix in (".yaml", ".yml") or path.exists():
        doc = read_yaml(path)
        if isinstance(doc, dict) and "image" in doc:
            return map_world(path)
        return world_from_dict(doc, source=path)
    known = ", ".join([*shipped, *(f"{g}:key=value,..." for g in GENERATORS)])
    raise InputError(
        f"unknown world {text!r}",
        field="world",
        hint=f"use one of {known}, or a path to a world or ROS map YAML",
    )


def map_world(path: str | Path) -> World:
    """The world of a ROS map YAML or a bare map image, with the places file beside it.

    Cached by path and modification times: every run of a comparison resolves its world.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError("file not found", source=p, hint="check the path")
    places = places_path(p)
    stamp = places.stat().st_mtime_ns if places.is_file() else None
    return _map_world(str(p.resolve()), p.stat().st_mtime_ns, stamp)


@lru_cache(maxsize=8)
def _map_world(path: str, _mtime_ns: int, _places_mtime_ns: int | None) -> World:
    p = Path(path)
    if p.suffix.lower() in IMAGE_SUFFIXES:
        _, grid = resolve_grid(p, IMAGE_RESOLUTION_M)
    else:
        grid = load_map(p)
    grid = known_free_space(grid)
    world = grid.to_world(name=p.stem)
    places = places_path(p)
    return load_places(places, grid).apply(world) if places.is_file() else world


def resolve_grid(
    spec: str | Path,
    resolution_m: float,
    free_thresh: float | None = None,
    occupied_thresh: float | None = None,
    solid_worlds: bool = False,
) -> tuple[str, OccupancyGrid]:
    """``(name, grid)`` of a ROS map YAML, a bare map image or a world spec (rasterised).

    Args:
        spec: The YAML or image path, or anything :func:`resolve_world` takes.
        resolution_m: Cell size of a bare image or a rasterised world (m).
        free_thresh, occupied_thresh: Thresholds of a bare image; ``None`` takes the
            image's entry of :data:`IMAGE_THRESHOLDS`, else :data:`ROS_THRESHOLDS`.
        solid_worlds: Keep a rasterised world's obstacles solid; by default their interiors
            are unknown (:func:`worlds.grid.surface_view`), as in a real map.
    """
    path = Path(spec)
    suffix = path.suffix.lower()
    if suffix in (".yaml", ".yml"):
        doc = read_yaml(path)
        if isinstance(doc, dict) and "image" in doc:
            return path.stem, load_map(path)
    elif suffix in IMAGE_SUFFIXES:
        free, occupied = IMAGE_THRESHOLDS.get(path.name, ROS_THRESHOLDS)
        grid = load_image(
            path,
            resolution_m,
            free_thresh=free if free_thresh is None else free_thresh,
            occupied_thresh=occupied if occupied_thresh is None else occupied_thresh,
        )
        return path.stem, grid
    world = resolve_world(spec)
    name = path.stem if suffix in (".yaml", ".yml") else world.name
    grid = OccupancyGrid.from_world(world, resolution_m)
    return name, grid if solid_worlds else surface_view(grid)
