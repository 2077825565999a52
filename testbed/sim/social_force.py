"""The social-force model's forces: pure numpy over all people at once.

Accelerations (m/s^2, unit mass) as libpedsim and lightsfm compute them
(Moussaid, Helbing et al. 2009, "Experimental study of the behavioural mechanisms
underlying self-organization in human crowds"):

- desired: ``(v0 e - v) / tau`` toward the next waypoint, ``-v / tau`` with none;
- social, from each neighbour ``j`` within the neighbour radius: with ``e`` the unit vector
  from ``i`` to ``j``, ``t = lambda (v_i - v_j) + e``, ``B = gamma |t|`` and ``theta`` the
  signed angle from ``t`` to ``e``,
  ``f = -exp(-d/B - (n' B theta)^2) t_hat - sign(theta) exp(-d/B - (n B theta)^2) t_left``;
  ``theta = 0`` (a perfectly head-on pair) takes ``sign = +1`` where pedsim takes 0, so both
  step to their right instead of stopping nose to nose;
- obstacle, from the nearest obstacle point at surface distance ``d - r``:
  ``exp(-(d - r) / sigma)`` away from it;
- group: coherence toward the group's centre (lightsfm's softened
  ``(tanh(dist - (size - 1) / 2) + 1) / 2``) and repulsion between overlapping members.

Every function takes ``(P, 2)`` positions and velocities in the world frame (m, m/s) and
returns ``(P, 2)`` accelerations; nothing edits its inputs.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from testbed.sim.actor_config import SocialForceSpec

# Below this (m) two centres coincide and their direction is undefined: no force.
_COINCIDENT_M = 1e-9


def desired_force(
    pos: NDArray[np.float64],
    vel: NDArray[np.float64],
    target: NDArray[np.float64],
    speed: NDArray[np.float64],
    walking: NDArray[np.bool_],
    tau_s: float,
) -> NDArray[np.float64]:
    """``(v0 e - v) / tau`` toward ``(P, 2)`` targets at ``(P,)`` desired speeds; ``-v / tau``
    where ``walking`` is false."""
    to_target = target - pos
    dist = np.hypot(to_target[:, 0], to_target[:, 1])
    e = to_target / np.maximum(dist, _COINCIDENT_M)[:, None]
    goal_vel = np.where(walking[:, None], e * speed[:, None], 0.0)
    return (goal_vel - vel) / tau_s


def social_force(
    pos: NDArray[np.float64],
    vel: NDArray[np.float64],
    others_pos: NDArray[np.float64],
    others_vel: NDArray[np.float64],
    spec: SocialForceSpec,
    same: NDArray[np.bool_] | None = None,
) -> NDArray[np.float64]:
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


def surface_force(
    away: NDArray[np.float64], gap_m: NDArray[np.float64], spec: SocialForceSpec
) -> NDArray[np.float64]:
    """``force_obstacle exp(-gap / sigma)`` along ``(P, 2)`` unit vectors ``away`` from the
    obstacle, for ``(P,)`` gaps between a person's disc and the obstacle (m)."""
    magnitude = spec.force_obstacle * np.exp(-np.maximum(gap_m, 0.0) / spec.sigma_obstacle_m)
    return away * magnitude[:, None]


def group_force(
    pos: NDArray[np.float64], group: NDArray[np.int64], radius_m: NDArray[np.float64], spec
) -> NDArray[np.float64]:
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
