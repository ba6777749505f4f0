"""Compiled kernels (numba) of ``dqs-tube``'s inner loops: the tube distance with its soft direction, a Newton
step onto the tube, one round of the tangential relaxation, the tangential pull of a vertex's stretched edges, and
the volume step's cubic.

Imported by :mod:`dqtool.skinning.tube` only when a job is worth it.  Each kernel does the arithmetic of its
numpy counterpart there (``tube_field``, ``newton_step``, ``relax``, ``MeshSums.tension``,
``MeshSums.volume_polynomial``) in float64, vertex by vertex (triangle by triangle), so results agree to rounding;
ranges of vertices (of frames for the volume) run on a thread per core (:func:`dqtool.skinning.kernels.run`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .kernels import FLAGS, TINY

NEGLIGIBLE = 50.0
"""A slot this many softness widths farther than the nearest gets no share of the soft direction: its
``exp(-50)`` (2e-22) is below rounding against the nearest slot's share of 1."""


@njit(nogil=True, cache=True, error_model="numpy", fastmath=FLAGS, inline="always")
def field_at(px, py, pz, f, row, starts, ends, segment, penalty, softness, distance, units):
    """``(φ, gx, gy, gz)`` of the point ``(px, py, pz)`` in frame ``f`` with the slots of row ``row`` of segment,
    penalty ``(n, K)`` and softness ``(n,)``; distance ``(K,)`` and units ``(K, 3)`` are scratch."""
    best = np.inf
    for s in range(segment.shape[1]):
        if penalty[row, s] == np.inf:  # a zero weight: no bone, and no share of the direction (exp(-inf) = 0)
            distance[s] = np.inf
            continue
        g = segment[row, s]
        ax, ay, az = starts[f, g, 0], starts[f, g, 1], starts[f, g, 2]
        sx, sy, sz = ends[f, g, 0] - ax, ends[f, g, 1] - ay, ends[f, g, 2] - az
        qx, qy, qz = px - ax, py - ay, pz - az
        length_sq = sx * sx + sy * sy + sz * sz
        t = (qx * sx + qy * sy + qz * sz) / length_sq if length_sq > 0 else 0.0
        t = min(max(t, 0.0), 1.0)
        ox, oy, oz = qx - t * sx, qy - t * sy, qz - t * sz
        length = np.sqrt(ox * ox + oy * oy + oz * oz)
        inverse = 1.0 / max(length, TINY)
        units[s, 0], units[s, 1], units[s, 2] = ox * inverse, oy * inverse, oz * inverse
        distance[s] = length + penalty[row, s]
        best = min(best, distance[s])
    finite = best if np.isfinite(best) else 0.0
    total, gx, gy, gz = 0.0, 0.0, 0.0, 0.0
    for s in range(segment.shape[1]):
        gap = (distance[s] - finite) / softness[row]
        if gap > NEGLIGIBLE:  # zero weight (inf), or a share below 1e-22 of the nearest slot's
            continue
        share = np.exp(-gap)
        total += share
        gx += share * units[s, 0]
        gy += share * units[s, 1]
        gz += share * units[s, 2]
    total = max(total, TINY)
    return best, gx / total, gy / total, gz / total


@njit(nogil=True, cache=True, error_model="numpy", fastmath=FLAGS)
def tube_field_kernel(start, stop, points, starts, ends, segment, penalty, softness, phi, soft):
    """``tube.tube_field`` for rows ``start:stop``: points ``(F, n, 3)``; starts, ends ``(F, S, 3)``; segment,
    penalty ``(n, K)``; softness ``(n,)``; out: phi ``(F, n)``, soft ``(F, n, 3)``."""
    distance = np.empty(segment.shape[1])
    units = np.empty((segment.shape[1], 3))
    for i in range(start, stop):
        for f in range(points.shape[0]):
            p = points[f, i]
            phi[f, i], soft[f, i, 0], soft[f, i, 1], soft[f, i, 2] = field_at(
                p[0], p[1], p[2], f, i, starts, ends, segment, penalty, softness, distance, units
            )


@njit(nogil=True, cache=True, error_model="numpy", fastmath=FLAGS)
def newton_kernel(start, stop, base, x, moving, starts, ends, segment, penalty, softness, target, soft):
    """One Newton step of ``tube.project`` (``tube.newton_step``) in place for moving rows ``start:stop``: the
    points are ``base + x`` (both ``(F, N, 3)``; ``x`` is updated); moving ``(M,)`` their rows; starts, ends
    ``(F, S, 3)``; segment, penalty ``(N, K)``, softness, target ``(N,)``; out: soft ``(F, M, 3)`` the soft
    direction ``g`` before the step."""
    distance = np.empty(segment.shape[1])
    units = np.empty((segment.shape[1], 3))
    for m in range(start, stop):
        i = moving[m]
        for f in range(x.shape[0]):
            px, py, pz = base[f, i, 0] + x[f, i, 0], base[f, i, 1] + x[f, i, 1], base[f, i, 2] + x[f, i, 2]
            phi, gx, gy, gz = field_at(px, py, pz, f, i, starts, ends, segment, penalty, softness, distance, units)
            soft[f, m, 0], soft[f, m, 1], soft[f, m, 2] = gx, gy, gz
            square = gx * gx + gy * gy + gz * gz
            step = (target[i] - phi) * np.sqrt(square) / max(square, 0.5)
            x[f, i, 0] += step * gx
            x[f, i, 1] += step * gy
            x[f, i, 2] += step * gz


@njit(nogil=True, cache=True, error_model="numpy", fastmath=FLAGS, inline="always")
def step_across(out, delta, normal, f, v, m, px, py, pz, step):
    """``out[f, v] = delta[f, v] + step ·`` the pull ``(px, py, pz)`` less its part along ``normal[f, m]``."""
    nx, ny, nz = normal[f, m, 0], normal[f, m, 1], normal[f, m, 2]
    along = px * nx + py * ny + pz * nz
    out[f, v, 0] = delta[f, v, 0] + step * (px - along * nx)
    out[f, v, 1] = delta[f, v, 1] + step * (py - along * ny)
    out[f, v, 2] = delta[f, v, 2] + step * (pz - along * nz)


@njit(nogil=True, cache=True, error_model="numpy", fastmath=FLAGS)
def relax_kernel(start, stop, delta, out, normal, moving, offsets, neighbours, step):
    """One relaxation round for moving rows ``start:stop``: delta, out ``(F, N, 3)`` (read, written);
    normal ``(F, M, 3)`` unit tube directions of the moving vertices ``moving`` ``(M,)``; offsets ``(N + 1,)`` and
    neighbours: each vertex's edge neighbours (CSR)."""
    frames = delta.shape[0]
    for m in range(start, stop):
        v = moving[m]
        first, last = offsets[v], offsets[v + 1]
        for f in range(frames):
            px, py, pz = 0.0, 0.0, 0.0
            if last > first:
                for e in range(first, last):
                    u = neighbours[e]
                    px += delta[f, u, 0]
                    py += delta[f, u, 1]
                    pz += delta[f, u, 2]
                count = last - first
                px, py, pz = px / count - delta[f, v, 0], py / count - delta[f, v, 1], pz / count - delta[f, v, 2]
            step_across(out, delta, normal, f, v, m, px, py, pz, step)


@njit(nogil=True, cache=True, error_model="numpy", fastmath=FLAGS)
def tension_kernel(start, stop, skinned, delta, out, normal, moving, offsets, neighbours, rest_length, step):
    """One tension round (``tube.relax`` with ``MeshSums.tension``) for moving rows ``start:stop``: the positions
    are ``skinned + delta`` (both ``(F, N, 3)``), out ``(F, N, 3)`` gets ``delta`` plus ``step`` times the pull;
    normal ``(F, M, 3)`` unit tube directions of the moving vertices ``moving`` ``(M,)``; offsets ``(N + 1,)``,
    neighbours and rest_length: each vertex's edge neighbours and the edges' rest lengths (CSR)."""
    frames = delta.shape[0]
    for m in range(start, stop):
        v = moving[m]
        first, last = offsets[v], offsets[v + 1]
        for f in range(frames):
            vx = skinned[f, v, 0] + delta[f, v, 0]
            vy = skinned[f, v, 1] + delta[f, v, 1]
            vz = skinned[f, v, 2] + delta[f, v, 2]
            px, py, pz = 0.0, 0.0, 0.0
            for e in range(first, last):
                u = neighbours[e]
                ex = skinned[f, u, 0] + delta[f, u, 0] - vx
                ey = skinned[f, u, 1] + delta[f, u, 1] - vy
                ez = skinned[f, u, 2] + delta[f, u, 2] - vz
                length = np.sqrt(ex * ex + ey * ey + ez * ez)
                stretch = max(length - rest_length[e], 0.0) / max(length, TINY)
                px += ex * stretch
                py += ey * stretch
                pz += ez * stretch
            if last > first:
                count = last - first
                px, py, pz = px / count, py / count, pz / count
            step_across(out, delta, normal, f, v, m, px, py, pz, step)


@njit(nogil=True, cache=True, error_model="numpy", fastmath=FLAGS)
def volume_kernel(start, stop, x, direction, triangles, coefficients):
    """``MeshSums.volume_polynomial`` for frames ``start:stop``: x, direction ``(F, N, 3)``; triangles ``(T, 3)``;
    out: coefficients ``(F, 4)``."""
    for f in range(start, stop):
        c0, c1, c2, c3 = 0.0, 0.0, 0.0, 0.0
        for t in range(triangles.shape[0]):
            i, j, k = triangles[t, 0], triangles[t, 1], triangles[t, 2]
            ax, ay, az = x[f, i, 0], x[f, i, 1], x[f, i, 2]
            bx, by, bz = x[f, j, 0], x[f, j, 1], x[f, j, 2]
            cx, cy, cz = x[f, k, 0], x[f, k, 1], x[f, k, 2]
            dax, day, daz = direction[f, i, 0], direction[f, i, 1], direction[f, i, 2]
            dbx, dby, dbz = direction[f, j, 0], direction[f, j, 1], direction[f, j, 2]
            dcx, dcy, dcz = direction[f, k, 0], direction[f, k, 1], direction[f, k, 2]
            # b × c, b × C + B × c, B × C
            px, py, pz = by * cz - bz * cy, bz * cx - bx * cz, bx * cy - by * cx
            qx = by * dcz - bz * dcy + dby * cz - dbz * cy
            qy = bz * dcx - bx * dcz + dbz * cx - dbx * cz
            qz = bx * dcy - by * dcx + dbx * cy - dby * cx
            rx, ry, rz = dby * dcz - dbz * dcy, dbz * dcx - dbx * dcz, dbx * dcy - dby * dcx
            c0 += ax * px + ay * py + az * pz
            c1 += dax * px + day * py + daz * pz + ax * qx + ay * qy + az * qz
            c2 += dax * qx + day * qy + daz * qz + ax * rx + ay * ry + az * rz
            c3 += dax * rx + day * ry + daz * rz
        coefficients[f, 0], coefficients[f, 1] = c0 / 6.0, c1 / 6.0
        coefficients[f, 2], coefficients[f, 3] = c2 / 6.0, c3 / 6.0
