"""Localisers by name: the built-in ones, those registered at run time, and import strings.

The experiment spec's ``localiser.name`` (:class:`LocaliserSpec`) is one of

- a registered name: ``mcl`` (:class:`~testbed.localisation.mcl.MonteCarloLocalizer`,
  configured by the spec's ``mcl`` section), ``icp_ekf``
  (:class:`~testbed.localisation.icp_ekf.IcpEkfLocaliser`, section ``icp_ekf``), or a name a
  program added with :func:`register_localiser`;
- an import string ``package.module:Class`` or ``path/to/file.py:Class`` naming a class that
  implements :class:`~testbed.localisation.protocol.Localiser`. It is built as
  ``Class(grid, lidar, rng=rng, **options)`` with the robot's map
  (:class:`~worlds.grid.OccupancyGrid`), the lidar (:class:`~worlds.lidar.LidarSpec`), the
  run's localiser random stream and ``localiser.options``.

Every job that builds a localiser (``drive``, ``compare``, ``regress``, ``replay``, sweeps,
the gym env) goes through :func:`make_localiser`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import importlib.util
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import ValidationInfo, field_validator

from testbed.localisation.mcl import MonteCarloLocalizer
from testbed.localisation.protocol import Localiser, missing_methods
from worlds.config import stage
from worlds.errors import InputError
from worlds.grid import OccupancyGrid
from worlds.lidar import LidarSpec, Scan

if TYPE_CHECKING:
    from testbed.localisation.config import MCLConfig
    from testbed.localisation.icp_ekf import IcpEkfConfig


class LocaliserSections(Protocol):
    """The sections of the experiment spec that building a localiser reads.

    :class:`~testbed.experiments.spec.ExperimentConfig` has them; naming them here keeps
    this package below the spec that names its localiser (no import circle).
    """

    @property
    def lidar(self) -> LidarSpec: ...

    @property
    def mcl(self) -> MCLConfig: ...

    @property
    def icp_ekf(self) -> IcpEkfConfig: ...

    @property
    def localiser(self) -> LocaliserSpec: ...


# A built-in or registered localiser: ``factory(grid, config, rng)`` with the robot's map,
# the experiment spec (for the localiser's own section) and its random stream.
Factory = Callable[[OccupancyGrid, LocaliserSections, np.random.Generator], Localiser]


class MclLocaliser:
    """:class:`~testbed.localisation.mcl.MonteCarloLocalizer` behind the protocol.

    The filter's own ``update(odom_pose, scan)`` takes both at once: the odometry pose is
    held until the scan comes.

    Args:
        mcl: The filter.
    """

    def __init__(self, mcl: MonteCarloLocalizer) -> None:
        self.mcl = mcl
        self._odom: NDArray[np.float64] | None = None

    def reset(self, pose: ArrayLike, cov: ArrayLike) -> None:
        self.mcl.init_pose(pose, cov)
        self._odom = None

    def update_odometry(self, odom_pose: ArrayLike) -> None:
        self._odom = np.asarray(odom_pose, dtype=float)

    def update_scan(self, scan: Scan) -> bool:
        if self._odom is None:
            raise RuntimeError("update_odometry() must come before the first update_scan()")
        return self.mcl.update(self._odom, scan)

    def estimate(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return self.mcl.estimate()

    @property
    def particles(self) -> NDArray[np.float64]:
        """``(N, 3)`` particles, map frame (read-only)."""
        return self.mcl.particles

    def inject_gaussian(self, pose: ArrayLike, cov: ArrayLike, count: int, share: float) -> None:
        """Add particles around a pose (:meth:`MonteCarloLocalizer.inject_gaussian`)."""
        self.mcl.inject_gaussian(pose, cov, count, share)

    def log_likelihoods(self, poses: ArrayLike, scan: Scan) -> NDArray[np.float64]:
        """The filter's sensor model, ``log p(scan | pose)`` of many poses (for the
        introspection monitor, which then shares the filter's likelihood field)."""
        return self.mcl.log_likelihoods(poses, scan)


def _mcl(grid: OccupancyGrid, config: LocaliserSections, rng: np.random.Generator) -> Localiser:
    return MclLocaliser(MonteCarloLocalizer(grid, config.lidar, config.mcl, rng=rng))


def _icp_ekf(grid: OccupancyGrid, config: LocaliserSections, rng: np.random.Generator) -> Localiser:
    from testbed.localisation.icp_ekf import IcpEkfLocaliser

    return IcpEkfLocaliser(grid, config.lidar, config.icp_ekf)


_REGISTRY: dict[str, Factory] = {"mcl": _mcl, "icp_ekf": _icp_ekf}
# The names that ship with the testbed, each configured by its own spec section.
BUILTIN_LOCALISERS = tuple(_REGISTRY)


def register_localiser(name: str, factory: Factory) -> None:
    """Make ``name`` usable as ``localiser.name`` in this process.

    Args:
        name: A name without ``:`` (that is an import string).
        factory: ``factory(grid, config, rng) -> Localiser``.

    Raises:
        InputError: A name with ``:`` or one of the built-in names.
    """
    if ":" in name or name in BUILTIN_LOCALISERS:
        raise InputError(
            f"cannot register a localiser as {name!r}",
            hint=f"pick a name without ':' other than {', '.join(BUILTIN_LOCALISERS)}",
        )
    _REGISTRY[name] = factory


def localiser_names() -> tuple[str, ...]:
    """The registered names (the built-in ones first)."""
    return tuple(_REGISTRY)


def localiser_class(target: str) -> type:
    """The class an import string ``module:Class`` or ``file.py:Class`` names.

    Raises:
        ValueError: The module or file cannot be imported, has no such class, or the class
            does not implement :class:`~testbed.localisation.protocol.Localiser`.
    """
    module_name, _, class_name = target.rpartition(":")
    if not module_name or not class_name:
        raise ValueError(f"{target!r} is not an import string; write module:Class")
    try:
        module = _import(module_name)
    except Exception as exc:  # any failure of the user's module is the user's input
        raise ValueError(f"cannot import {module_name!r}: {type(exc).__name__}: {exc}") from None
    cls = getattr(module, class_name, None)
    if not isinstance(cls, type):
        raise ValueError(f"{module_name!r} has no class {class_name!r}")
    missing = missing_methods(cls)
    if missing:
        raise ValueError(
            f"{target} does not implement the localiser protocol: no {', '.join(missing)} "
            "(see testbed.localisation.protocol)"
        )
    return cls


def _import(module_name: str) -> Any:
    """A module by dotted name, or from a ``.py`` file (loaded once per process)."""
    if not module_name.endswith(".py"):
        return importlib.import_module(module_name)
    path = Path(module_name).resolve()
    key = "_testbed_localiser_" + hashlib.sha1(str(path).encode()).hexdigest()[:12]
    if key in sys.modules:
        return sys.modules[key]
    if not path.is_file():
        raise FileNotFoundError(f"no file {path}")
    spec = importlib.util.spec_from_file_location(key, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[key] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[key]
        raise
    return module


def check_localiser_name(name: str) -> str:
    """``name`` when it is registered or a valid import string.

    Raises:
        ValueError: Unknown name, or an import string that :func:`localiser_class` refuses.
    """
    if name in _REGISTRY:
        return name
    if ":" in name:
        localiser_class(name)
        return name
    raise ValueError(
        f"unknown localiser {name!r}; use one of {', '.join(_REGISTRY)} or an import "
        "string module:Class"
    )


@stage("localiser")
class LocaliserSpec:
    """Which localiser a run uses.

    Args:
        name: A registered name (``mcl``, ``icp_ekf``) or an import string
            ``module:Class`` / ``file.py:Class`` (see :mod:`testbed.localisation.registry`).
        options: Keyword arguments of a user class (``Class(grid, lidar, rng=rng,
            **options)``); the built-in localisers take their own sections (``mcl``,
            ``icp_ekf``) instead.
    """

    name: str = "mcl"
    options: dict[str, Any] = dataclasses.field(default_factory=dict)

    @field_validator("name")
    @classmethod
    def _known(cls, value: str) -> str:
        return check_localiser_name(value)

    @field_validator("options")
    @classmethod
    def _for_a_user_class(cls, value: dict[str, Any], info: ValidationInfo) -> dict[str, Any]:
        name = info.data.get("name")
        if value and name in BUILTIN_LOCALISERS:
            raise ValueError(
                f"the built-in localiser {name!r} takes no options; set its parameters in "
                f"the spec's {name!r} section"
            )
        return value

    def __hash__(self) -> int:  # the options are a dict: hash them as sorted JSON
        return hash((self.name, json.dumps(self.options, sort_keys=True, default=repr)))


def make_localiser(
    config: LocaliserSections, grid: OccupancyGrid, rng: np.random.Generator
) -> Localiser:
    """The localiser ``config.localiser`` names, on ``grid``, drawing from ``rng``.

    Raises:
        InputError: Unknown name, a class that does not implement the protocol, or options
            the class does not take (``localiser.name`` / ``localiser.options``).
    """
    spec = config.localiser
    name = spec.name
    if name in _REGISTRY:
        return _REGISTRY[name](grid, config, rng)
    cls = localiser_class(name)
    try:
        return cls(grid, config.lidar, rng=rng, **spec.options)
    except TypeError as exc:
        raise InputError(
            f"{name}(grid, lidar, rng=..., **options) failed: {exc}",
            field="localiser.options",
            hint="a user localiser is built as Class(grid, lidar, *, rng, **options)",
        ) from None
