"""The social-force model's step, compiled with numba: all people, one call a sub-step.

Accelerations (m/s^2, unit mass) as libpedsim and lightsfm compute them
(Moussaid, Helbing et al. 2009, "Experimental study of the behavioural mechanisms
underlying self-organization in human crowds"):

- desired: ``(v0 e - v) / tau`` toward the next waypoint, ``-v / tau`` with none;
- social, from each neighbour ``j`` within the neighbour radius: with ``e`` the unit vector
  from ``i`` to ``j``, ``t = lambda (v_i - v_j) + e``, ``B = gamma |t|`` and ``theta`` the
  signed angle from ``t`` to ``e``,
  ``f = -exp(-d/B - (n' B theta)^2) t_hat - sign(theta) exp(-d/B - (n B theta)^2) t_left``;
  ``theta = 0`` (a perfectly head-on pair) takes ``sign = +1`` where pedsim takes 0, so both
  step to their right instead of stopping nose to nose; a neighbour on the very same spot
  (closer than :data:`COINCIDENT_M`, a person and itself) exerts none;
- obstacle, from the nearest obstacle point at surface distance ``d - r``:
  ``exp(-(d - r) / sigma)`` away from it (walls through the map's distance field, read at
  the nearest cell; forklifts from the nearest point of the nearest box);
- group: coherence toward the group's centre (lightsfm's softened
  ``(tanh(dist - (size - 1) / 2) + 1) / 2``) and repulsion between overlapping members.

:func:`crowd_substep` sums them, integrates one explicit Euler sub-step (pedsim's
``Tagent::move``: ``v += h a``, ``|v| <= v0``, ``p += h v``) and puts back at contact a
disc the forces failed to keep off a wall or the robot. Loops over people and pairs run
compiled (``O(P M)`` for ``P`` people among ``M`` others); they follow the whole-array
numpy step they replaced operation for operation, so the two agree to rounding
(``tests/sim/test_social_force.py`` against ``tests/actor_reference.py``).

Every function takes ``(P, 2)`` positions and velocities in the world frame (m, m/s) and
returns new arrays; nothing edits its inputs.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

from testbed.sim.actor_config import SocialForceSpec
from testbed.sim.actor_geometry import box_nearest
from worlds.se2 import inverse

# Below this (m) two centres coincide and their direction is undefined: no force.
COINCIDENT_M = 1e-9
# Speeds below this (m/s) are not scaled down to the desired speed (no direction).
_STILL_MPS = 1e-12
# A sub-step pushes discs out of the walls twice: the second settles one pushed into a corner.
_WALL_PASSES = 2


class ForceConstants(NamedTuple):
    """:class:`~testbed.sim.actor_config.SocialForceSpec`'s numbers, as the kernels take
    them (see there for their meaning)."""

    tau_s: float
    lambda_importance: float
    gamma: float
    n: float
    n_prime: float
    force_desired: float
    force_social: float
    force_obstacle: float
    sigma_obstacle_m: float
    force_group_coherence: float
    force_group_repulsion: float
    neighbour_radius_m: float

    @classmethod
    def of(cls, spec: SocialForceSpec) -> ForceConstants:
        return cls(
            float(spec.relaxation_time_s),
            float(spec.lambda_importance),
            float(spec.gamma),
            float(spec.n),
            float(spec.n_prime),
            float(spec.force_desired),
            float(spec.force_social),
            float(spec.force_obstacle),
            float(spec.sigma_obstacle_m),
            float(spec.force_group_coherence),
            float(spec.force_group_repulsion),
            float(spec.neighbour_radius_m),
        )


@numba.njit(cache=True)
def desired_force(pos, vel, target, speed, walking, tau_s):
    """``(v0 e - v) / tau`` toward ``(P, 2)`` targets at ``(P,)`` desired speeds; ``-v / tau``
    where ``(P,)`` ``walking`` is false."""
    out = np.empty_like(pos)
    for i in range(len(pos)):
        dx, dy = target[i, 0] - pos[i, 0], target[i, 1] - pos[i, 1]
        dist = max(math.hypot(dx, dy), COINCIDENT_M)
        gx = dx / dist * speed[i] if walking[i] else 0.0
        gy = dy / dist * speed[i] if walking[i] else 0.0
        out[i, 0] = (gx - vel[i, 0]) / tau_s
        out[i, 1] = (gy - vel[i, 1]) / tau_s
    return out


@numba.njit(cache=True)
def _interaction(i, pos, vel, others_pos, others_vel, c, fx, fy):
    """``(fx, fy)`` plus the interaction of ``(M, 2)`` others on person ``i``."""
    for j in range(len(others_pos)):
        dx = others_pos[j, 0] - pos[i, 0]
        dy = others_pos[j, 1] - pos[i, 1]
        d = math.hypot(dx, dy)
        if not (COINCIDENT_M < d < c.neighbour_radius_m):
            continue
        ex, ey = dx / d, dy / d
        tx = c.lambda_importance * (vel[i, 0] - others_vel[j, 0]) + ex
        ty = c.lambda_importance * (vel[i, 1] - others_vel[j, 1]) + ey
        t_len = math.hypot(tx, ty)
        hx, hy = tx / max(t_len, COINCIDENT_M), ty / max(t_len, COINCIDENT_M)
        theta = math.atan2(hx * ey - hy * ex, hx * ex + hy * ey)
        b = max(c.gamma * t_len, COINCIDENT_M)
        decay = -d / b
        along = -math.exp(decay - (c.n_prime * b * theta) ** 2)
        side = 1.0 if theta >= 0.0 else -1.0
        turn = -side * math.exp(decay - (c.n * b * theta) ** 2)
        fx += along * hx + turn * -hy
        fy += along * hy + turn * hx
    return fx, fy


@numba.njit(cache=True)
def social_force(pos, vel, extra_pos, extra_vel, c):
    """Sum of the Moussaid-Helbing interaction on ``(P, 2)`` people from each other (a
    person and itself coincide: no force) and from ``(M, 2)`` others (the robot,
    forklifts' centres); ``c``: :class:`ForceConstants`."""
    out = np.zeros_like(pos)
    for i in range(len(pos)):
        fx, fy = _interaction(i, pos, vel, pos, vel, c, 0.0, 0.0)
        out[i, 0], out[i, 1] = _interaction(i, pos, vel, extra_pos, extra_vel, c, fx, fy)
    return out


@numba.njit(cache=True)
def group_force(pos, group, radius_m, c):
    """Coherence and repulsion within groups (``(P,)`` group ids; -1 for nobody's group)."""
    n = len(pos)
    out = np.zeros_like(pos)
    n_groups = 0
    for i in range(n):
        n_groups = max(n_groups, group[i] + 1)
    if n_groups == 0:
        return out
    size = np.zeros(n_groups)
    centre = np.zeros((n_groups, 2))
    for i in range(n):
        if group[i] >= 0:
            size[group[i]] += 1.0
            centre[group[i], 0] += pos[i, 0]
            centre[group[i], 1] += pos[i, 1]
    for g in range(n_groups):
        centre[g] /= max(size[g], 1.0)
    for i in range(n):
        g = group[i]
        if g < 0:
            continue
        if size[g] > 1.0:
            dx, dy = centre[g, 0] - pos[i, 0], centre[g, 1] - pos[i, 1]
            dist = math.hypot(dx, dy)
            soft = (math.tanh(dist - (size[g] - 1.0) / 2.0) + 1.0) / 2.0
            scale = max(dist, COINCIDENT_M)
            out[i, 0] = dx / scale * soft * c.force_group_coherence
            out[i, 1] = dy / scale * soft * c.force_group_coherence
        rx = ry = 0.0
        for j in range(n):
            if group[j] != g:
                continue
            dx, dy = pos[i, 0] - pos[j, 0], pos[i, 1] - pos[j, 1]
            d = math.hypot(dx, dy)
            if COINCIDENT_M < d < radius_m[i] + radius_m[j]:
                rx += dx
                ry += dy
        out[i, 0] += c.force_group_repulsion * rx
        out[i, 1] += c.force_group_repulsion * ry
    return out


@numba.njit(cache=True)
def field_at(x, y, dist, grad, to_grid):
    """The distance field's value and unit gradient at the cell holding world point ``(x,
    y)`` (clamped into the grid); ``to_grid``: the grid frame's inverse origin pose
    ``(x, y, cos, sin)`` and the cell side, as :meth:`OccupancyGrid.world_to_cell` maps."""
    h, w = dist.shape
    gx = to_grid[0] + to_grid[2] * x - to_grid[3] * y
    gy = to_grid[1] + to_grid[3] * x + to_grid[2] * y
    ix = min(max(math.floor(gx / to_grid[4]), 0), w - 1)
    iy = min(max(math.floor(gy / to_grid[4]), 0), h - 1)
    ax, ay = grad[iy, ix, 0], grad[iy, ix, 1]
    norm = math.hypot(ax, ay)
    if norm > 0.0:
        ax, ay = ax / norm, ay / norm
    return dist[iy, ix], ax, ay


@numba.njit(cache=True)
def field_values(xy, dist, grad, to_grid):
    """:func:`field_at` at ``(P, 2)`` points: ``(P,)`` values and ``(P, 2)`` unit gradients."""
    values = np.empty(len(xy))
    away = np.empty_like(xy)
    for i in range(len(xy)):
        values[i], away[i, 0], away[i, 1] = field_at(xy[i, 0], xy[i, 1], dist, grad, to_grid)
    return values, away


@numba.njit(cache=True)
def crowd_substep(h, people, extra_pos, extra_vel, boxes, walls, robot, c):
    """One Euler sub-step of ``h`` seconds for everybody: ``(pos, vel)`` after it.

    Args:
        h: The sub-step (s).
        people: ``(pos, vel, goal, speed, radius, group)``: ``(P, 2)`` centres, velocities
            and next waypoints (NaN: none, the person slows to a stop), ``(P,)`` desired
            speeds, radii and group ids (-1: none).
        extra_pos, extra_vel: ``(M, 2)`` whom the people react to besides each other (the
            robot if they see it, then the forklifts' centres).
        boxes: ``(F, 5)`` forklift footprints ``[x, y, yaw, length, width]``.
        walls: ``(dist, grad, to_grid, margin)``: the map's ``(H, W)`` distance field and
            ``(H, W, 2)`` gradient, the grid transform of :func:`field_at`, and the extra
            clearance (m) kept from the cell centres the field measures to.
        robot: ``(x, y, radius)`` of the robot's disc, which people are kept off.
        c: :class:`ForceConstants`.
    """
    pos, vel, goal, speed, radius, group = people
    dist, grad, to_grid, margin = walls
    n = len(pos)
    walking = np.isfinite(goal[:, 0])
    target = goal.copy()
    for i in range(n):
        if not walking[i]:
            target[i] = pos[i]
    acc = desired_force(pos, vel, target, speed, walking, c.tau_s) * c.force_desired
    acc += social_force(pos, vel, extra_pos, extra_vel, c) * c.force_social
    for i in range(n):
        d, ax, ay = field_at(pos[i, 0], pos[i, 1], dist, grad, to_grid)
        push = c.force_obstacle * math.exp(-max(d - radius[i] - margin, 0.0) / c.sigma_obstacle_m)
        acc[i, 0] += ax * push
        acc[i, 1] += ay * push
    if len(boxes):
        gap, away = box_nearest(pos, boxes)
        for i in range(n):
            k = np.argmin(gap[i])
            push = c.force_obstacle * math.exp(
                -max(gap[i, k] - radius[i], 0.0) / c.sigma_obstacle_m
            )
            acc[i, 0] += away[i, k, 0] * push
            acc[i, 1] += away[i, k, 1] * push
    acc += group_force(pos, group, radius, c)
    new_pos, new_vel = np.empty_like(pos), np.empty_like(vel)
    for i in range(n):
        vx, vy = vel[i, 0] + h * acc[i, 0], vel[i, 1] + h * acc[i, 1]
        scale = min(1.0, speed[i] / max(math.hypot(vx, vy), _STILL_MPS))
        vx, vy = vx * scale, vy * scale
        px, py = pos[i, 0] + h * vx, pos[i, 1] + h * vy
        # Back out of the walls along the field's gradient, without the velocity into them.
        for _ in range(_WALL_PASSES):
            d, ax, ay = field_at(px, py, dist, grad, to_grid)
            deep = radius[i] + margin - d
            if deep > 0.0:
                px, py = px + deep * ax, py + deep * ay
                into = vx * ax + vy * ay
                if into < 0.0:
                    vx, vy = vx - into * ax, vy - into * ay
        # Off the robot's disc, to contact.
        rx, ry = px - robot[0], py - robot[1]
        d = math.hypot(rx, ry)
        contact = radius[i] + robot[2]
        if d < contact:
            px = robot[0] + rx / max(d, _STILL_MPS) * contact
            py = robot[1] + ry / max(d, _STILL_MPS) * contact
        new_pos[i, 0], new_pos[i, 1] = px, py
        new_vel[i, 0], new_vel[i, 1] = vx, vy
    return new_pos, new_vel


def grid_transform(origin: NDArray[np.float64], resolution_m: float) -> NDArray[np.float64]:
    """The ``to_grid`` of :func:`field_at` for a grid's origin pose and cell side: the
    numbers :meth:`~worlds.grid.OccupancyGrid.world_to_cell` computes with."""
    x, y, yaw = inverse(origin)
    return np.array([x, y, math.cos(yaw), math.sin(yaw), resolution_m])
