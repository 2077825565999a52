"""numpy references of the compiled actor kernels, for the agreement tests only.

These are the crowd's social-force step and the analytic casts as they were written in
numpy before :mod:`testbed.sim.social_force` and :mod:`testbed.sim.actor_geometry` were
compiled with numba (whole-array operations, pair arrays ``(P, M)`` and ``(B, P)``).
"""

from __future__ import annotations

import numpy as np

_COINCIDENT_M = 1e-9
_PARALLEL = 1e-12


def desired_force(
    pos: np.ndarray,
    vel: np.ndarray,
    target: np.ndarray,
    speed: np.ndarray,
    walking: np.ndarray,
    tau_s: float,
) -> np.ndarray:
    """``(v0 e - v) / tau`` toward ``(P, 2)`` targets at ``(P,)`` desired speeds; ``-v / tau``
    where ``walking`` is false."""
    to_target = target - pos
    dist = np.hypot(to_target[:, 0], to_target[:, 1])
    e = to_target / np.maximum(dist, _COINCIDENT_M)[:, None]
    goal_vel = np.where(walking[:, None], e * speed[:, None], 0.0)
    return (goal_vel - vel) / tau_s


def social_force(
    pos: np.ndarray,
    vel: np.ndarray,
    others_pos: np.ndarray,
    others_vel: np.ndarray,
    spec,
    same: np.ndarray | None = None,
) -> np.ndarray:
    """Sum of the Moussaid-Helbing interaction over ``(M, 2)`` others, for ``(P, 2)`` people.

    Args:
        pos, vel: ``(P, 2)`` the people.
        others_pos, others_vel: ``(M, 2)`` whom they react to (other people, the robot,
            forklifts).
        spec: ``lambda_importance``, ``gamma``, ``n``, ``n_prime``, ``neighbour_radius_m``.
        same: ``(P, M)`` pairs to skip (a person and itself).
    """
    diff = others_pos[None, :, :] - pos[:, None, :]  # (P, M, 2), from i to j
    d = np.hypot(diff[..., 0], diff[..., 1])
    near = (d > _COINCIDENT_M) & (d < spec.neighbour_radius_m)
    if same is not None:
        near &= ~same
    if not near.any():
        return np.zeros_like(pos)
    e = diff / np.where(near, d, 1.0)[..., None]
    t = spec.lambda_importance * (vel[:, None, :] - others_vel[None, :, :]) + e
    t_len = np.hypot(t[..., 0], t[..., 1])
    t_hat = t / np.maximum(t_len, _COINCIDENT_M)[..., None]
    theta = np.arctan2(
        t_hat[..., 0] * e[..., 1] - t_hat[..., 1] * e[..., 0],
        t_hat[..., 0] * e[..., 0] + t_hat[..., 1] * e[..., 1],
    )
    b = np.maximum(spec.gamma * t_len, _COINCIDENT_M)
    decay = -np.where(near, d, 0.0) / b
    along = -np.exp(decay - (spec.n_prime * b * theta) ** 2)
    turn = -np.where(theta >= 0.0, 1.0, -1.0) * np.exp(decay - (spec.n * b * theta) ** 2)
    left = np.stack([-t_hat[..., 1], t_hat[..., 0]], axis=-1)
    force = along[..., None] * t_hat + turn[..., None] * left
    return np.where(near[..., None], force, 0.0).sum(axis=1)


def surface_force(away: np.ndarray, gap_m: np.ndarray, spec) -> np.ndarray:
    """``force_obstacle exp(-gap / sigma)`` along ``(P, 2)`` unit vectors ``away`` from the
    obstacle, for ``(P,)`` gaps between a person's disc and the obstacle (m)."""
    magnitude = spec.force_obstacle * np.exp(-np.maximum(gap_m, 0.0) / spec.sigma_obstacle_m)
    return away * magnitude[:, None]


def group_force(pos: np.ndarray, group: np.ndarray, radius_m: np.ndarray, spec) -> np.ndarray:
    """Coherence and repulsion within groups (``(P,)`` group ids; -1 for nobody's group)."""
    if len(pos) == 0 or group.max() < 0:
        return np.zeros_like(pos)
    member = group >= 0
    ids = np.where(member, group, 0)
    n_groups = int(ids.max()) + 1
    size = np.bincount(ids[member], minlength=n_groups).astype(float)
    centre = (
        np.stack(
            [np.bincount(ids[member], weights=pos[member, k], minlength=n_groups) for k in (0, 1)],
            axis=-1,
        )
        / np.maximum(size, 1.0)[:, None]
    )
    to_centre = centre[ids] - pos
    dist = np.hypot(to_centre[:, 0], to_centre[:, 1])
    soft = (np.tanh(dist - (size[ids] - 1.0) / 2.0) + 1.0) / 2.0
    coherence = to_centre / np.maximum(dist, _COINCIDENT_M)[:, None] * soft[:, None]
    coherence *= spec.force_group_coherence * (member & (size[ids] > 1))[:, None]
    diff = pos[:, None, :] - pos[None, :, :]
    d = np.hypot(diff[..., 0], diff[..., 1])
    overlap = (
        (group[:, None] == group[None, :])
        & member[:, None]
        & (d > _COINCIDENT_M)
        & (d < radius_m[:, None] + radius_m[None, :])
    )
    repulsion = spec.force_group_repulsion * np.where(overlap[..., None], diff, 0.0).sum(axis=1)
    return coherence + repulsion


def cast_discs(
    origin: np.ndarray,
    dirs: np.ndarray,
    centres: np.ndarray,
    radii: np.ndarray,
) -> np.ndarray:
    """``(B,)`` distance (m) along ``(B, 2)`` unit rays from ``(2,)`` ``origin`` to the first of
    ``(P, 2)`` discs of ``(P,)`` radii; ``inf`` for a miss. A ray starting inside a disc hits
    it at 0."""
    if len(centres) == 0:
        return np.full(len(dirs), np.inf)
    rel = centres - origin  # (P, 2)
    along = dirs @ rel.T  # (B, P): projection of each centre on each ray
    closest_sq = np.einsum("pk,pk->p", rel, rel)[None, :] - along**2
    half_chord_sq = radii[None, :] ** 2 - closest_sq
    hit = half_chord_sq >= 0.0
    half = np.sqrt(np.where(hit, half_chord_sq, 0.0))
    near = along - half
    inside = np.einsum("pk,pk->p", rel, rel) <= radii**2
    t = np.where(inside[None, :], 0.0, near)
    t = np.where(hit & ((t >= 0.0) | inside[None, :]), t, np.inf)
    return t.min(axis=1)


def cast_boxes(origin: np.ndarray, dirs: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """``(B,)`` distance (m) along ``(B, 2)`` unit rays from ``(2,)`` ``origin`` to the first of
    ``(F, 5)`` boxes ``[x, y, yaw, length, width]`` (slab method in each box's frame); ``inf``
    for a miss, 0 from inside a box."""
    if len(boxes) == 0:
        return np.full(len(dirs), np.inf)
    c, s = np.cos(boxes[:, 2]), np.sin(boxes[:, 2])
    dx, dy = origin[0] - boxes[:, 0], origin[1] - boxes[:, 1]
    t_in = np.zeros((len(dirs), len(boxes)))
    t_out = np.full((len(dirs), len(boxes)), np.inf)
    for start, step, half in (
        (c * dx + s * dy, np.outer(dirs[:, 0], c) + np.outer(dirs[:, 1], s), boxes[:, 3] / 2),
        (-s * dx + c * dy, -np.outer(dirs[:, 0], s) + np.outer(dirs[:, 1], c), boxes[:, 4] / 2),
    ):
        moving = np.abs(step) > _PARALLEL
        safe = np.where(moving, step, 1.0)
        t1, t2 = (-half - start) / safe, (half - start) / safe
        t_in = np.where(moving, np.maximum(t_in, np.minimum(t1, t2)), t_in)
        t_out = np.where(moving, np.minimum(t_out, np.maximum(t1, t2)), t_out)
        # A ray parallel to this axis misses unless it runs between the two sides.
        t_out = np.where(~moving & (np.abs(start) > half)[None, :], -1.0, t_out)
    return np.where(t_in <= t_out, t_in, np.inf).min(axis=1)


def box_nearest(points: np.ndarray, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance from ``(P, 2)`` points to ``(F, 5)`` boxes and the unit vectors from each
    box's nearest point to the point: ``(P, F)`` and ``(P, F, 2)`` (zero vectors inside)."""
    c, s = np.cos(boxes[:, 2]), np.sin(boxes[:, 2])
    dx = points[:, None, 0] - boxes[None, :, 0]
    dy = points[:, None, 1] - boxes[None, :, 1]
    u, v = c * dx + s * dy, -s * dx + c * dy
    du = u - np.clip(u, -boxes[:, 3] / 2, boxes[:, 3] / 2)
    dv = v - np.clip(v, -boxes[:, 4] / 2, boxes[:, 4] / 2)
    dist = np.hypot(du, dv)
    scale = np.where(dist > 0.0, 1.0 / np.where(dist > 0.0, dist, 1.0), 0.0)
    away = np.stack([(c * du - s * dv) * scale, (s * du + c * dv) * scale], axis=-1)
    return dist, away


def wall(xy, dist_field, grad_field, grid):
    """The crowd's distance-field lookup at the nearest cells: value and unit gradient."""
    h, w = dist_field.shape
    cells = grid.world_to_cell(xy)
    ix, iy = np.clip(cells[:, 0], 0, w - 1), np.clip(cells[:, 1], 0, h - 1)
    grad = grad_field[iy, ix]
    norm = np.hypot(grad[:, 0], grad[:, 1])
    away = grad / np.where(norm > 0.0, norm, 1.0)[:, None]
    return dist_field[iy, ix], away


def crowd_substep(
    h, pos, vel, target, walking, speed, radius, group, others_pos, others_vel, boxes,
    dist_field, grad_field, grid, margin, robot_xy, robot_radius, sf,
):  # fmt: skip
    """One Euler sub-step of the people, as ``Crowd._move_people`` and ``_keep_out`` did
    it in numpy: ``(pos, vel)`` after ``h`` seconds."""
    acc = sf.force_desired * desired_force(pos, vel, target, speed, walking, sf.relaxation_time_s)
    acc += sf.force_social * social_force(pos, vel, others_pos, others_vel, sf)
    dist, away = wall(pos, dist_field, grad_field, grid)
    acc += surface_force(away, dist - radius - margin, sf)
    if len(boxes):
        gap, away_f = box_nearest(pos, boxes)
        nearest = np.argmin(gap, axis=1)
        rows = np.arange(len(pos))
        acc += surface_force(away_f[rows, nearest], gap[rows, nearest] - radius, sf)
    acc += group_force(pos, group, radius, sf)
    vel = vel + h * acc
    s = np.hypot(vel[:, 0], vel[:, 1])
    vel *= np.minimum(1.0, speed / np.maximum(s, 1e-12))[:, None]
    pos = pos + h * vel
    need = radius + margin
    for _ in range(2):
        dist, away = wall(pos, dist_field, grad_field, grid)
        deep = need - dist
        inside = deep > 0.0
        pos = np.where(inside[:, None], pos + deep[:, None] * away, pos)
        into = np.einsum("pk,pk->p", vel, away)
        vel = np.where((inside & (into < 0.0))[:, None], vel - into[:, None] * away, vel)
    rel = pos - robot_xy
    d = np.hypot(rel[:, 0], rel[:, 1])
    contact = radius + robot_radius
    pushed = d < contact
    out = rel / np.maximum(d, 1e-12)[:, None]
    pos = np.where(pushed[:, None], robot_xy + out * contact[:, None], pos)
    return pos, vel
