"""Typed stage configurations: frozen, strict, and errors that name the dotted field.

Every stage of the testbed (lidar, robot, odometry, localiser, controller, planner, cost
map, ...) is configured by one frozen pydantic dataclass made with :func:`stage`. Such a
class is constructed with plain values (``LidarSpec(beams=60)``), compares and hashes by
value, works with :func:`dataclasses.replace` and :func:`dataclasses.asdict`, rejects
unknown keys, wrong types (``beams: sixty``, ``seed: true``) and non-finite numbers, and
raises :class:`~worlds.errors.InputError` naming ``section.field``. Composed classes
validate nested mappings, so one YAML document becomes one typed tree with
:func:`from_mapping`, and goes back to YAML types with :func:`to_plain`.

The scalar types below carry the usual rules (``PositiveFloat``: a finite number > 0,
ints accepted; ``Count``: an integer >= 1, bools and floats refused) so a stage declares
its ranges in its annotations instead of in hand-written checks.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Annotated, Any, TypeVar

from pydantic import ConfigDict, Field, Strict, TypeAdapter, ValidationError
from pydantic.dataclasses import dataclass as pydantic_dataclass

from worlds.errors import InputError

T = TypeVar("T")

# Unknown keys are errors (a typo is reported, not ignored); NaN and infinity are refused;
# defaults are validated too, so a rule between two fields holds whichever one was given.
STAGE_CONFIG = ConfigDict(extra="forbid", allow_inf_nan=False, validate_default=True)

# A real number (ints accepted, bools and strings refused).
Real = Annotated[float, Strict()]
PositiveFloat = Annotated[float, Strict(), Field(gt=0.0)]
NonNegativeFloat = Annotated[float, Strict(), Field(ge=0.0)]
Probability = Annotated[float, Strict(), Field(ge=0.0, le=1.0)]
# An integer (bools and floats refused).
Integer = Annotated[int, Strict()]
Count = Annotated[int, Strict(), Field(ge=1)]
NonNegativeInt = Annotated[int, Strict(), Field(ge=0)]
Flag = Annotated[bool, Strict()]


def stage(section: str) -> Callable[[type[T]], type[T]]:
    """Make a class a frozen pydantic dataclass whose errors name ``section.field``.

    Args:
        section: The key of this stage in the experiment spec (``lidar``, ``mcl``, ...);
            ``""`` for the root.
    """

    def make(cls: type[T]) -> type[T]:
        built = pydantic_dataclass(frozen=True, config=STAGE_CONFIG)(cls)
        validated_init = built.__init__

        @functools.wraps(validated_init)
        def __init__(self: Any, *args: Any, **kwargs: Any) -> None:
            try:
                validated_init(self, *args, **kwargs)
            except ValidationError as exc:
                raise InputError.from_validation(exc, prefix=section) from None

        built.__init__ = __init__  # type: ignore[method-assign]
        built.SECTION = section  # type: ignore[attr-defined]
        return built

    return make


def from_mapping(
    cls: type[T],
    values: Any,
    base: T | None = None,
    source: str | Path | None = None,
) -> T:
    """A typed config from a mapping (a YAML document): ``base`` with ``values`` merged in.

    Nested sections merge key by key, so ``{"lidar": {"beams": 90}}`` keeps the rest of
    ``base``'s lidar. Dotted keys (``{"lidar.max_range_m": 6}``) address nested fields.

    Args:
        cls: A class made with :func:`stage`.
        values: The mapping.
        base: The config the values change; ``cls()`` if ``None``.
        source: The file the values came from, named in errors.

    Raises:
        InputError: An unknown key, a wrong type or an out-of-range value, naming the
            file and the dotted field.
    """
    section = getattr(cls, "SECTION", "")
    if not isinstance(values, Mapping):
        raise InputError(f"must be a mapping, got {values!r}", source=source, field=section or None)
    start = to_plain(cls() if base is None else base, mode="python")
    try:
        return _adapter(cls).validate_python(merge(start, expand_dotted(values)))
    except ValidationError as exc:
        raise InputError.from_validation(exc, source, prefix=section) from None


def to_plain(config: Any, mode: str = "json") -> dict[str, Any]:
    """A config as plain types: ``json`` mode gives YAML/JSON types (lists, not tuples)."""
    return _adapter(type(config)).dump_python(config, mode=mode)


def merge(base: Mapping[str, Any], changes: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``changes`` applied, nested mappings merged key by key (new dicts)."""
    out = dict(base)
    for key, value in changes.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out


def expand_dotted(values: Mapping[str, Any]) -> dict[str, Any]:
    """``{"lidar.beams": 90}`` as ``{"lidar": {"beams": 90}}``, at every level (new dicts)."""
    out: dict[str, Any] = {}
    for key, value in values.items():
        head, _, rest = str(key).partition(".")
        nested = {rest: value} if rest else value
        if isinstance(nested, Mapping):
            nested = expand_dotted(nested)
            if isinstance(out.get(head), Mapping):
                nested = merge(out[head], nested)
        out[head] = nested
    return out


@functools.cache
def _adapter(cls: type) -> TypeAdapter[Any]:
    return TypeAdapter(cls)
