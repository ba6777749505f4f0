"""Compiled skinning kernels (numba): the per-vertex loops of ``lbs``, ``dqs`` and ``dqs-bc`` in machine code.

Imported only by :mod:`dqtool.skinning.accel` when a job is worth it, never by a command that does not skin.  Each
kernel does the same arithmetic as the numpy path (``lbs.lbs``, ``dqs.dqs``, ``compensation.Compensation``) in
float64 with fused multiply-adds as the only floating-point licence (:data:`FLAGS`), so results agree to rounding; only the order of the weighted sums differs.

Every kernel skins a range of vertices and releases the GIL (``nogil``): :func:`run` splits the vertices over a
thread per core (plain threads, not numba's parallel mode, whose compilation takes several times longer).  Within
a range, vertices go by blocks of BLOCK and frames run outermost in a block, so every frame's output rows are
written contiguously and the per-joint tables of one frame stay in cache.  Compiled code is cached on disk
(``cache=True``, in ``__pycache__``): the first call of a kernel after an install compiles it (about a second
each), later processes load it.
"""

from __future__ import annotations

import numpy as np
from numba import njit

BLOCK = 512
TINY = 1e-300
FLAGS = {"contract"}
# error_model="numpy" on every kernel: a division by zero gives inf or nan as numpy's does, not an exception
"""Floating-point licence: fused multiply-adds only (about 25% faster; each product-sum is rounded once instead of
twice, so results stay within rounding of the numpy path).  No reassociation, no assumptions about NaN."""
PIECES_PER_THREAD = 4
"""Ranges per thread, so that a thread slowed down by other jobs on the machine does not hold up the call."""


def threads() -> int:
    """Threads for the kernels: ``DQTOOL_THREADS`` or the cores this process may use."""
    import os

    value = os.environ.get("DQTOOL_THREADS", "")
    if value.strip().isdigit() and int(value) > 0:
        return int(value)
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


_POOL = None
_POOL_KEY = None  # (process id, threads) the pool was made for: a forked child makes its own


def run(kernel, n: int, *args) -> None:
    """``kernel(start, stop, *args)`` over ``range(n)`` cut into pieces, on a thread per core."""
    global _POOL, _POOL_KEY
    import os

    count = threads()
    pieces = 1 if count == 1 or n < 4 * BLOCK else min(count * PIECES_PER_THREAD, -(-n // BLOCK))
    if pieces == 1:
        kernel(0, n, *args)
        return
    if _POOL is None or _POOL_KEY != (os.getpid(), count):
        from concurrent.futures import ThreadPoolExecutor

        _POOL = ThreadPoolExecutor(count, thread_name_prefix="dqtool-skin")
        _POOL_KEY = (os.getpid(), count)
    bounds = np.linspace(0, n, pieces + 1).astype(np.int64)
    bounds = -(-bounds // BLOCK) * BLOCK  # whole blocks
    bounds[-1] = n
    futures = [_POOL.submit(kernel, int(a), int(b), *args) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]
    for future in futures:
        future.result()


@njit(cache=True, error_model="numpy", inline="always")
def _normalize_into(out, f, v, x, y, z):
    length = np.sqrt(x * x + y * y + z * z)
    if length < TINY:
        length = TINY
    out[f, v, 0] = x / length
    out[f, v, 1] = y / length
    out[f, v, 2] = z / length


@njit(nogil=True, cache=True, error_model="numpy", fastmath=FLAGS)
def dqs_kernel(
    start,
    stop,
    positions,
    normals,
    tangents,
    joints,
    weights,
    pivots,
    dq,
    stretch,
    frame_stretch,
    pair_of_vertex,
    directions,
    factors,
    out_p,
    out_n,
    out_t,
):
    """Dual quaternion skinning (+ compensation offsets) of every vertex and frame.

    Args:
        start, stop: the vertices to skin (one thread's share).
        positions, normals, tangents: ``(Fp, N, 3)`` float64 with Fp = 1 or F (normals/tangents may be
            ``(0, 0, 3)``: absent).
        joints ``(N, K)`` int64, weights ``(N, K)`` float64, pivots ``(N,)`` int64 (the top joint).
        dq: ``(F, J, 8)`` unit dual quaternions; stretch ``(F, J, 6)`` (xx, xy, xz, yy, yz, zz);
            frame_stretch ``(F,)`` bool.
        pair_of_vertex ``(N,)`` int64, directions ``(F, P, 3)``, factors ``(N,)``: the dqs-bc offsets
            ``factors[v] · directions[f, pair_of_vertex[v]]`` (``factors`` empty: none).
        out_p, out_n, out_t: ``(F, N, 3)`` float64 outputs (out_n/out_t ``(0, 0, 3)`` when absent).
    """
    frames = dq.shape[0]
    n = joints.shape[0]
    k_count = joints.shape[1]
    has_n = normals.shape[0] > 0
    has_t = tangents.shape[0] > 0
    has_offsets = factors.shape[0] > 0
    for v0 in range(start, min(stop, n), BLOCK):
        v1 = min(stop, n, v0 + BLOCK)
        for f in range(frames):
            fp = f if positions.shape[0] > 1 else 0
            fn = f if normals.shape[0] > 1 else 0
            ft = f if tangents.shape[0] > 1 else 0
            scaled = frame_stretch[f]
            for v in range(v0, v1):
                piv = np.uint64(pivots[v])
                p0 = dq[f, piv, 0]
                p1 = dq[f, piv, 1]
                p2 = dq[f, piv, 2]
                p3 = dq[f, piv, 3]
                ux = 0.0
                uy = 0.0
                uz = 0.0
                w = 0.0
                ex = 0.0
                ey = 0.0
                ez = 0.0
                we = 0.0
                sxx = 0.0
                sxy = 0.0
                sxz = 0.0
                syy = 0.0
                syz = 0.0
                szz = 0.0
                weighted = False
                for k in range(k_count):
                    wk = weights[v, k]
                    if wk == 0.0:
                        continue
                    weighted = True
                    j = np.uint64(joints[v, k])
                    if scaled:
                        sxx += wk * stretch[f, j, 0]
                        sxy += wk * stretch[f, j, 1]
                        sxz += wk * stretch[f, j, 2]
                        syy += wk * stretch[f, j, 3]
                        syz += wk * stretch[f, j, 4]
                        szz += wk * stretch[f, j, 5]
                    q0 = dq[f, j, 0]
                    q1 = dq[f, j, 1]
                    q2 = dq[f, j, 2]
                    q3 = dq[f, j, 3]
                    if q0 * p0 + q1 * p1 + q2 * p2 + q3 * p3 < 0.0:  # the hemisphere fix
                        wk = -wk
                    ux += wk * q0
                    uy += wk * q1
                    uz += wk * q2
                    w += wk * q3
                    ex += wk * dq[f, j, 4]
                    ey += wk * dq[f, j, 5]
                    ez += wk * dq[f, j, 6]
                    we += wk * dq[f, j, 7]
                if not weighted:  # no weight at all: the bind position, as UsdSkel leaves it
                    for a in range(3):
                        out_p[f, v, a] = positions[fp, v, a]
                        if has_n:
                            out_n[f, v, a] = normals[fn, v, a]
                        if has_t:
                            out_t[f, v, a] = tangents[ft, v, a]
                    continue
                px = positions[fp, v, 0]
                py = positions[fp, v, 1]
                pz = positions[fp, v, 2]
                if scaled:
                    qx = sxx * px + sxy * py + sxz * pz
                    qy = sxy * px + syy * py + syz * pz
                    qz = sxz * px + syz * py + szz * pz
                    px = qx
                    py = qy
                    pz = qz
                norm = ux * ux + uy * uy + uz * uz + w * w
                if norm < TINY:
                    norm = TINY
                kk = 2.0 / norm
                g = ux * px + uy * py + uz * pz - we
                s0 = w * px + ex
                s1 = w * py + ey
                s2 = w * pz + ez
                x = (w * s0 + g * ux + (uy * s2 - uz * s1)) * kk - px
                y = (w * s1 + g * uy + (uz * s0 - ux * s2)) * kk - py
                z = (w * s2 + g * uz + (ux * s1 - uy * s0)) * kk - pz
                if has_offsets:
                    c = factors[v]
                    pair = np.uint64(pair_of_vertex[v])
                    x += c * directions[f, pair, 0]
                    y += c * directions[f, pair, 1]
                    z += c * directions[f, pair, 2]
                out_p[f, v, 0] = x
                out_p[f, v, 1] = y
                out_p[f, v, 2] = z
                cq = w * w - (ux * ux + uy * uy + uz * uz)
                w2 = 2.0 * w
                if has_n:
                    nx = normals[fn, v, 0]
                    ny = normals[fn, v, 1]
                    nz = normals[fn, v, 2]
                    if scaled:
                        # cofactor rows of the (symmetric) stretch, sign of its determinant kept
                        c0x = syy * szz - syz * syz
                        c0y = syz * sxz - sxy * szz
                        c0z = sxy * syz - syy * sxz
                        c1x = sxz * syz - sxy * szz
                        c1y = sxx * szz - sxz * sxz
                        c1z = sxz * sxy - sxx * syz
                        c2x = sxy * syz - sxz * syy
                        c2y = sxz * sxy - sxx * syz
                        c2z = sxx * syy - sxy * sxy
                        det = sxx * c0x + sxy * c0y + sxz * c0z
                        sign = -1.0 if det < 0.0 else 1.0
                        mx = (c0x * nx + c0y * ny + c0z * nz) * sign
                        my = (c1x * nx + c1y * ny + c1z * nz) * sign
                        mz = (c2x * nx + c2y * ny + c2z * nz) * sign
                        length = np.sqrt(mx * mx + my * my + mz * mz)
                        if length < TINY:
                            length = TINY
                        nx = mx / length
                        ny = my / length
                        nz = mz / length
                    d = 2.0 * (ux * nx + uy * ny + uz * nz)
                    _normalize_into(
                        out_n,
                        f,
                        v,
                        cq * nx + d * ux + w2 * (uy * nz - uz * ny),
                        cq * ny + d * uy + w2 * (uz * nx - ux * nz),
                        cq * nz + d * uz + w2 * (ux * ny - uy * nx),
                    )
                if has_t:
                    tx = tangents[ft, v, 0]
                    ty = tangents[ft, v, 1]
                    tz = tangents[ft, v, 2]
                    if scaled:
                        mx = sxx * tx + sxy * ty + sxz * tz
                        my = sxy * tx + syy * ty + syz * tz
                        mz = sxz * tx + syz * ty + szz * tz
                        tx = mx
                        ty = my
                        tz = mz
                    d = 2.0 * (ux * tx + uy * ty + uz * tz)
                    _normalize_into(
                        out_t,
                        f,
                        v,
                        cq * tx + d * ux + w2 * (uy * tz - uz * ty),
                        cq * ty + d * uy + w2 * (uz * tx - ux * tz),
                        cq * tz + d * uz + w2 * (ux * ty - uy * tx),
                    )


@njit(nogil=True, cache=True, error_model="numpy", fastmath=FLAGS)
def lbs_kernel(start, stop, positions, normals, tangents, joints, weights, rows, normal_rows, out_p, out_n, out_t):
    """Linear blend skinning of every vertex and frame.

    Args:
        start, stop: the vertices to skin (one thread's share).
        positions, normals, tangents: ``(Fp, N, 3)`` float64, Fp = 1 or F (normals/tangents ``(0, 0, 3)``:
            absent).
        joints ``(N, K)`` int64, weights ``(N, K)`` float64.
        rows: ``(F, J, 12)`` the joints' matrix rows 0..2 (index 4·row + column); normal_rows ``(F, J, 9)``
            the joints' normal matrices (``(0, 0, 9)`` without normals).
        out_p, out_n, out_t: ``(F, N, 3)`` float64 outputs.
    """
    frames = rows.shape[0]
    n = joints.shape[0]
    k_count = joints.shape[1]
    has_n = normals.shape[0] > 0
    has_t = tangents.shape[0] > 0
    for v0 in range(start, min(stop, n), BLOCK):
        v1 = min(stop, n, v0 + BLOCK)
        a = np.empty(12)
        c = np.empty(9)
        for f in range(frames):
            fp = f if positions.shape[0] > 1 else 0
            fn = f if normals.shape[0] > 1 else 0
            ft = f if tangents.shape[0] > 1 else 0
            for v in range(v0, v1):
                for i in range(12):
                    a[i] = 0.0
                if has_n:
                    for i in range(9):
                        c[i] = 0.0
                for k in range(k_count):
                    wk = weights[v, k]
                    if wk == 0.0:
                        continue
                    j = np.uint64(joints[v, k])
                    for i in range(12):
                        a[i] += wk * rows[f, j, i]
                    if has_n:
                        for i in range(9):
                            c[i] += wk * normal_rows[f, j, i]
                px = positions[fp, v, 0]
                py = positions[fp, v, 1]
                pz = positions[fp, v, 2]
                out_p[f, v, 0] = a[0] * px + a[1] * py + a[2] * pz + a[3]
                out_p[f, v, 1] = a[4] * px + a[5] * py + a[6] * pz + a[7]
                out_p[f, v, 2] = a[8] * px + a[9] * py + a[10] * pz + a[11]
                if has_n:
                    nx = normals[fn, v, 0]
                    ny = normals[fn, v, 1]
                    nz = normals[fn, v, 2]
                    _normalize_into(
                        out_n,
                        f,
                        v,
                        c[0] * nx + c[1] * ny + c[2] * nz,
                        c[3] * nx + c[4] * ny + c[5] * nz,
                        c[6] * nx + c[7] * ny + c[8] * nz,
                    )
                if has_t:
                    tx = tangents[ft, v, 0]
                    ty = tangents[ft, v, 1]
                    tz = tangents[ft, v, 2]
                    _normalize_into(
                        out_t,
                        f,
                        v,
                        a[0] * tx + a[1] * ty + a[2] * tz,
                        a[4] * tx + a[5] * ty + a[6] * tz,
                        a[8] * tx + a[9] * ty + a[10] * tz,
                    )


@njit(nogil=True, cache=True, error_model="numpy", fastmath=FLAGS)
def top_joint_kernel(start, stop, joints, weights, out):
    """``out[v]``: the joint of the largest weight, ties to the lowest joint (as ``base.top_joint``)."""
    k_count = joints.shape[1]
    for v in range(start, stop):
        best_w = weights[v, 0]
        for k in range(1, k_count):
            if weights[v, k] > best_w:
                best_w = weights[v, k]
        best_j = np.iinfo(np.int64).max
        for k in range(k_count):
            if weights[v, k] == best_w and joints[v, k] < best_j:
                best_j = joints[v, k]
        out[v] = best_j


@njit(nogil=True, cache=True, error_model="numpy", fastmath=FLAGS)
def ranked_kernel(start, stop, joints, weights, radii, c1, c2, c3, strength, joint_count, factors, codes, pair_codes):
    """Per vertex the compensation's set-up, as ``compensation.ranked_influences`` and ``vertex_factors``.

    Fills ``factors`` ``(N,)`` float64 and ``codes`` ``(N,)`` int64 (pair code i1·J + i2); ``pair_codes`` is an
    ``(J·J,)`` int8 table, set to 1 at every code used (so the caller finds the distinct pairs without a sort).
    """
    k_count = joints.shape[1]
    js = np.empty(k_count, np.int64)
    ws = np.empty(k_count)
    for v in range(start, stop):
        for k in range(k_count):
            js[k] = joints[v, k]
            ws[k] = weights[v, k]
        for a in range(k_count):  # a joint listed twice is one influence
            for b in range(a + 1, k_count):
                if js[a] == js[b] and ws[b] != 0.0:
                    ws[a] += ws[b]
                    ws[b] = 0.0
        for a in range(1, k_count):  # insertion sort by (-weight, joint)
            jj = js[a]
            ww = ws[a]
            b = a - 1
            while b >= 0 and (ws[b] < ww or (ws[b] == ww and js[b] > jj)):
                js[b + 1] = js[b]
                ws[b + 1] = ws[b]
                b -= 1
            js[b + 1] = jj
            ws[b + 1] = ww
        w1 = ws[0]
        w2 = ws[1] if k_count > 1 else 0.0
        w3 = ws[2] if k_count > 2 else 0.0
        i1 = js[0]
        i2 = js[1] if k_count > 1 else i1
        if not w2 > 0.0:
            i2 = i1
        if w2 > 0.0:
            x = w2 / (w1 + w2)
            polynomial = x * (c1 + x * (c2 + x * c3))
            factors[v] = polynomial * radii[v] * (w1 + w2) * (1.0 - w3 / w2) * strength
        else:
            factors[v] = 0.0
        code = i1 * joint_count + i2
        codes[v] = code
        pair_codes[code] = 1


@njit(nogil=True, cache=True, error_model="numpy", fastmath=FLAGS)
def leaf_reach_kernel(positions, dominant, slot, heads, directions, length):
    """``length[l]`` = max(0, farthest projection on leaf ``l``'s axis of the vertices it dominates) (serial)."""
    for v in range(positions.shape[0]):
        leaf = slot[dominant[v]]
        if leaf >= 0:
            reach = (
                (positions[v, 0] - heads[leaf, 0]) * directions[leaf, 0]
                + (positions[v, 1] - heads[leaf, 1]) * directions[leaf, 1]
                + (positions[v, 2] - heads[leaf, 2]) * directions[leaf, 2]
            )
            if reach > length[leaf]:
                length[leaf] = reach


LANES = 64
"""Vertices the segment search carries through each segment together: independent lanes the compiler vectorises."""


@njit(nogil=True, cache=True, error_model="numpy", fastmath=FLAGS)
def segment_distance_kernel(start, stop, points, segments, out):
    """``out[v]``: distance from ``points[v]`` to the nearest segment (``radii``'s rule).

    Vertices go through the segments LANES at a time, each lane keeping its own minimum, so the inner loop over
    the lanes has no dependency between iterations and becomes vector code (the same operations per vertex as one
    vertex at a time, hence the same result bit for bit).

    Args:
        segments: ``(7, S)`` per segment its start, its span (end - start) and 1 / |span|² (0 for a point).
    """
    s_count = segments.shape[1]
    px = np.empty(LANES)
    py = np.empty(LANES)
    pz = np.empty(LANES)
    best = np.empty(LANES)
    for first in range(start, stop, LANES):
        lanes = min(LANES, stop - first)
        for i in range(lanes):
            px[i] = points[first + i, 0]
            py[i] = points[first + i, 1]
            pz[i] = points[first + i, 2]
            best[i] = np.inf
        for s in range(s_count):
            ax = segments[0, s]
            ay = segments[1, s]
            az = segments[2, s]
            dx = segments[3, s]
            dy = segments[4, s]
            dz = segments[5, s]
            inverse = segments[6, s]
            for i in range(lanes):
                rx = px[i] - ax
                ry = py[i] - ay
                rz = pz[i] - az
                t = min(max((rx * dx + ry * dy + rz * dz) * inverse, 0.0), 1.0)
                ex = rx - t * dx
                ey = ry - t * dy
                ez = rz - t * dz
                best[i] = min(best[i], ex * ex + ey * ey + ez * ez)
        for i in range(lanes):
            out[first + i] = np.sqrt(best[i])


@njit(nogil=True, cache=True, error_model="numpy", fastmath=FLAGS)
def corrective_kernel(
    start,
    stop,
    joints,
    weights,
    rows,
    normal_rows,
    base,
    base_normals,
    posed,
    posed_normals,
    position_floor,
    ill_conditioned,
    shared_inverse,
    out_p,
    out_n,
    bad,
):
    """Corrective morph deltas (``dqtool.bake.morph.corrective_deltas``): the bind-space offsets that make linear
    skinning of ``base + delta`` land on ``posed``.

    Args:
        start, stop: the vertices (one thread's share).
        joints ``(N, K)`` int64, weights ``(N, K)`` float64.
        rows: ``(F, J, 12)`` joint matrix rows 0..2; normal_rows ``(F, J, 9)`` joint normal matrices (``(0, 0, 9)``:
            no normals).
        base, base_normals: ``(N, 3)`` bind positions and normals (normals ``(0, 3)``: none).
        posed, posed_normals: ``(F, N, 3)`` the method's result (normals ``(0, 0, 3)``: none).
        position_floor: deltas shorter than this are 0 (normals: 1e-7).
        ill_conditioned: ``|det A| < ill_conditioned · (|A|_F / sqrt 3)³`` marks ``bad`` and leaves the delta to
            the caller's pseudo-inverse.
        shared_inverse: every joint's normal matrix is its upper 3x3 (rotations): the normals take the positions'
            inverse, and ``normal_rows`` is not read.
        out_p, out_n: ``(F, N, 3)`` deltas (float32 or float64); bad: ``(F, N, 2)`` bool, [..., 0] positions,
            [..., 1] normals.
    """
    frames = rows.shape[0]
    n = joints.shape[0]
    k_count = joints.shape[1]
    has_n = posed_normals.shape[0] > 0
    a = np.empty(12)
    c = np.empty(9)
    inv = np.empty(9)
    for v0 in range(start, min(stop, n), BLOCK):
        v1 = min(stop, n, v0 + BLOCK)
        for f in range(frames):
            for v in range(v0, v1):
                count = 0
                for k in range(k_count):
                    if weights[v, k] > 0.0:
                        count += 1
                single = count <= 1  # one bone: linear and dual quaternion skinning agree, the delta is 0
                for i in range(12):
                    a[i] = 0.0
                for i in range(9):
                    c[i] = 0.0
                for k in range(k_count):
                    wk = weights[v, k]
                    if wk == 0.0:
                        continue
                    j = np.uint64(joints[v, k])
                    for i in range(12):
                        a[i] += wk * rows[f, j, i]
                    if has_n and not shared_inverse:
                        for i in range(9):
                            c[i] += wk * normal_rows[f, j, i]
                # positions: A^-1 (p* - b) - base
                ok = _inverse3(a[0], a[1], a[2], a[4], a[5], a[6], a[8], a[9], a[10], ill_conditioned, inv)
                bad[f, v, 0] = not ok  # counted even for one bone, as the numpy path counts it
                bad[f, v, 1] = False
                if single:
                    for i in range(3):
                        out_p[f, v, i] = 0.0
                        if has_n:
                            out_n[f, v, i] = 0.0
                    continue
                if ok:
                    qx = posed[f, v, 0] - a[3]
                    qy = posed[f, v, 1] - a[7]
                    qz = posed[f, v, 2] - a[11]
                    dx = inv[0] * qx + inv[1] * qy + inv[2] * qz - base[v, 0]
                    dy = inv[3] * qx + inv[4] * qy + inv[5] * qz - base[v, 1]
                    dz = inv[6] * qx + inv[7] * qy + inv[8] * qz - base[v, 2]
                    if np.sqrt(dx * dx + dy * dy + dz * dz) < position_floor:
                        dx = 0.0
                        dy = 0.0
                        dz = 0.0
                    out_p[f, v, 0] = dx
                    out_p[f, v, 1] = dy
                    out_p[f, v, 2] = dz
                if has_n:
                    if not shared_inverse:
                        ok = _inverse3(c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8], ill_conditioned, inv)
                    bad[f, v, 1] = not ok
                    if ok:
                        nx = posed_normals[f, v, 0]
                        ny = posed_normals[f, v, 1]
                        nz = posed_normals[f, v, 2]
                        wx = inv[0] * nx + inv[1] * ny + inv[2] * nz
                        wy = inv[3] * nx + inv[4] * ny + inv[5] * nz
                        wz = inv[6] * nx + inv[7] * ny + inv[8] * nz
                        length = np.sqrt(wx * wx + wy * wy + wz * wz)
                        if length < 1e-30:
                            length = 1e-30
                        dx = wx / length - base_normals[v, 0]
                        dy = wy / length - base_normals[v, 1]
                        dz = wz / length - base_normals[v, 2]
                        if np.sqrt(dx * dx + dy * dy + dz * dz) < 1e-7:
                            dx = 0.0
                            dy = 0.0
                            dz = 0.0
                        out_n[f, v, 0] = dx
                        out_n[f, v, 1] = dy
                        out_n[f, v, 2] = dz


@njit(nogil=True, cache=True, error_model="numpy", fastmath=FLAGS, inline="always")
def _inverse3(m00, m01, m02, m10, m11, m12, m20, m21, m22, ill_conditioned, inv):
    """The inverse of a 3x3 matrix (by rows) into ``inv`` (row-major), through its adjugate; False (and ``inv``
    untouched) when ``|det| < ill_conditioned · (|M|_F / sqrt 3)³``."""
    # columns of the adjugate are the cross products of the rows
    c0x = m11 * m22 - m12 * m21
    c0y = m12 * m20 - m10 * m22
    c0z = m10 * m21 - m11 * m20
    c1x = m21 * m02 - m22 * m01
    c1y = m22 * m00 - m20 * m02
    c1z = m20 * m01 - m21 * m00
    c2x = m01 * m12 - m02 * m11
    c2y = m02 * m10 - m00 * m12
    c2z = m00 * m11 - m01 * m10
    det = m00 * c0x + m01 * c0y + m02 * c0z
    frobenius = np.sqrt(
        m00 * m00 + m01 * m01 + m02 * m02 + m10 * m10 + m11 * m11 + m12 * m12 + m20 * m20 + m21 * m21 + m22 * m22
    ) / np.sqrt(3.0)
    if abs(det) < ill_conditioned * frobenius * frobenius * frobenius:
        return False
    inv[0] = c0x / det
    inv[1] = c1x / det
    inv[2] = c2x / det
    inv[3] = c0y / det
    inv[4] = c1y / det
    inv[5] = c2y / det
    inv[6] = c0z / det
    inv[7] = c1z / det
    inv[8] = c2z / det
    return True


@njit(nogil=True, cache=True, error_model="numpy", fastmath=FLAGS)
def pair_offsets_kernel(start, stop, rotations, directions, first, second, rank, epsilon, out):
    """``compensation.pair_offsets`` for pairs ``start..stop``: per frame and joint pair, the offset direction times
    ``min(1, 2 sqrt(1 - RQ.w))`` (0 where there is nothing to do).

    Args:
        rotations: ``(F, J, 4)`` xyzw; directions: ``(F, J, 3)`` unit limb directions.
        first, second: ``(P,)`` int64 joints i1, i2; rank: ``(J,)`` int64 depth-order rank.
        epsilon: ``AXIS_EPSILON``.
        out: ``(F, P, 3)`` float64.
    """
    frames = rotations.shape[0]
    for p in range(start, stop):
        i = np.uint64(first[p])
        k = np.uint64(second[p])
        sign = 1.0 if rank[i] < rank[k] else -1.0
        for f in range(frames):
            ax = rotations[f, i, 0]
            ay = rotations[f, i, 1]
            az = rotations[f, i, 2]
            aw = rotations[f, i, 3]
            bx = -rotations[f, k, 0]  # conjugate of the second
            by = -rotations[f, k, 1]
            bz = -rotations[f, k, 2]
            bw = rotations[f, k, 3]
            qx = aw * bx + ax * bw + ay * bz - az * by
            qy = aw * by - ax * bz + ay * bw + az * bx
            qz = aw * bz + ax * by - ay * bx + az * bw
            qw = aw * bw - ax * bx - ay * by - az * bz
            if qw < 0.0:
                qx = -qx
                qy = -qy
                qz = -qz
                qw = -qw
            sine = np.sqrt(qx * qx + qy * qy + qz * qz)
            cx = directions[f, i, 0] + directions[f, k, 0]
            cy = directions[f, i, 1] + directions[f, k, 1]
            cz = directions[f, i, 2] + directions[f, k, 2]
            length = np.sqrt(cx * cx + cy * cy + cz * cz)
            if not (sine >= epsilon and length >= epsilon):
                out[f, p, 0] = 0.0
                out[f, p, 1] = 0.0
                out[f, p, 2] = 0.0
                continue
            vx = qx / sine
            vy = qy / sine
            vz = qz / sine
            bx = sign * cx / length
            by = sign * cy / length
            bz = sign * cz / length
            along = vx * bx + vy * by + vz * bz
            angle = min(1.0, 2.0 * np.sqrt(max(1.0 - qw, 0.0)))
            out[f, p, 0] = (bx - vx * along) * angle
            out[f, p, 1] = (by - vy * along) * angle
            out[f, p, 2] = (bz - vz * along) * angle


@njit(nogil=True, cache=True, error_model="numpy")
def delta_kernel(start, stop, values, base, out, nonzero, lows, highs, finite):
    """Morph target deltas of vertices ``start:stop`` in one pass: ``out`` = float32 of ``values - base`` (or of
    ``values`` when ``base`` has no rows), each vertex-frame's non-zero flag, per-block (BLOCK vertices) minimum
    and maximum of the float32 values, and a per-block flag of all being finite.  Plain IEEE arithmetic: the values
    are the numpy path's own, bit for bit.

    ``values`` (F, N, 3) float, ``base`` (N, 3) float64 or (0, 3); ``out`` (F, N, 3) float32, ``nonzero`` (F, N)
    bool, ``lows``/``highs`` (F, ceil(N / BLOCK), 3) float32, ``finite`` (F, ceil(N / BLOCK)) bool.
    """
    subtract = base.shape[0] > 0
    for f in range(values.shape[0]):
        for block_start in range(start, stop, BLOCK):
            b = block_start // BLOCK
            low = np.full(3, np.inf, np.float32)
            high = np.full(3, -np.inf, np.float32)
            ok = True
            for v in range(block_start, min(block_start + BLOCK, stop)):
                any_set = False
                for c in range(3):
                    x = values[f, v, c] - base[v, c] if subtract else values[f, v, c]
                    y = np.float32(x)
                    out[f, v, c] = y
                    if y != 0:
                        any_set = True
                    if y - y != 0:  # NaN or infinity
                        ok = False
                    if y < low[c]:
                        low[c] = y
                    if y > high[c]:
                        high[c] = y
                nonzero[f, v] = any_set
            for c in range(3):
                lows[f, b, c] = low[c]
                highs[f, b, c] = high[c]
            finite[f, b] = ok
