"""A Gymnasium environment for goal reaching on lidar, with localisation risk as a cost.

:class:`NavigationEnv` is thin over the simulator: an action becomes a velocity command
for the one closed loop (:class:`~testbed.loop.ClosedLoop`: simulator, odometry,
localiser), the simulator's PyBullet lidar becomes the observation, and the localiser
(ground truth, or the spec's localiser: MCL, ICP-EKF or a user's class) supplies the
pose the observation is expressed in. Registered ids (after
``import testbed``): ``testbed/Warehouse-v0``, ``testbed/Corridor-v0`` and
``testbed/World-v0`` (``world=`` a name, generator spec, YAML path or
:class:`~worlds.world.World`; the config's ``world`` by default, the warehouse). The
configuration is :class:`~testbed.gym.config.NavEnvConfig`: the experiment spec's
sections plus the episode's.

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

**Reward**: ``progress_reward * (d_before - d_after)`` (true distance to the goal, m:
straight-line, or along free space with ``progress: geodesic``, where a step onto a cell
no path leaves earns no progress)
``- time_penalty`` every step, ``+ goal_reward`` on reaching the goal (true position
within ``goal_radius_m``), ``- collision_penalty`` on a collision (the motion is blocked,
see :meth:`Simulator.step <testbed.sim.simulator.Simulator.step>`) or on leaving the
world's bounds.
**terminated** on goal, collision or leaving the bounds; **truncated** by the registered
``max_episode_steps`` (the :class:`~gymnasium.wrappers.TimeLimit` wrapper).

**Cost** (``info["cost"]``, Safety-Gymnasium's convention for a standard 5-tuple env, so
safe-RL libraries can constrain its expected sum; :class:`~testbed.gym.wrappers.CostTuple`
gives their 6-tuple):
with ``cost="error"`` (the default) the indicator ``1.0`` when the localisation error
exceeds ``error_threshold_m``, else ``0.0`` (always 0 with ground-truth localisation);
with ``cost="layer"`` the value of a cost layer at the *true* position, e.g. the
alignability cost map (low alignability, high cost): a
:class:`~testbed.gym.cost_layer.CostLayer` (values in
``[0, 1]`` on a grid geometry), a plain ``(H, W)`` array in ``[0, 1]`` on the env's own
occupancy grid (:attr:`NavigationEnv.grid`), or a callable ``(N, 2) xy -> (N,)`` costs.

**Info** every step: ``cost``, ``localisation_error_m``, ``heading_error_rad``,
``distance_to_goal_m``, ``is_success``, ``collided``, ``pose_true``, ``pose_estimate``,
``n_particles`` (0 with ground truth), ``monitor_flag`` and ``monitor_risk`` (the
introspection monitor's flag and combined risk, :mod:`testbed.localisation.introspection`,
with ``monitor.enabled`` and MCL; ``False`` and 0 otherwise) and, when a cost layer is
given, ``layer_cost`` (the layer at the true position, whichever ``cost`` mode). With
``info="lean"`` only ``cost``, ``localisation_error_m``, ``is_success`` and ``collided``.
With ``actors:`` (people and forklifts, :mod:`testbed.sim.actors`), both also carry
``min_person_distance_m`` (the robot's disc to the nearest person's, ``inf`` with nobody)
and ``person_zone`` (:data:`testbed.experiments.social.ZONE_NAMES`: 0 none, 1 social, 2
personal, 3 intimate).

**Episodes**: start and goal are drawn from ``np_random`` (so from the ``reset`` seed):
uniform over the cells of the largest connected free region whose distance to the nearest
obstacle is at least ``spawn_clearance_m``, goal at least ``min_goal_distance_m`` from the
start (so the goal is reachable), start yaw uniform. ``reset(options=...)`` fixes them:
``{"start": (x, y, yaw) or waypoint name, "goal": (x, y) or (x, y, yaw) or waypoint name,
"path": (K, 2) planned path, drawn by render() only}``. The simulator's lidar and odometry
noise and the filter are seeded from the same draw, so a seed reproduces an episode
bit for bit.

**Speed**: with ground truth and 60 beams, one step is a PyBullet collision check and one
``rayTestBatch`` of 60 rays, or a grid cast with ``lidar.backend: grid | table`` (see
``benchmarks/bench_env.py``). Worlds are resolved and rasterised once per process
(:func:`~testbed.gym.spawn.world_assets`); many envs step fastest in
:class:`~testbed.gym.vector.NavigationVectorEnv` (``gymnasium.make_vec``'s default for
these ids), with ``info="lean"``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from functools import partial
from pathlib import Path
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from numpy.typing import ArrayLike, NDArray

from testbed.experiments.runner import build_monitor, localiser_rng
from testbed.experiments.social import nearest_person_gap, zone_index
from testbed.gym.config import NavEnvConfig
from testbed.gym.cost_layer import CostFunction, CostLayer, as_cost_function, layer_costs
from testbed.gym.geodesic import GeodesicDistance
from testbed.gym.observation import OBS_EXTRA, observation
from testbed.gym.render import Canvas, make_canvas, render_frame
from testbed.gym.spawn import sample_start_goal, world_assets
from testbed.localisation.introspection import IntrospectionMonitor
from testbed.localisation.protocol import Localiser, particle_count, particles_of
from testbed.localisation.registry import make_localiser
from testbed.loop import ClosedLoop, LoopStep
from testbed.sim.actor_set import build_actors
from testbed.sim.simulator import Simulator
from worlds.config import from_mapping
from worlds.errors import InputError
from worlds.se2 import wrap_scalar
from worlds.world import World

RESET_OPTIONS = ("start", "goal", "path")

# Episode seeds drawn from np_random are below this (SeedSequence takes any int).
_EPISODE_SEED_LIMIT = 2**63


class NavigationEnv(gym.Env[NDArray[np.float32], NDArray[np.float32]]):
    """Reach a goal in a simulated world on lidar, with localisation risk as a cost.

    See the module docstring for spaces, reward, cost, info and reset options. One
    PyBullet client per environment, released by :meth:`close`.

    Args:
        world: A world name, generator spec, YAML path or :class:`~worlds.world.World`;
            ``None`` is the config's ``world``.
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
        world: str | Path | World | None = None,
        config: NavEnvConfig | Mapping[str, Any] | None = None,
        cost_layer: CostLayer | ArrayLike | CostFunction | None = None,
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        cfg = resolve_config(config, overrides)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise InputError(
                f"unknown render mode {render_mode!r}",
                field="render_mode",
                hint="use rgb_array or None",
            )
        self.config = cfg
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": 1.0 / cfg.dt_s}
        world = cfg.world if world is None else world
        assets = world_assets(world, cfg.grid_resolution_m, cfg.spawn_clearance_m)
        self.world = assets.world
        self.grid = assets.grid
        self._spawn_xy = assets.spawn_xy
        self._layer = as_cost_function(cost_layer, self.grid)
        self._layer_at = _point_cost(self._layer)
        if cfg.cost == "layer" and self._layer is None:
            raise InputError(
                "cost 'layer' needs a cost layer", field="env.cost", hint="pass cost_layer=..."
            )
        x0, y0, x1, y1 = self.world.bounds
        self._diagonal_m = math.hypot(x1 - x0, y1 - y0)
        self.observation_space, self.action_space = spaces(cfg)
        crowd = build_actors(cfg.actors, self.world, self.grid, robot_radius_m=cfg.robot.radius_m)
        self._sim = Simulator(self.world, cfg.lidar, cfg.robot, cfg.odometry, actors=crowd)
        self._canvas: Canvas | None = None
        self._localiser: Localiser | None = None
        self._loop: ClosedLoop | None = None
        self._state: LoopStep | None = None
        self._goal = np.zeros(2)
        self._goal_xy = (0.0, 0.0)
        self._path: NDArray[np.float64] | None = None
        self._trail: list[NDArray[np.float64]] = []
        self._distance = math.inf
        geodesic = cfg.progress == "geodesic"
        self._geodesic = GeodesicDistance(self.grid, cfg.robot.radius_m) if geodesic else None
        self._potential = math.inf
        self._monitor: IntrospectionMonitor | None = None
        self._monitor_check: tuple[bool, float] = (False, 0.0)
        self._steps = 0

    # -------------------------------------------------------------------- episodes

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Start an episode; see the module docstring for ``options``."""
        super().reset(seed=seed)
        start, goal, path = self._episode(options or {})
        episode_seed = int(self.np_random.integers(_EPISODE_SEED_LIMIT))
        cfg = self.config
        self._goal, self._path = goal, path
        self._goal_xy = tuple(goal.tolist())
        self._localiser = None
        if cfg.localisation != "ground_truth":
            self._localiser = make_localiser(cfg, self.grid, localiser_rng(episode_seed))
        self._loop = ClosedLoop(self._sim, cfg.dt_s, self._localiser)
        self._state = self._loop.reset(start, cfg.init_cov, seed=episode_seed)
        self._trail = [self._state.pose_true[:2].copy()]
        self._distance = self._distance_to_goal()
        self._potential = self._distance
        if self._geodesic is not None:
            self._potential = self._geodesic.reset(goal, self._state.pose_true)
        if cfg.monitor.enabled and self._localiser is not None and self._monitor is None:
            self._monitor = build_monitor(cfg, self.grid, self._localiser)
        if self._monitor is not None:
            self._monitor.reset()
        self._steps = 0
        self._check_monitor()
        return self._observe(), self._info(collided=False)

    def _check_monitor(self) -> None:
        """Run the monitor on the period's steps; its flag holds in between."""
        if self._monitor is None or self._localiser is None:
            self._monitor_check = (False, 0.0)
        elif self._steps % self.config.monitor.period_steps == 0:
            s = self._state
            check = self._monitor.update(s.scan, s.estimate, s.cov)
            self._monitor_check = (check.flagged, check.risk)

    def step(
        self, action: ArrayLike
    ) -> tuple[NDArray[np.float32], SupportsFloat, bool, bool, dict[str, Any]]:
        """Drive one control period; see the module docstring for reward and flags."""
        if not self._trail:
            raise RuntimeError("call reset() before step()")
        v, w = _action(action)
        cfg = self.config
        state = self._state = self._loop.step(v * cfg.max_speed_mps, w * cfg.max_turn_radps)
        if self.render_mode is not None:  # the trail is drawn by render() only
            self._trail.append(state.pose_true[:2].copy())
        self._steps += 1
        self._check_monitor()
        pose = state.pose_true.tolist()
        x, y = pose[0], pose[1]
        x0, y0, x1, y1 = self.world.bounds
        collided = state.collided or not (x0 <= x <= x1 and y0 <= y <= y1)
        gx, gy = self._goal_xy
        distance = math.hypot(x - gx, y - gy)
        reached = distance <= cfg.goal_radius_m
        geodesic = self._geodesic
        potential = distance if geodesic is None else geodesic.at(x, y, self._potential)
        progress = self._potential - potential if math.isfinite(self._potential) else 0.0
        reward = cfg.progress_reward * progress - cfg.time_penalty
        reward += cfg.goal_reward * reached - cfg.collision_penalty * collided
        self._distance, self._potential = distance, potential
        info = self._info(collided, pose)
        return self._observe(), float(reward), reached or collided, False, info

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

    @property
    def pose_estimate(self) -> NDArray[np.float64]:
        """``(3,)`` the localiser's current pose estimate, world frame (a copy)."""
        return np.array(self._state.estimate)

    @property
    def goal_xy(self) -> NDArray[np.float64]:
        """``(2,)`` the episode's goal, world frame (a copy)."""
        return np.array(self._goal)

    # ---------------------------------------------------------- observation, info

    def _distance_to_goal(self) -> float:
        x, y, _ = self._state.pose_true.tolist()
        gx, gy = self._goal_xy
        return math.hypot(x - gx, y - gy)

    def _observe(self) -> NDArray[np.float32]:
        state = self._state
        return observation(
            state.scan.ranges_m,
            self.config.lidar.max_range_m,
            state.estimate,
            state.cov,
            self._goal,
            self._diagonal_m,
        )

    def _info(self, collided: bool, pose: list[float] | None = None) -> dict[str, Any]:
        """The step's info; ``pose`` is the true pose as floats when the caller has it."""
        state, cfg = self._state, self.config
        x, y, yaw = state.pose_true.tolist() if pose is None else pose
        if self._localiser is None:  # ground truth: the estimate is the true pose
            ex, ey, eyaw = x, y, yaw
        else:
            ex, ey, eyaw = state.estimate.tolist()
        # APE with evo's definitions (testbed.experiments.metrics.ape), for one pose without
        # its array checks, which would cost a fifth of a ground-truth step.
        error_m = math.hypot(ex - x, ey - y)
        layer_cost = None if self._layer_at is None else self._layer_at(x, y)
        cost = layer_cost if cfg.cost == "layer" else float(error_m > cfg.error_threshold_m)
        info: dict[str, Any] = {
            "cost": cost,
            "localisation_error_m": error_m,
            "is_success": self._distance <= cfg.goal_radius_m,
            "collided": collided,
        }
        if state.actors is not None:
            f = state.actors
            gap = nearest_person_gap(
                np.array([[x, y]]), f.people_xy[None], f.people_radius_m, cfg.robot.radius_m
            )[0]
            info.update(min_person_distance_m=float(gap), person_zone=zone_index(gap))
        if cfg.info == "lean":
            return info
        flag, risk = self._monitor_check
        info.update(
            heading_error_rad=abs(wrap_scalar(eyaw - yaw)),
            distance_to_goal_m=self._distance,
            pose_true=np.array(state.pose_true),
            pose_estimate=np.array(state.estimate),
            n_particles=particle_count(self._localiser),
            monitor_flag=flag,
            monitor_risk=risk,
        )
        if layer_cost is not None:
            info["layer_cost"] = layer_cost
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
            layer = None if self._layer is None else partial(layer_costs, self._layer)
            self._canvas = make_canvas(self.grid, self.config.render_pixels_per_m, layer)
        state = self._state
        pose = state.pose_true.copy()
        particles = particles_of(self._localiser)
        return render_frame(
            self._canvas,
            pose,
            self.config.robot.radius_m,
            goal_xy=self._goal,
            goal_radius_m=self.config.goal_radius_m,
            pose_estimate=state.estimate if self._localiser is not None else None,
            hits_xy=state.scan.points_world(),
            trail_xy=np.array(self._trail),
            path_xy=self._path,
            particles_xy=None if particles is None else particles[:, :2],
        )

    def close(self) -> None:
        """Release the PyBullet client; calling it again does nothing."""
        self._sim.close()
        super().close()


def spaces(config: NavEnvConfig) -> tuple[gym.spaces.Box, gym.spaces.Box]:
    """The observation and action spaces of an env with this configuration."""
    n = config.lidar.beams
    low = np.concatenate([np.zeros(n + 1), [-1.0, -1.0, 0.0, 0.0]]).astype(np.float32)
    observation_space = gym.spaces.Box(low, np.ones(n + OBS_EXTRA, np.float32))
    return observation_space, gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)


def info_fields(config: NavEnvConfig, has_layer: bool) -> dict[str, tuple[type, tuple[int, ...]]]:
    """The keys of every step's info, each with its value's dtype and shape.

    Args:
        config: The env's configuration (``info`` decides lean or full).
        has_layer: Whether the env has a cost layer (full infos then carry ``layer_cost``).
    """
    fields: dict[str, tuple[type, tuple[int, ...]]] = {
        "cost": (np.float64, ()),
        "localisation_error_m": (np.float64, ()),
        "is_success": (np.bool_, ()),
        "collided": (np.bool_, ()),
    }
    if config.actors.enabled:
        fields |= {"min_person_distance_m": (np.float64, ()), "person_zone": (np.int64, ())}
    if config.info == "lean":
        return fields
    fields |= {
        "heading_error_rad": (np.float64, ()),
        "distance_to_goal_m": (np.float64, ()),
        "pose_true": (np.float64, (3,)),
        "pose_estimate": (np.float64, (3,)),
        "n_particles": (np.int64, ()),
        "monitor_flag": (np.bool_, ()),
        "monitor_risk": (np.float64, ()),
    }
    if has_layer:
        fields["layer_cost"] = (np.float64, ())
    return fields


def _action(action: ArrayLike) -> tuple[float, float]:
    """A checked action as ``(v, w)`` floats clipped to ``[-1, 1]``."""
    if type(action) is np.ndarray and action.shape == (2,) and action.dtype.kind == "f":
        v, w = action.tolist()
    else:
        values = np.asarray(action, dtype=float).ravel().tolist()
        if len(values) != 2:
            raise InputError(f"need two finite numbers (v, w), got {action!r}", field="action")
        v, w = values
    # Comparisons with nan are false: this fails on nan and on infinities.
    if not (-math.inf < v < math.inf and -math.inf < w < math.inf):
        raise InputError(f"need two finite numbers (v, w), got {action!r}", field="action")
    return (
        -1.0 if v < -1.0 else 1.0 if v > 1.0 else v,
        -1.0 if w < -1.0 else 1.0 if w > 1.0 else w,
    )


def _point_cost(layer: CostFunction | None) -> Callable[[float, float], float] | None:
    """A cost layer as a function of one world point ``(x, y)`` (m)."""
    if layer is None:
        return None
    if isinstance(layer, CostLayer):
        return layer.at
    return lambda x, y: float(layer_costs(layer, np.array([[x, y]]))[0])


def resolve_config(
    config: NavEnvConfig | Mapping[str, Any] | None, overrides: Mapping[str, Any]
) -> NavEnvConfig:
    """The config with keyword overrides applied (unknown keys fail with their name)."""
    if config is None or isinstance(config, NavEnvConfig):
        base = config
    elif isinstance(config, Mapping):
        base = from_mapping(NavEnvConfig, config)
    else:
        raise InputError(f"must be a NavEnvConfig or a mapping, got {config!r}", field="config")
    return from_mapping(NavEnvConfig, overrides, base)
