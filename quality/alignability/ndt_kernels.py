"""The numba kernels of D2D-NDT: pair terms, the objective, Newton steps, the sandwich.

What :mod:`quality.alignability.ndt` calls for registration (:func:`register_kernel`), the score and
its derivatives (:func:`objective_kernel`) and the covariance (:func:`covariance_kernel`).
Every kernel takes the moving cells flattened over scans (``start`` offsets, means,
covariances as ``(a, b, d)`` triples of symmetric 2x2 matrices) and the fixed NDT's
arrays; poses are in the fixed NDT's frame. See :mod:`quality.alignability.ndt` for the method.
"""

from __future__ import annotations

import math

import numba
import numpy as np

# Pairs with a squared Mahalanobis distance above this contribute nothing (perception_oru's
# score treats l > 120 as an outlier).
MAX_MAHALANOBIS_SQ = 120.0
# Line search: sufficient-decrease constant and how many halvings to try.
ARMIJO_C = 1e-4
MAX_HALVINGS = 10
# Largest heading change of one Newton step (rad).
MAX_TURN_STEP_RAD = 0.1
# Most fixed cells a moving cell may pair with (the 3 x 3 block around it).
MAX_NEIGHBOURS = 9


@numba.njit(cache=True, inline="always")
def _sym_sandwich(xa, xb, xd, ya, yb, yd):
    """``X Y X`` for symmetric 2x2 ``X = (xa, xb, xd)``, ``Y``; returns ``(a, b, d)``."""
    # X Y
    p00 = xa * ya + xb * yb
    p01 = xa * yb + xb * yd
    p10 = xb * ya + xd * yb
    p11 = xb * yb + xd * yd
    return (
        p00 * xa + p01 * xb,
        p00 * xb + p01 * xd,
        p10 * xb + p11 * xd,
    )


@numba.njit(cache=True, inline="always")
def _qf(a, b, d, ux, uy, vx, vy):
    """``u^T X v`` for symmetric ``X = (a, b, d)``."""
    return ux * (a * vx + b * vy) + uy * (b * vx + d * vy)


@numba.njit(cache=True)
def _neighbours(mx, my, fmeans, fvalid, res, offx, offy, n_neigh, out_iy, out_ix):
    """The ``n_neigh`` valid fixed cells of the 3x3 block nearest (by mean) to a point.

    Fills ``out_iy, out_ix`` and returns how many were found.
    """
    h, w = fvalid.shape
    cx = math.floor((mx - offx) / res)
    cy = math.floor((my - offy) / res)
    best_d = np.full(MAX_NEIGHBOURS, np.inf)
    found = 0
    for iy in range(cy - 1, cy + 2):
        if iy < 0 or iy >= h:
            continue
        for ix in range(cx - 1, cx + 2):
            if ix < 0 or ix >= w or not fvalid[iy, ix]:
                continue
            d = (fmeans[iy, ix, 0] - mx) ** 2 + (fmeans[iy, ix, 1] - my) ** 2
            # Insertion into the sorted list of the best n_neigh.
            pos = min(found, n_neigh)
            while pos > 0 and best_d[pos - 1] > d:
                if pos < n_neigh:
                    best_d[pos] = best_d[pos - 1]
                    out_iy[pos] = out_iy[pos - 1]
                    out_ix[pos] = out_ix[pos - 1]
                pos -= 1
            if pos < n_neigh:
                best_d[pos] = d
                out_iy[pos] = iy
                out_ix[pos] = ix
                found = min(found + 1, n_neigh)
    return found


@numba.njit(cache=True)
def _pair_terms(c, s, tx, ty, ux, uy, ca, cb, cd, vx, vy, ja, jb, jd, d1, d2, out):
    """Score, gradient, Hessian and mixed derivatives of one D2D pair.

    Source mean ``(ux, uy)`` and covariance ``(ca, cb, cd)`` in the sensor frame; target
    ``(vx, vy)``, ``(ja, jb, jd)`` in the fixed frame. Fills ``out``: ``[0]`` score,
    ``[1:4]`` gradient, ``[4:13]`` Hessian (row-major), ``[13:16]`` and ``[16:19]`` the
    2-vectors ``K_a`` (a = x, y, theta) flattened as ``K[a, k]`` at ``13 + 2a + k``,
    ``[19:21]`` ``B m``. Returns False (out untouched) for an outlier pair.
    """
    rx = c * ux - s * uy
    ry = s * ux + c * uy
    mx = rx + tx - vx
    my = ry + ty - vy
    # m_theta = R' mu_i, m_thetatheta = -R mu_i.
    tthx, tthy = -ry, rx
    # R C_i R^T and its derivatives in theta.
    cc, ss, cs, c2s2 = c * c, s * s, c * s, c * c - s * s
    w00 = cc * ca - 2.0 * cs * cb + ss * cd
    w01 = cs * ca + c2s2 * cb - cs * cd
    w11 = ss * ca + 2.0 * cs * cb + cc * cd
    dw00 = -2.0 * cs * ca - 2.0 * c2s2 * cb + 2.0 * cs * cd
    dw01 = c2s2 * ca - 4.0 * cs * cb - c2s2 * cd
    ddw00 = -2.0 * c2s2 * ca + 8.0 * cs * cb + 2.0 * c2s2 * cd
    ddw01 = -4.0 * cs * ca - 4.0 * c2s2 * cb + 4.0 * cs * cd
    t00, t01, t11 = w00 + ja, w01 + jb, w11 + jd
    det = t00 * t11 - t01 * t01
    if det <= 0.0:
        return False
    ba, bb, bd = t11 / det, -t01 / det, t00 / det
    q = _qf(ba, bb, bd, mx, my, mx, my)
    if q > MAX_MAHALANOBIS_SQ:
        return False
    # B' = -B C' B, B'' = 2 (B C' B) C (B C' B) - B C'' B.
    pa, pb, pd = _sym_sandwich(ba, bb, bd, dw00, dw01, -dw00)
    b1a, b1b, b1d = -pa, -pb, -pd
    sa, sb, sd = _sym_sandwich(pa, pb, pd, t00, t01, t11)
    ua, ub, ud = _sym_sandwich(ba, bb, bd, ddw00, ddw01, -ddw00)
    b2a, b2b, b2d = 2.0 * sa - ua, 2.0 * sb - ub, 2.0 * sd - ud
    bmx = ba * mx + bb * my
    bmy = bb * mx + bd * my
    b1mx = b1a * mx + b1b * my
    b1my = b1b * mx + b1d * my
    bthx = ba * tthx + bb * tthy
    bthy = bb * tthx + bd * tthy
    # q_a and q_ab.
    qx, qy = 2.0 * bmx, 2.0 * bmy
    qt = 2.0 * (mx * bthx + my * bthy) + (mx * b1mx + my * b1my)
    qxx, qxy, qyy = 2.0 * ba, 2.0 * bb, 2.0 * bd
    qxt = 2.0 * bthx + 2.0 * b1mx
    qyt = 2.0 * bthy + 2.0 * b1my
    qtt = (
        2.0 * (tthx * bthx + tthy * bthy)
        - 2.0 * (mx * (ba * rx + bb * ry) + my * (bb * rx + bd * ry))
        + 4.0 * (tthx * b1mx + tthy * b1my)
        + _qf(b2a, b2b, b2d, mx, my, mx, my)
    )
    e = math.exp(-0.5 * d2 * q)
    d1f = 0.5 * d1 * d2 * e  # phi'
    d2f = -0.5 * d2 * d1f  # phi''
    out[0] = -d1 * e
    out[1] = d1f * qx
    out[2] = d1f * qy
    out[3] = d1f * qt
    qa = (qx, qy, qt)
    qab = ((qxx, qxy, qxt), (qxy, qyy, qyt), (qxt, qyt, qtt))
    for a in range(3):
        for b in range(3):
            out[4 + 3 * a + b] = d1f * qab[a][b] + d2f * qa[a] * qa[b]
    # K_a = phi'' q_a (2 B m) + phi' D_a, D_a = 2 B m_a + 2 [a = theta] B' m.
    out[13] = d2f * qx * 2.0 * bmx + d1f * 2.0 * ba
    out[14] = d2f * qx * 2.0 * bmy + d1f * 2.0 * bb
    out[15] = d2f * qy * 2.0 * bmx + d1f * 2.0 * bb
    out[16] = d2f * qy * 2.0 * bmy + d1f * 2.0 * bd
    out[17] = d2f * qt * 2.0 * bmx + d1f * (2.0 * bthx + 2.0 * b1mx)
    out[18] = d2f * qt * 2.0 * bmy + d1f * (2.0 * bthy + 2.0 * b1my)
    out[19] = d1f * bmx
    out[20] = d1f * bmy
    return True


@numba.njit(cache=True)
def objective_kernel(pose, mm, mc, lo, hi, fmeans, fcovs, fvalid, res, offx, offy, d1, d2, n_neigh):
    """D2D score, gradient ``(3,)`` and Hessian ``(3, 3)`` of one pose's moving cells."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    grad = np.zeros(3)
    hess = np.zeros((3, 3))
    score = 0.0
    out = np.empty(21)
    niy = np.empty(MAX_NEIGHBOURS, np.int64)
    nix = np.empty(MAX_NEIGHBOURS, np.int64)
    for i in range(lo, hi):
        ux, uy = mm[i, 0], mm[i, 1]
        wx = c * ux - s * uy + pose[0]
        wy = s * ux + c * uy + pose[1]
        found = _neighbours(wx, wy, fmeans, fvalid, res, offx, offy, n_neigh, niy, nix)
        for k in range(found):
            jy, jx = niy[k], nix[k]
            ok = _pair_terms(
                c, s, pose[0], pose[1], ux, uy, mc[i, 0], mc[i, 1], mc[i, 2],
                fmeans[jy, jx, 0], fmeans[jy, jx, 1],
                fcovs[jy, jx, 0], fcovs[jy, jx, 1], fcovs[jy, jx, 2], d1, d2, out,
            )  # fmt: skip
            if not ok:
                continue
            score += out[0]
            for a in range(3):
                grad[a] += out[1 + a]
                for b in range(3):
                    hess[a, b] += out[4 + 3 * a + b]
    return score, grad, hess


@numba.njit(cache=True)
def _newton_direction(grad, hess):
    """Newton step with perception_oru's Hessian shift when it is not positive definite."""
    vals, vecs = np.linalg.eigh(hess)
    lam_min, lam_max = vals[0], vals[2]
    gnorm = math.sqrt(grad[0] ** 2 + grad[1] ** 2 + grad[2] ** 2)
    shift = 0.0
    if lam_min <= 0.0:
        shift = gnorm if gnorm + lam_min > 0.0 else 0.001 * abs(lam_max) - lam_min
        if shift <= -lam_min:
            shift = -lam_min + 1e-12 + 1e-9 * abs(lam_max)
    step = np.zeros(3)
    for k in range(3):
        lam = vals[k] + shift
        proj = vecs[0, k] * grad[0] + vecs[1, k] * grad[1] + vecs[2, k] * grad[2]
        for a in range(3):
            step[a] -= vecs[a, k] * proj / lam
    return step


@numba.njit(parallel=True, cache=True)
def register_kernel(
    start, mm, mc, poses0, fmeans, fcovs, fvalid, res, offx, offy, d1, d2, n_neigh, max_iter, tol
):
    """Newton registration of every pose's moving cells; poses in the fixed frame.

    A pose converges when a step shorter than ``tol`` is accepted (or it has no cells);
    a line search that finds no decrease stops it unconverged.
    """
    n = poses0.shape[0]
    poses = poses0.copy()
    iters = np.zeros(n, np.int64)
    converged = np.zeros(n, np.bool_)
    for p in numba.prange(n):
        lo, hi = start[p], start[p + 1]
        x = poses0[p].copy()
        if hi == lo:
            converged[p] = True
            continue
        args = (mm, mc, lo, hi, fmeans, fcovs, fvalid, res, offx, offy, d1, d2, n_neigh)
        for it in range(max_iter):
            score, grad, hess = objective_kernel(x, *args)
            if grad[0] == 0.0 and grad[1] == 0.0 and grad[2] == 0.0:
                converged[p] = True
                break
            step = _newton_direction(grad, hess)
            slope = grad[0] * step[0] + grad[1] * step[1] + grad[2] * step[2]
            if slope >= 0.0:
                step = -grad
                slope = -(grad[0] ** 2 + grad[1] ** 2 + grad[2] ** 2)
            # A nearly flat direction makes the Newton step huge: cap it at one cell of
            # translation and MAX_TURN_STEP_RAD of rotation.
            scale = min(
                1.0,
                res / max(math.sqrt(step[0] ** 2 + step[1] ** 2), 1e-300),
                MAX_TURN_STEP_RAD / max(abs(step[2]), 1e-300),
            )
            step *= scale
            slope *= scale
            alpha = 1.0
            accepted = False
            for _ in range(MAX_HALVINGS):
                trial = x + alpha * step
                trial_score = objective_kernel(trial, *args)[0]
                if trial_score <= score + ARMIJO_C * alpha * slope:
                    accepted = True
                    break
                alpha *= 0.5
            iters[p] = it + 1
            if not accepted:
                break
            x = trial
            moved = alpha * math.sqrt(step[0] ** 2 + step[1] ** 2 + step[2] ** 2)
            if moved < tol:
                converged[p] = True
                break
        poses[p] = x
    return poses, iters, converged


@numba.njit(parallel=True, cache=True)
def covariance_kernel(
    start, mm, mc, poses, fmeans, fcovs, fvalid, res, offx, offy, d1, d2, n_neigh,
    sigma2, spread, prior_curv, prior_var,
):  # fmt: skip
    """Sandwich covariance ``(P, 3, 3)`` of every pose (fixed frame), prior included."""
    n = poses.shape[0]
    covs = np.zeros((n, 3, 3))
    for p in numba.prange(n):
        out = np.empty(21)
        niy = np.empty(MAX_NEIGHBOURS, np.int64)
        nix = np.empty(MAX_NEIGHBOURS, np.int64)
        lo, hi = start[p], start[p + 1]
        x = poses[p]
        c, s = math.cos(x[2]), math.sin(x[2])
        hess = np.zeros((3, 3))
        m_info = np.zeros((3, 3))
        n_max = (hi - lo) * n_neigh
        tgt_y = np.empty(n_max, np.int64)
        tgt_x = np.empty(n_max, np.int64)
        tgt_g = np.zeros((n_max, 3, 2))
        n_tgt = 0
        for i in range(lo, hi):
            ux, uy = mm[i, 0], mm[i, 1]
            wx = c * ux - s * uy + x[0]
            wy = s * ux + c * uy + x[1]
            found = _neighbours(wx, wy, fmeans, fvalid, res, offx, offy, n_neigh, niy, nix)
            src_g = np.zeros((3, 2))
            for k in range(found):
                jy, jx = niy[k], nix[k]
                ok = _pair_terms(
                    c, s, x[0], x[1], ux, uy, mc[i, 0], mc[i, 1], mc[i, 2],
                    fmeans[jy, jx, 0], fmeans[jy, jx, 1],
                    fcovs[jy, jx, 0], fcovs[jy, jx, 1], fcovs[jy, jx, 2], d1, d2, out,
                )  # fmt: skip
                if not ok:
                    continue
                for a in range(3):
                    for b in range(3):
                        hess[a, b] += out[4 + 3 * a + b]
                slot = -1
                for t in range(n_tgt):
                    if tgt_y[t] == jy and tgt_x[t] == jx:
                        slot = t
                        break
                if slot < 0:
                    slot = n_tgt
                    tgt_y[slot] = jy
                    tgt_x[slot] = jx
                    n_tgt += 1
                for a in range(3):
                    k0, k1 = out[13 + 2 * a], out[14 + 2 * a]
                    # Target mean: -K_a. Source mean (sensor frame): R^T K_a, plus for the
                    # heading 2 phi' R'^T B m.
                    tgt_g[slot, a, 0] -= k0
                    tgt_g[slot, a, 1] -= k1
                    src_g[a, 0] += c * k0 + s * k1
                    src_g[a, 1] += -s * k0 + c * k1
                bmx, bmy = out[19], out[20]
                src_g[2, 0] += 2.0 * (-s * bmx + c * bmy)
                src_g[2, 1] += 2.0 * (-c * bmx - s * bmy)
            # Noise of this source mean: sigma^2 I + spread * C_i (sensor frame).
            za, zb, zd = sigma2 + spread * mc[i, 0], spread * mc[i, 1], sigma2 + spread * mc[i, 2]
            for a in range(3):
                for b in range(3):
                    m_info[a, b] += _qf(
                        za, zb, zd, src_g[a, 0], src_g[a, 1], src_g[b, 0], src_g[b, 1]
                    )
        for t in range(n_tgt):
            jy, jx = tgt_y[t], tgt_x[t]
            za = sigma2 + spread * fcovs[jy, jx, 0]
            zb = spread * fcovs[jy, jx, 1]
            zd = sigma2 + spread * fcovs[jy, jx, 2]
            for a in range(3):
                for b in range(3):
                    m_info[a, b] += _qf(
                        za, zb, zd, tgt_g[t, a, 0], tgt_g[t, a, 1], tgt_g[t, b, 0], tgt_g[t, b, 1]
                    )
        # At a minimum H is positive semi-definite; clamp what rounding leaves below zero.
        vals, vecs = np.linalg.eigh(0.5 * (hess + hess.T))
        hess = vecs @ np.diag(np.maximum(vals, 0.0)) @ vecs.T
        for a in range(3):
            hess[a, a] += prior_curv[a]
            m_info[a, a] += prior_curv[a] ** 2 * prior_var[a]
        h_inv = np.linalg.inv(hess)
        covs[p] = h_inv @ m_info @ h_inv
    return covs
