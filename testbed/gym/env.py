"""A Gymnasium environment for goal reaching on lidar, with localisation risk as a cost.

:class:`NavigationEnv` is thin over the simulator: an action becomes a velocity command
for :class:`~testbed.sim.simulator.Simulator`, the simulator's PyBullet lidar becomes the
observation, and a localiser (ground truth, or
:class:`~testbed.localisation.mcl.MonteCarloLocalizer`
in the loop) supplies the pose the observation is expressed in. Registered ids (after
``import testbed``): ``testbed/Warehouse-v0``, ``testbed/Corridor-v0`` and
``testbed/World-v0`` (``world=`` a name, generator spec, YAML path or
:class:`~worlds.world.World`; the warehouse by default).

**Action**: ``Box([-1, -1], [1, 1], float32)``, ``(v / max_speed_mps, w / max_turn_radps)``:
forward speed (negative reverses) and counter-clockwise turn rate, normalised; values
outside are clipped. Each step holds the command for ``dt_s``.

**Observation**: a flat ``Box(float32)`` of ``B + 5`` values in ``[0, 1]`` or ``[-1, 1]``,
``B = lidar.beams``:

====================  ======================================================================
``obs[:B]``           lidar ranges / ``max_range_m``, beam ``i`` at ``lidar.angles()[i]``;
                      no return and dropped beams read 1
``obs[B]``            distance to the goal from the *estimate*, / the world's diagonal
``obs[B+1:B+3]``      cos and sin of the goal's bearing in the estimated robot frame
``obs[B+3]``          the estimate's worst-direction position std / :data:`UNCERTAINTY_SCALE_M`
``obs[B+4]``          the estimate's heading std / pi
====================  ======================================================================

(the last two are 0 with ground-truth localisation, and clipped at 1).

**Reward**: ``progress_reward * (d_before - d_after)`` (true distance to the goal, m)
``- time_penalty`` every step, ``+ goal_reward`` on reaching the goal (true position
within ``goal_radius_m``), ``- collision_penalty`` on a collision (the motion is blocked,
see :meth:`Simulator.step <testbed.sim.simulator.Simulator.step>`) or on leaving the world's bounds.
**terminated** on goal, collision or leaving the bounds; **truncated** by the registered
``max_episode_steps`` (the :class:`~gymnasium.wrappers.TimeLimit` wrapper).

**Cost** (``info["cost"]``, Safety-Gymnasium's convention for a standard 5-tuple env, so
safe-RL libraries can constrain its expected sum; :class:`CostTuple` gives their 6-tuple):
with ``cost="error"`` (the default) the indicator ``1.0`` when the localisation error
exceeds ``error_threshold_m``, else ``0.0`` (always 0 with ground-truth localisation);
with ``cost="layer"`` the value of a cost layer at the *true* position, e.g. the
alignability cost map (low alignability, high cost): a :class:`CostLayer` (values in
``[0, 1]`` on a grid geometry), a plain ``(H, W)`` array in ``[0, 1]`` on the env's own
occupancy grid (:attr:`NavigationEnv.grid`), or a callable ``(N, 2) xy -> (N,)`` costs.

**Info** every step: ``cost``, ``localisation_error_m``, ``heading_error_rad``,
``distance_to_goal_m``, ``is_success``, ``collided``, ``pose_true``, ``pose_estimate``,
``n_particles`` (0 with ground truth) and, when a cost layer is given, ``layer_cost``
(the layer at the true position, whichever ``cost`` mode).

**Episodes**: start and goal are drawn from ``np_random`` (so from the ``reset`` seed):
uniform over the cells of the largest connected free region whose distance to the nearest
obstacle is at least ``spawn_clearance_m``, goal at least ``min_goal_distance_m`` from the
start (so the goal is reachable), start yaw uniform. ``reset(options=...)`` fixes them:
``{"start": (x, y, yaw) or waypoint name, "goal": (x, y) or (x, y, yaw) or waypoint name,
"path": (K, 2) planned path, drawn by render() only}``. The simulator's lidar and odometry
noise and the filter are seeded from the same draw, so a seed reproduces an episode
bit for bit.

**Speed**: with ground truth and 60 beams, one step is a PyBullet collision check and one
``rayTestBatch`` of 60 rays (see ``benchmarks/bench_env.py``). Worlds given by name are
resolved and rasterised once per process (:func:`world_assets`).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from functools import lru_cache, partial
from pathlib import Path
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from testbed.experiments.runner import MCL_STREAM_KEY
from testbed.gym.render import Canvas, make_canvas, render_frame
from testbed.localisation.mcl import MCLConfig, MonteCarloLocalizer
from testbed.records import config_from_dict
from testbed.sim.motion import OdometryNoise
from testbed.sim.simulator import RobotSpec, Simulator
from worlds.catalog import resolve_world
from worlds.errors import InputError
from worlds.grid import OccupancyGrid
from worlds.lidar import LidarSpec, Scan
from worlds.records import frozen_array
from worlds.se2 import compose, relative, wrap_scalar
from worlds.world import World

LOCALISATION_MODES = ("ground_truth", "mcl")
COST_MODES = ("error", "layer")
RESET_OPTIONS = ("start", "goal", "path")

# Number of observation entries after the lidar ranges (goal distance, cos, sin, two stds).
OBS_EXTRA = 5
# A position std of this many metres saturates the uncertainty entry of the observation:
# beyond it the robot is lost, and how lost no longer matters to a policy (m).
UNCERTAINTY_SCALE_M = 2.0
# Goal candidates drawn at once by :func:`sample_start_goal` before it falls back to
# measuring every spawn cell.
GOAL_DRAWS = 64
# Episode seeds drawn from np_random are below this (SeedSequence takes any int).
_EPISODE_SEED_LIMIT = 2**63
# Worlds given by name whose assets are kept per process.
_ASSET_CACHE_SIZE = 8

# A cost over world points: ``(N, 2)`` metres -> ``(N,)`` costs in [0, 1].
CostFunction = Callable[[NDArray[np.float64]], ArrayLike]


# The nested sections of :class:`NavEnvConfig` and their types.
_SECTIONS = {"lidar": LidarSpec, "robot": RobotSpec, "odometry": OdometryNoise, "mcl": MCLConfig}


def _default_lidar() -> LidarSpec:
    """A 12 m lidar with 2 cm noise and 60 beams (nav2 AMCL's ``max_beams``): shorter and
    sparser than the experiment's 30 m, 360-beam scanner, so steps stay cheap."""
    return LidarSpec(beams=60, max_range_m=12.0, range_noise_std_m=0.02)


@dataclass(frozen=True)
class NavEnvConfig:
    """Everything a :class:`NavigationEnv` depends on besides the world and a cost layer.

    Args:
        localisation: ``ground_truth`` (the estimate is the true pose: fast, for RL) or
            ``mcl`` (Monte Carlo localisation on the scans and the noisy odometry: the
            estimate is the filter mean carried forward by odometry between updates).
        lidar: The simulated lidar; its beams are the observation's ranges.
        robot: Footprint and sensor mount.
        odometry: The simulator's odometry noise (what MCL has to cope with).
        mcl: Filter parameters (``min_particles`` / ``max_particles`` set the particles).
        init_std: Std ``(x_m, y_m, yaw_rad)`` of the initial particle cloud around the start.
        grid_resolution_m: Cell size of the robot's map (m): MCL's likelihood field, the
            spawn region and the default cost-layer geometry.
        dt_s: Control period (s); each step holds the command this long.
        max_speed_mps: Speed of action ``v = +-1`` (m/s).
        max_turn_radps: Turn rate of action ``w = +-1`` (rad/s).
        goal_radius_m: The goal is reached when the true position is this close (m).
        min_goal_distance_m: Random goals are at least this far from the start (m).
        spawn_clearance_m: Random starts and goals are at cells at least this far from
            the nearest occupied cell (m); more than the robot radius plus two cells.
        progress_reward: Reward per metre of progress towards the goal.
        time_penalty: Subtracted every step.
        goal_reward: Added when the goal is reached.
        collision_penalty: Subtracted on a collision or leaving the bounds.
        cost: ``error`` (indicator of a localisation error above ``error_threshold_m``)
            or ``layer`` (a cost layer at the true position; needs ``cost_layer``).
        error_threshold_m: Localisation error (m) above which ``cost="error"`` is 1.
        render_pixels_per_m: Scale of ``render()`` frames (px / m).
    """

    localisation: str = "ground_truth"
    lidar: LidarSpec = field(default_factory=_default_lidar)
    robot: RobotSpec = field(default_factory=RobotSpec)
    odometry: OdometryNoise = field(default_factory=OdometryNoise)
    mcl: MCLConfig = field(default_factory=MCLConfig)
    init_std: tuple[float, float, float] = (0.1, 0.1, 0.05)
    grid_resolution_m: float = 0.05
    dt_s: float = 0.1
    max_speed_mps: float = 1.0
    max_turn_radps: float = 1.5
    goal_radius_m: float = 0.5
    min_goal_distance_m: float = 3.0
    spawn_clearance_m: float = 0.5
    progress_reward: float = 1.0
    time_penalty: float = 0.01
    goal_reward: float = 10.0
    collision_penalty: float = 10.0
    cost: str = "error"
    error_threshold_m: float = 0.3
    render_pixels_per_m: float = 16.0

    def __post_init__(self) -> None:
        if self.localisation not in LOCALISATION_MODES:
            _fail("localisation", f"unknown mode {self.localisation!r}", LOCALISATION_MODES)
        if self.cost not in COST_MODES:
            _fail("cost", f"unknown cost {self.cost!r}", COST_MODES)
        for name, kind in _SECTIONS.items():
            if not isinstance(getattr(self, name), kind):
                raise InputError(
                    f"must be a {kind.__name__} or a mapping of its fields, "
                    f"got {getattr(self, name)!r}",
                    field=f"env.{name}",
                )
        positive = (
            "grid_resolution_m",
            "dt_s",
            "max_speed_mps",
            "max_turn_radps",
            "goal_radius_m",
            "spawn_clearance_m",
            "error_threshold_m",
            "render_pixels_per_m",
        )
        non_negative = (
            "min_goal_distance_m",
            "progress_reward",
            "time_penalty",
            "goal_reward",
            "collision_penalty",
        )
        for name in (*positive, *non_negative):
            value = getattr(self, name)
            ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
            ok = ok and math.isfinite(value) and (value > 0 if name in positive else value >= 0)
            if not ok:
                rule = "> 0" if name in positive else ">= 0"
                raise InputError(
                    f"must be a finite number {rule}, got {value!r}", field=f"env.{name}"
                )
        std = tuple(float(s) for s in self.init_std)
        if len(std) != 3 or not all(math.isfinite(s) and s >= 0.0 for s in std):
            raise InputError(
                f"need three non-negative numbers, got {self.init_std!r}", field="env.init_std"
            )
        object.__setattr__(self, "init_std", std)
        floor = self.robot.radius_m + 2.0 * self.grid_resolution_m
        if self.spawn_clearance_m < floor:
            raise InputError(
                f"{self.spawn_clearance_m} m leaves no margin around a robot of radius "
                f"{self.robot.radius_m} m on a {self.grid_resolution_m} m grid",
                field="env.spawn_clearance_m",
                hint=f"use at least {floor:g} m",
            )

    @classmethod
    def from_dict(cls, values: Mapping[str, Any], base: NavEnvConfig | None = None) -> NavEnvConfig:
        """``base`` (the defaults if ``None``) with the fields in ``values`` replaced.

        A section (``lidar``, ``robot``, ``odometry``, ``mcl``) given as a mapping
        replaces only the parameters it names, so ``{"lidar": {"beams": 90}}`` keeps
        the rest of ``base``'s lidar.

        Raises:
            InputError: An unknown key (field ``env.<key>`` or ``<section>.<key>``) or a
                bad value.
        """
        base = cls() if base is None else base
        if not isinstance(values, Mapping):
            raise InputError(f"must be a mapping, got {values!r}", field="env")
        known = {f.name for f in fields(cls)}
        changes: dict[str, Any] = {}
        for key, value in values.items():
            if key not in known:
                raise InputError(
                    f"unknown env parameter {key!r}",
                    field=f"env.{key}",
                    hint=f"known parameters: {', '.join(sorted(known))}",
                )
            current = getattr(base, key)
            if key in _SECTIONS and isinstance(value, Mapping):
                value = config_from_dict(type(current), {**asdict(current), **value}, key)
            changes[key] = value
        return replace(base, **changes)

    @property
    def init_cov(self) -> NDArray[np.float64]:
        """``(3, 3)`` initial particle covariance (m^2, m^2, rad^2)."""
        return np.diag(np.square(self.init_std))


def _fail(name: str, problem: str, choices: tuple[str, ...]) -> None:
    raise InputError(problem, field=f"env.{name}", hint=f"use one of {', '.join(choices)}")


@dataclass(frozen=True, eq=False)
class CostLayer:
    """A cost in ``[0, 1]`` over the plane, sampled on a grid (e.g. an alignability cost map).

    Args:
        values: ``(H, W)`` costs in ``[0, 1]``, finite; ``values[iy, ix]`` with row 0 at
            the bottom, as :class:`~worlds.grid.OccupancyGrid` cells.
        resolution_m: Cell side (m).
        origin: ``(3,)`` world pose of the lower-left corner of cell ``(0, 0)``.
        outside: Cost of points outside the layer (unknown ground counts as risky).
    """

    values: NDArray[np.float64]
    resolution_m: float
    origin: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    outside: float = 1.0

    def __post_init__(self) -> None:
        values = np.asarray(self.values, dtype=float)
        if values.ndim != 2 or values.size == 0:
            raise InputError(
                f"must be a non-empty 2-D array, got {values.shape}", field="cost_layer"
            )
        if not np.all(np.isfinite(values)) or values.min() < 0.0 or values.max() > 1.0:
            raise InputError(
                "costs must be finite and lie in [0, 1]",
                field="cost_layer",
                hint="map the layer to [0, 1] first (e.g. with the alignability to_costmap)",
            )
        if not 0.0 <= self.outside <= 1.0:
            raise InputError(
                f"must lie in [0, 1], got {self.outside!r}", field="cost_layer.outside"
            )
        # The layer's geometry as an (empty) occupancy grid: its transforms are the grid's.
        frame = OccupancyGrid(np.zeros(values.shape, np.int8), self.resolution_m, self.origin)
        object.__setattr__(self, "values", frozen_array(values))
        object.__setattr__(self, "origin", frame.origin)
        object.__setattr__(self, "_frame", frame)

    @classmethod
    def on(cls, grid: OccupancyGrid, values: ArrayLike, outside: float = 1.0) -> CostLayer:
        """A layer with ``grid``'s geometry; ``values`` must have ``grid.shape``."""
        v = np.asarray(values, dtype=float)
        if v.shape != grid.shape:
            raise InputError(
                f"a {v.shape} cost array does not match the {grid.shape} grid",
                field="cost_layer",
                hint="give a CostLayer(values, resolution_m, origin) for another geometry",
            )
        return cls(v, grid.resolution_m, grid.origin, outside)

    def __call__(self, points_xy: ArrayLike) -> NDArray[np.float64]:
        """Costs at ``(N, 2)`` world points (m), ``(N,)``: the cell under each point."""
        frame: OccupancyGrid = self._frame  # type: ignore[attr-defined]
        cells = frame.world_to_cell(np.asarray(points_xy, dtype=float).reshape(-1, 2))
        ok = frame.in_bounds(cells)
        h, w = frame.shape
        ix = np.clip(cells[:, 0], 0, w - 1)
        iy = np.clip(cells[:, 1], 0, h - 1)
        return np.where(ok, self.values[iy, ix], self.outside)


@dataclass(frozen=True, eq=False)
class WorldAssets:
    """What every environment on one world shares: the world, its map, its spawn cells.

    Args:
        world: The world.
        grid: Its occupancy grid (the robot's map), distance field computed.
        spawn_xy: ``(M, 2)`` world centres of the cells random starts and goals are drawn
            from: the largest 8-connected region with at least the spawn clearance
            (empty if no cell has it).
    """

    world: World
    grid: OccupancyGrid
    spawn_xy: NDArray[np.float64]


def world_assets(world: str | Path | World, resolution_m: float, clearance_m: float) -> WorldAssets:
    """The world, its grid and its spawn cells; cached per process for worlds given by name.

    Args:
        world: A name, generator spec or YAML path (for
            :func:`~worlds.catalog.resolve_world`; cached, so a file edited while the
            process runs is not re-read), or a :class:`~worlds.world.World` (built anew).
        resolution_m: Grid cell size (m).
        clearance_m: Least distance of a spawn cell's centre to an occupied cell's (m).

    Raises:
        InputError: An unknown world.
    """
    if isinstance(world, World):
        return _build_assets(world, resolution_m, clearance_m)
    return _cached_assets(str(world), float(resolution_m), float(clearance_m))


@lru_cache(maxsize=_ASSET_CACHE_SIZE)
def _cached_assets(spec: str, resolution_m: float, clearance_m: float) -> WorldAssets:
    return _build_assets(resolve_world(spec), resolution_m, clearance_m)


def _build_assets(world: World, resolution_m: float, clearance_m: float) -> WorldAssets:
    grid = OccupancyGrid.from_world(world, resolution_m)
    clear = (grid.distance_field >= clearance_m) & grid.free
    labels, n = ndimage.label(clear, structure=np.ones((3, 3), bool))
    # No clear cell at all leaves no spawn cells; episodes then need start and goal options.
    largest = 1 + int(np.argmax(np.bincount(labels.ravel())[1:])) if n else -1
    iy, ix = np.nonzero(labels == largest)
    spawn = grid.cell_to_world(np.column_stack([ix, iy]))
    # The last row and column of cells may overhang the bounds.
    spawn = spawn[_inside_bounds(world, spawn)]
    return WorldAssets(world, grid, frozen_array(spawn))


def _inside_bounds(world: World, points_xy: NDArray[np.float64]) -> NDArray[np.bool_]:
    """``(N,)`` whether ``(N, 2)`` points lie inside the world's bounds (edges included)."""
    x0, y0, x1, y1 = world.bounds
    x, y = points_xy[:, 0], points_xy[:, 1]
    return (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)


def sample_start_goal(
    spawn_xy: NDArray[np.float64],
    min_distance_m: float,
    rng: np.random.Generator,
    start: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A random start pose and goal position from spawn cells.

    Args:
        spawn_xy: ``(M, 2)`` candidate positions, world frame (m).
        min_distance_m: Least start-to-goal distance (m).
        rng: The only source of randomness.
        start: ``(3,)`` a given start pose; only the goal is drawn then.

    Returns:
        ``(3,)`` start ``(x, y, yaw)`` (drawn: a spawn cell, uniform yaw), and ``(2,)``
        goal ``(x, y)``, uniform over the spawn cells ``min_distance_m`` from the start.

    Raises:
        InputError: No spawn cells, or none ``min_distance_m`` from the start.
    """
    if len(spawn_xy) == 0:
        raise InputError(
            "no free cell is spawn_clearance_m from every obstacle",
            field="env.spawn_clearance_m",
            hint="lower spawn_clearance_m or give start and goal in the reset options",
        )
    if start is None:
        start_xy = spawn_xy[rng.integers(len(spawn_xy))]
        start = np.array([start_xy[0], start_xy[1], rng.uniform(-math.pi, math.pi)])
    start_xy = start[:2]
    # Rejection sampling: the first of a few uniform draws that is far enough is uniform
    # over the far cells, without measuring the distance to all of them (~1e5 cells).
    drawn = spawn_xy[rng.integers(len(spawn_xy), size=GOAL_DRAWS)]
    far = np.flatnonzero(np.hypot(*(drawn - start_xy).T) >= min_distance_m)
    if len(far):
        goal = drawn[far[0]]
    else:
        far = np.flatnonzero(np.hypot(*(spawn_xy - start_xy).T) >= min_distance_m)
        if len(far) == 0:
            raise InputError(
                f"no spawn cell is {min_distance_m} m from the start",
                field="env.min_goal_distance_m",
                hint="lower min_goal_distance_m or use a larger world",
            )
        goal = spawn_xy[far[rng.integers(len(far))]]
    return np.array(start, dtype=float), np.array(goal, dtype=float)


def observation(
    ranges_m: NDArray[np.float64],
    max_range_m: float,
    pose_estimate: NDArray[np.float64],
    cov: NDArray[np.float64],
    goal_xy: NDArray[np.float64],
    distance_scale_m: float,
) -> NDArray[np.float32]:
    """The flat observation (see the module docstring for the layout).

    Args:
        ranges_m: ``(B,)`` lidar ranges (m); ``inf`` no return, ``nan`` dropped.
        max_range_m: The lidar's maximum range (m).
        pose_estimate: ``(3,)`` estimated pose, world frame (m, m, rad).
        cov: ``(3, 3)`` covariance of the estimate (m^2, rad^2).
        goal_xy: ``(2,)`` goal, world frame (m).
        distance_scale_m: Goal distances are divided by this and clipped to 1 (m).

    Returns:
        ``(B + 5,)`` float32, a new array.
    """
    n = len(ranges_m)
    out = np.empty(n + OBS_EXTRA, np.float32)
    # fmin ignores nan, so no-returns (inf) and dropped beams (nan) both read max range.
    out[:n] = np.fmin(ranges_m, max_range_m) / max_range_m
    x, y, yaw = pose_estimate.tolist()
    dx, dy = float(goal_xy[0]) - x, float(goal_xy[1]) - y
    c, s = math.cos(yaw), math.sin(yaw)
    bearing = math.atan2(-s * dx + c * dy, c * dx + s * dy)
    (a, b, _), (_, d, _), (_, _, var_yaw) = cov.tolist()
    worst_var = 0.5 * (a + d) + math.sqrt(0.25 * (a - d) ** 2 + b * b)
    out[n:] = (
        min(math.hypot(dx, dy) / distance_scale_m, 1.0),
        math.cos(bearing),
        math.sin(bearing),
        min(math.sqrt(max(worst_var, 0.0)) / UNCERTAINTY_SCALE_M, 1.0),
        min(math.sqrt(max(var_yaw, 0.0)) / math.pi, 1.0),
    )
    return out


class NavigationEnv(gym.Env[NDArray[np.float32], NDArray[np.float32]]):
    """Reach a goal in a simulated world on lidar, with localisation risk as a cost.

    See the module docstring for spaces, reward, cost, info and reset options. One
    PyBullet client per environment, released by :meth:`close`.

    Args:
        world: A world name, generator spec, YAML path or :class:`~worlds.world.World`.
        config: A :class:`NavEnvConfig` or a mapping of its fields; defaults if ``None``.
        cost_layer: A :class:`CostLayer`, an ``(H, W)`` array on :attr:`grid`'s
            geometry, or a callable ``(N, 2) -> (N,)``, values in ``[0, 1]``.
        render_mode: ``None`` or ``"rgb_array"``.
        **overrides: Fields of :class:`NavEnvConfig` replacing those of ``config``
            (so ``gymnasium.make(id, localisation="mcl")`` works).

    Raises:
        InputError: Unknown world, bad configuration or cost layer.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}  # noqa: RUF012 (gymnasium API)

    def __init__(
        self,
        world: str | Path | World = "warehouse",
        config: NavEnvConfig | Mapping[str, Any] | None = None,
        cost_layer: CostLayer | ArrayLike | CostFunction | None = None,
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        cfg = _resolve_config(config, overrides)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise InputError(
                f"unknown render mode {render_mode!r}",
                field="render_mode",
                hint="use rgb_array or None",
            )
        self.config = cfg
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": 1.0 / cfg.dt_s}
        assets = world_assets(world, cfg.grid_resolution_m, cfg.spawn_clearance_m)
        self.world = assets.world
        self.grid = assets.grid
        self._spawn_xy = assets.spawn_xy
        self._layer = _as_cost_function(cost_layer, self.grid)
        if cfg.cost == "layer" and self._layer is None:
            raise InputError(
                "cost 'layer' needs a cost layer", field="env.cost", hint="pass cost_layer=..."
            )
        x0, y0, x1, y1 = self.world.bounds
        self._diagonal_m = math.hypot(x1 - x0, y1 - y0)
        n = cfg.lidar.beams
        low = np.concatenate([np.zeros(n + 1), [-1.0, -1.0, 0.0, 0.0]]).astype(np.float32)
        self.observation_space = gym.spaces.Box(low, np.ones(n + OBS_EXTRA, np.float32))
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._sim = Simulator(self.world, cfg.lidar, cfg.robot, cfg.odometry)
        self._canvas: Canvas | None = None
        self._mcl: MonteCarloLocalizer | None = None
        self._goal = np.zeros(2)
        self._path: NDArray[np.float64] | None = None
        self._trail: list[NDArray[np.float64]] = []
        self._steps = 0
        self._scan: Scan | None = None
        self._distance = math.inf
        self._pose = np.zeros(3)
        self._estimate = np.zeros(3)
        self._cov = np.zeros((3, 3))
        self._anchor_mean = np.zeros(3)
        self._anchor_odom = np.zeros(3)

    # -------------------------------------------------------------------- episodes

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Start an episode; see the module docstring for ``options``."""
        super().reset(seed=seed)
        start, goal, path = self._episode(options or {})
        episode_seed = int(self.np_random.integers(_EPISODE_SEED_LIMIT))
        self._pose = self._sim.reset(start, seed=episode_seed)
        self._goal, self._path = goal, path
        self._steps = 0
        scan = self._sim.scan(0.0)
        if self.config.localisation == "mcl":
            rng = np.random.default_rng(
                np.random.SeedSequence(episode_seed, spawn_key=(MCL_STREAM_KEY,))
            )
            self._mcl = MonteCarloLocalizer(self.grid, self.config.lidar, self.config.mcl, rng=rng)
            self._mcl.init_pose(start, self.config.init_cov)
        self._scan = scan
        self._localise(self._sim.odom_pose, scan, first=True)
        self._trail = [self._pose[:2].copy()]
        self._distance = self._distance_to_goal()
        return self._observe(), self._info(collided=False)

    def step(
        self, action: ArrayLike
    ) -> tuple[NDArray[np.float32], SupportsFloat, bool, bool, dict[str, Any]]:
        """Drive one control period; see the module docstring for reward and flags."""
        if not self._trail:
            raise RuntimeError("call reset() before step()")
        a = np.asarray(action, dtype=float).reshape(-1)
        if a.shape != (2,) or not np.all(np.isfinite(a)):
            raise InputError(f"need two finite numbers (v, w), got {action!r}", field="action")
        a = np.clip(a, -1.0, 1.0)
        cfg = self.config
        result = self._sim.step(
            float(a[0]) * cfg.max_speed_mps, float(a[1]) * cfg.max_turn_radps, cfg.dt_s
        )
        self._steps += 1
        self._scan = self._sim.scan(self._steps * cfg.dt_s)
        self._pose = np.array(result.pose_true)
        self._localise(result.odom_pose, self._scan, first=False)
        self._trail.append(self._pose[:2].copy())
        x0, y0, x1, y1 = self.world.bounds
        x, y = self._pose[:2].tolist()
        collided = result.collided or not (x0 <= x <= x1 and y0 <= y <= y1)
        distance = self._distance_to_goal()
        reached = distance <= cfg.goal_radius_m
        reward = cfg.progress_reward * (self._distance - distance) - cfg.time_penalty
        reward += cfg.goal_reward * reached - cfg.collision_penalty * collided
        self._distance = distance
        return self._observe(), float(reward), reached or collided, False, self._info(collided)

    def _episode(
        self, options: Mapping[str, Any]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64] | None]:
        """Start pose, goal position and display path of an episode, from options or drawn."""
        unknown = set(options) - set(RESET_OPTIONS)
        if unknown:
            raise InputError(
                f"unknown reset option {sorted(unknown)[0]!r}",
                field=f"options.{sorted(unknown)[0]}",
                hint=f"known options: {', '.join(RESET_OPTIONS)}",
            )
        start = goal = None
        if options.get("start") is not None:
            start = self._option_pose(options["start"], "start", sizes=(3,))
        if options.get("goal") is not None:
            goal = self._option_pose(options["goal"], "goal", sizes=(2, 3))[:2]
        if start is None or goal is None:
            drawn_start, drawn_goal = sample_start_goal(
                self._spawn_xy, self.config.min_goal_distance_m, self.np_random, start
            )
            start = drawn_start if start is None else start
            goal = drawn_goal if goal is None else goal
        path = options.get("path")
        if path is not None:
            path = np.asarray(path, dtype=float)
            if path.ndim != 2 or path.shape[1] != 2 or not np.all(np.isfinite(path)):
                raise InputError(
                    f"must be finite (K, 2) points, got shape {path.shape}", field="options.path"
                )
        return start, goal, path

    def _option_pose(self, value: Any, name: str, sizes: tuple[int, ...]) -> NDArray[np.float64]:
        """A start or goal from options: a waypoint name or a pose; checked in free space."""
        field_name = f"options.{name}"
        if isinstance(value, str):
            if value not in self.world.waypoints:
                raise InputError(
                    f"unknown waypoint {value!r} in world {self.world.name!r}",
                    field=field_name,
                    hint=f"known waypoints: {', '.join(sorted(self.world.waypoints)) or 'none'}",
                )
            pose = self.world.waypoints[value].as_array()
        else:
            pose = np.asarray(value, dtype=float).reshape(-1)
            if pose.shape[0] not in sizes or not np.all(np.isfinite(pose)):
                want = " or ".join(f"{n} numbers" for n in sizes)
                raise InputError(f"need a waypoint name or {want}, got {value!r}", field=field_name)
        xy = pose[:2]
        if not self.world.free_mask(xy)[0] or self._sim.in_collision([*xy, 0.0])[0]:
            raise InputError(
                f"({xy[0]:g}, {xy[1]:g}) is outside the bounds or a robot of radius "
                f"{self.config.robot.radius_m} m there overlaps an obstacle",
                field=field_name,
                hint="choose a position in free space",
            )
        return pose

    # ---------------------------------------------------------------- localisation

    def _localise(self, odom_pose: NDArray[np.float64], scan: Scan, first: bool) -> None:
        """Update the estimate and its covariance from this step's odometry and scan.

        With MCL the estimate is the last filter mean carried forward by the odometry
        since that update, as nav2 publishes it through the map -> odom transform; the
        covariance is the filter's. ``first`` marks the episode's first scan, which only
        gives the filter its odometry origin.
        """
        if self._mcl is None:
            self._estimate = self._pose.copy()
            self._cov = np.zeros((3, 3))
            return
        if self._mcl.update(odom_pose, scan) or first:
            self._anchor_mean, self._cov = self._mcl.estimate()
            self._anchor_odom = np.array(odom_pose, dtype=float)
        self._estimate = compose(self._anchor_mean, relative(self._anchor_odom, odom_pose))

    @property
    def pose_estimate(self) -> NDArray[np.float64]:
        """``(3,)`` the localiser's current pose estimate, world frame (a copy)."""
        return np.array(self._estimate)

    @property
    def goal_xy(self) -> NDArray[np.float64]:
        """``(2,)`` the episode's goal, world frame (a copy)."""
        return np.array(self._goal)

    # ---------------------------------------------------------- observation, info

    def _distance_to_goal(self) -> float:
        return math.hypot(*(self._pose[:2] - self._goal).tolist())

    def _observe(self) -> NDArray[np.float32]:
        return observation(
            self._scan.ranges_m,
            self.config.lidar.max_range_m,
            self._estimate,
            self._cov,
            self._goal,
            self._diagonal_m,
        )

    def _info(self, collided: bool) -> dict[str, Any]:
        pose = self._pose.copy()
        # APE with evo's definitions (testbed.experiments.metrics.ape), for one pose without its
        # array checks, which would cost a fifth of a ground-truth step.
        error_m = math.hypot(*(self._estimate[:2] - pose[:2]))
        info: dict[str, Any] = {
            "localisation_error_m": error_m,
            "heading_error_rad": abs(wrap_scalar(float(self._estimate[2] - pose[2]))),
            "distance_to_goal_m": self._distance,
            "is_success": self._distance <= self.config.goal_radius_m,
            "collided": collided,
            "pose_true": pose,
            "pose_estimate": np.array(self._estimate),
            "n_particles": 0 if self._mcl is None else self._mcl.n_particles,
        }
        if self._layer is not None:
            info["layer_cost"] = float(_layer_costs(self._layer, pose[None, :2])[0])
        if self.config.cost == "layer":
            info["cost"] = info["layer_cost"]
        else:
            info["cost"] = float(error_m > self.config.error_threshold_m)
        return info

    # ----------------------------------------------------------- render and close

    def render(self) -> NDArray[np.uint8] | None:
        """An ``(H, W, 3)`` top-down frame in ``rgb_array`` mode; ``None`` otherwise."""
        if self.render_mode is None:
            gym.logger.warn(
                "render() without render_mode; make the env with render_mode='rgb_array'"
            )
            return None
        if not self._trail:
            raise RuntimeError("call reset() before render()")
        if self._canvas is None:
            layer = None if self._layer is None else partial(_layer_costs, self._layer)
            self._canvas = make_canvas(self.grid, self.config.render_pixels_per_m, layer)
        pose = self._pose.copy()
        return render_frame(
            self._canvas,
            pose,
            self.config.robot.radius_m,
            goal_xy=self._goal,
            goal_radius_m=self.config.goal_radius_m,
            pose_estimate=self._estimate if self._mcl is not None else None,
            hits_xy=self._scan.points_world(),
            trail_xy=np.array(self._trail),
            path_xy=self._path,
            particles_xy=None if self._mcl is None else self._mcl.particles[:, :2],
        )

    def close(self) -> None:
        """Release the PyBullet client; calling it again does nothing."""
        self._sim.close()
        super().close()


def _resolve_config(
    config: NavEnvConfig | Mapping[str, Any] | None, overrides: Mapping[str, Any]
) -> NavEnvConfig:
    """The config with keyword overrides applied (unknown keys fail with their name)."""
    if config is None or isinstance(config, NavEnvConfig):
        base = config
    elif isinstance(config, Mapping):
        base = NavEnvConfig.from_dict(config)
    else:
        raise InputError(f"must be a NavEnvConfig or a mapping, got {config!r}", field="config")
    return NavEnvConfig.from_dict(overrides, base)


def _as_cost_function(
    layer: CostLayer | ArrayLike | CostFunction | None, grid: OccupancyGrid
) -> CostFunction | None:
    """A cost layer argument as a function of world points (a plain array uses ``grid``)."""
    if layer is None or isinstance(layer, CostLayer):
        return layer
    if callable(layer):
        return layer
    return CostLayer.on(grid, layer)


def _layer_costs(layer: CostFunction, points_xy: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(N,)`` costs of a layer at ``(N, 2)`` world points, checked to lie in [0, 1]."""
    c = np.asarray(layer(points_xy), dtype=float).reshape(-1)
    if c.shape != (len(points_xy),) or not np.all((c >= 0.0) & (c <= 1.0)):
        raise InputError(
            "the cost layer must return one cost in [0, 1] per point",
            field="cost_layer",
            hint="clip or rescale it to [0, 1]",
        )
    return c


class CostTuple(gym.Wrapper):
    """Safety-Gymnasium's step API: ``(obs, reward, cost, terminated, truncated, info)``.

    The cost is ``info["cost"]``, which stays in ``info`` too.
    """

    def step(self, action: Any) -> tuple[Any, SupportsFloat, float, bool, bool, dict[str, Any]]:  # type: ignore[override]
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, float(info["cost"]), terminated, truncated, info


@dataclass(frozen=True)
class EpisodeResult:
    """One episode's totals.

    Args:
        steps: Steps taken.
        episode_return: Sum of rewards.
        episode_cost: Sum of ``info["cost"]``.
        success: The goal was reached.
        collided: The episode ended in a collision (or by leaving the bounds).
        truncated: The time limit ended it.
        max_error_m: Largest localisation error of the episode (m).
    """

    steps: int
    episode_return: float
    episode_cost: float
    success: bool
    collided: bool
    truncated: bool
    max_error_m: float


# A policy maps an observation to an action.
Policy = Callable[[NDArray[np.float32]], ArrayLike]


def run_episode(
    env: gym.Env, policy: Policy, seed: int | None = None, options: dict[str, Any] | None = None
) -> EpisodeResult:
    """Run one episode of ``policy`` to termination or truncation.

    Args:
        env: A (wrapped) :class:`NavigationEnv` with a time limit, or any env whose info
            carries ``cost``, ``is_success``, ``collided`` and ``localisation_error_m``.
        policy: Called with every observation; returns the action.
        seed: Seed of the episode's reset.
        options: Reset options.
    """
    obs, info = env.reset(seed=seed, options=options)
    steps, ret, cost, max_error = 0, 0.0, 0.0, info["localisation_error_m"]
    terminated = truncated = False
    while not (terminated or truncated):
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        steps += 1
        ret += float(reward)
        cost += float(info["cost"])
        max_error = max(max_error, info["localisation_error_m"])
    return EpisodeResult(
        steps=steps,
        episode_return=ret,
        episode_cost=cost,
        success=bool(info["is_success"]),
        collided=bool(info["collided"]),
        truncated=bool(truncated and not terminated),
        max_error_m=float(max_error),
    )
