"""Resolve what a user types for a world into a :class:`World`.

Everywhere a command takes a world, it accepts:

* a shipped world by name (``warehouse``, ``corridor``: the YAML files in ``worlds/data``);
* a generator with parameters (``warehouse:aisles=8,aisle_width=2.5,seed=3``);
* a world YAML file;
* a ROS ``map_server`` YAML file, whose occupied cells become box obstacles.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from worlds.errors import InputError
from worlds.generators import GENERATORS, generate
from worlds.grid import load_map
from worlds.world import World, load_world, read_yaml, world_from_dict

DATA_DIR = Path(__file__).parent / "data"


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
    if path.suffix in (".yaml", ".yml") or path.exists():
        doc = read_yaml(path)
        if isinstance(doc, dict) and "image" in doc:
            return load_map(path).to_world(name=path.stem)
        return world_from_dict(doc, source=path)
    known = ", ".join([*shipped, *(f"{g}:key=value,..." for g in GENERATORS)])
    raise InputError(
        f"unknown world {text!r}",
        field="world",
        hint=f"use one of {known}, or a path to a world or ROS map YAML",
    )
