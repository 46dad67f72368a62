"""The objective's inner loop compiled: one stage's forward kinematics and cost over the
distance maps in one call (numba), beside the plain-numpy path of
:class:`mvpose.fit.objective.StageObjective` that defines it.

A search evaluates the objective about 1,500 times a frame, each over a few hundred sample
points. In numpy every evaluation is some sixty small array operations, and their Python
overhead, not the arithmetic, is what costs (about 0.4 ms an evaluation). Here the same
arithmetic -- the stage's joints (:class:`mvpose.skeleton.KinematicPlan`, or the torso's rigid
turn and planted arms), the sample points, anchors and outline capsules projected through each
camera's pinhole and lens model, the bilinear lookups in the distance maps and every term in
the same order -- runs as one compiled loop (a few microseconds).

The numpy path stays the reference: :class:`StageKernel` is used only where it computes the
same thing (``lookup="dt"``, every point in front of every camera; otherwise it returns NaN and
the caller takes the numpy path), and ``tests/test_kernel.py`` checks the two equal to 1e-9
relative on real stages. Without numba, or with ``MVPOSE_KERNEL=numpy`` in the environment, the
numpy path runs everywhere (slower, the same results up to the order of floating-point sums).

Compiled functions are cached on disk (numba's ``cache=True``, beside this file), so only a
run right after installing pays the compilation (a few seconds, done while the first frame's
features are extracted: :func:`warm_up`).
"""
from __future__ import annotations

import math
import os

import numpy as np

try:  # numba is a dependency; the numpy path is the fallback and the reference
    import numba
except ImportError:  # pragma: no cover - exercised by MVPOSE_KERNEL=numpy in the tests
    numba = None

#: Whether the compiled kernel is used (numba importable and not switched off).
AVAILABLE = numba is not None and os.environ.get("MVPOSE_KERNEL", "numba").lower() != "numpy"


def _jit(f):
    return numba.njit(cache=True, nogil=True)(f) if numba is not None else f


def _inline(f):
    """A helper of the compiled functions, inlined into them (not compiled on its own: each
    compiled function costs numba a fixed second or so)."""
    return numba.njit(inline="always")(f) if numba is not None else f


@_inline
def _rotation(rx, ry, rz, R):
    """``Rz @ Ry @ Rx`` into R (3, 3) (:func:`mvpose.skeleton.rotation_xyz`)."""
    cx, sx = math.cos(rx), math.sin(rx)
    cy, sy = math.cos(ry), math.sin(ry)
    cz, sz = math.cos(rz), math.sin(rz)
    R[0, 0] = cz * cy
    R[0, 1] = cz * sy * sx - sz * cx
    R[0, 2] = cz * sy * cx + sz * sx
    R[1, 0] = sz * cy
    R[1, 1] = sz * sy * sx + cz * cx
    R[1, 2] = sz * sy * cx - cz * sx
    R[2, 0] = -sy
    R[2, 1] = cy * sx
    R[2, 2] = cy * cx


@_inline
def _fk_plan(p, J, F, st_bone, st_parent, st_ja, st_jb, st_off, st_axk, st_axi):
    """:meth:`mvpose.skeleton.KinematicPlan.apply`: the plan's bones placed in J (15, 3) and
    their world frames in F (bones, 3, 3), parents first. (Scalar loops only: array expressions
    cost numba several times the compile time.)"""
    R = np.empty((3, 3))
    a = np.empty(3)
    for s in range(st_bone.shape[0]):
        a[0] = 0.0
        a[1] = 0.0
        a[2] = 0.0
        have = False
        for q in range(3):
            k = st_axk[s, q]
            if k >= 0:
                have = True
                a[k] = p[st_axi[s, q]]
        par = st_parent[s]
        b = st_bone[s]
        if have:
            _rotation(a[0], a[1], a[2], R)
        else:
            for i in range(3):
                for j in range(3):
                    R[i, j] = 1.0 if i == j else 0.0
        for i in range(3):
            for j in range(3):
                if par >= 0:
                    F[b, i, j] = F[par, i, 0] * R[0, j] + F[par, i, 1] * R[1, j] + F[par, i, 2] * R[2, j]
                else:
                    F[b, i, j] = R[i, j]
        ja, jb = st_ja[s], st_jb[s]
        for c in range(3):
            J[jb, c] = J[ja, c] + F[b, c, 0] * st_off[s, 0] + F[b, c, 1] * st_off[s, 1] + F[b, c, 2] * st_off[s, 2]


@_inline
def _two_bone_ik(J, ja, jmid, jend, ex, ey, ez, ax, ay, az, side, l1, l2):
    """:func:`mvpose.skeleton.two_bone_ik` (the same scalar arithmetic): the chain from joint
    ``ja`` of J reaching for (ex, ey, ez), its middle and end joints written into J."""
    rx, ry, rz = J[ja, 0], J[ja, 1], J[ja, 2]
    dx, dy, dz = ex - rx, ey - ry, ez - rz
    d = math.sqrt(dx * dx + dy * dy + dz * dz)
    if d < 1e-9:
        dx, dy, dz, d = 0.0, 0.0, -1.0, 1.0
    dx, dy, dz = dx / d, dy / d, dz / d
    k = ax * dx + ay * dy + az * dz
    nx, ny, nz = ax - k * dx, ay - k * dy, az - k * dz
    nn = math.sqrt(nx * nx + ny * ny + nz * nz)
    if nn < 1e-9:
        nx, ny, nz = dy, -dx, 0.0
        nn = max(math.sqrt(nx * nx + ny * ny), 1e-12)
    nx, ny, nz = nx / nn, ny / nn, nz / nn
    fx, fy, fz = side * (ny * dz - nz * dy), side * (nz * dx - nx * dz), side * (nx * dy - ny * dx)
    d_c = min(max(d, abs(l1 - l2) + 1e-9), l1 + l2)
    ca = min(1.0, max(-1.0, (l1 * l1 + d_c * d_c - l2 * l2) / (2.0 * l1 * d_c)))
    sa = math.sqrt(1.0 - ca * ca)
    J[jmid, 0] = rx + l1 * (ca * dx + sa * fx)
    J[jmid, 1] = ry + l1 * (ca * dy + sa * fy)
    J[jmid, 2] = rz + l1 * (ca * dz + sa * fz)
    J[jend, 0] = rx + d_c * dx
    J[jend, 1] = ry + d_c * dy
    J[jend, 2] = rz + d_c * dz


@_inline
def _fk_torso(p, J, rot0, tr0, rigid_m, rigid_L, R0, pelvis0, pl_j, pl_end, pl_axis, pl_side, pl_len):
    """The torso stage's joints: every moved joint turned rigidly about the pelvis, the planted
    arms' ends turned with the torso's tilt and reached by two-bone IK (``StageObjective._joints``)."""
    R = np.empty((3, 3))
    _rotation(p[rot0], p[rot0 + 1], p[rot0 + 2], R)
    for i in range(rigid_m.shape[0]):
        j = rigid_m[i]
        for c in range(3):
            J[j, c] = p[tr0 + c] + rigid_L[i, 0] * R[c, 0] + rigid_L[i, 1] * R[c, 1] + rigid_L[i, 2] * R[c, 2]
    if pl_j.shape[0] == 0:
        return
    # _tilt(R @ R0.T): R's turn less its twist about the vertical
    D = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            D[i, j] = R[i, 0] * R0[j, 0] + R[i, 1] * R0[j, 1] + R[i, 2] * R0[j, 2]
    w = 0.5 * math.sqrt(max(0.0, 1.0 + D[0, 0] + D[1, 1] + D[2, 2]))
    vz = (D[1, 0] - D[0, 1]) / max(4.0 * w, 1e-12)
    yaw = 2.0 * math.atan2(vz, w)
    c, s = math.cos(yaw), math.sin(yaw)
    T = np.empty((3, 3))  # D @ [[c, s, 0], [-s, c, 0], [0, 0, 1]]
    for i in range(3):
        T[i, 0] = D[i, 0] * c - D[i, 1] * s
        T[i, 1] = D[i, 0] * s + D[i, 1] * c
        T[i, 2] = D[i, 2]
    target = np.empty(3)
    for k in range(pl_j.shape[0]):
        for i in range(3):
            target[i] = pelvis0[i] + T[i, 0] * (pl_end[k, 0] - pelvis0[0]) + T[i, 1] * (pl_end[k, 1] - pelvis0[1]) \
                + T[i, 2] * (pl_end[k, 2] - pelvis0[2])
        _two_bone_ik(J, pl_j[k, 0], pl_j[k, 1], pl_j[k, 2], target[0], target[1], target[2], pl_axis[k, 0],
                     pl_axis[k, 1], pl_axis[k, 2], pl_side[k], pl_len[k, 0], pl_len[k, 1])


@_jit
def _joints(x, base, index, J0, F0, torso, plan, rigid):
    p = base.copy()
    for i in range(index.shape[0]):
        p[index[i]] = x[i]
    J = J0.copy()
    if torso:
        _fk_torso(p, J, rigid[0], rigid[1], rigid[2], rigid[3], rigid[4], rigid[5], rigid[6], rigid[7], rigid[8],
                  rigid[9], rigid[10])
    else:
        _fk_plan(p, J, F0.copy(), plan[0], plan[1], plan[2], plan[3], plan[4], plan[5], plan[6])
    return J


@_inline
def _bilinear(maps, v, c, u, w, ox, oy, wl, hl, s):
    gx = (u - ox) * s
    gy = (w - oy) * s
    cx = min(max(gx, 0.0), wl)
    cy = min(max(gy, 0.0), hl)
    extra = (abs(gx - cx) + abs(gy - cy)) * (1.0 / s)
    ix = int(cx)
    iy = int(cy)
    fx = cx - ix
    fy = cy - iy
    gx1 = 1 - fx
    a = maps[v, c, iy, ix] * gx1 + maps[v, c, iy, ix + 1] * fx
    b = maps[v, c, iy + 1, ix] * gx1 + maps[v, c, iy + 1, ix + 1] * fx
    return a + (b - a) * fy + extra


@_jit
def _cost(x, J, n, t, cams, maps_t, samples_t, anchors_t, outline_t, params_t):
    """One evaluation's cost (NaN where a point is behind a camera: the caller's numpy path
    handles that case)."""
    Rc, tc, Kc, dist, has_dist = cams
    maps, scale, origin, size = maps_t
    fa, fb, inside, use_sides, side_v, side_i, side_c1, side_c2, pointwise, cap = samples_t
    an_idx, an_c, an_w, an_weight, an_cap = anchors_t
    ol_a, ol_b, ol_fr, ol_fixed, has_fixed, ol_pts, ol_w, ol_weight, ol_cap, n_bones = outline_t
    lim_k, lim_lo, lim_hi, lim_w, tmp_w, ref, ref_scale, has_ref, rest_k, rest_s, rest_w = params_t
    V = Rc.shape[0]
    nb = fa.shape[0]
    na = an_idx.shape[0]
    no = ol_a.shape[0]
    ns = nb * n
    M = ns + na + 3 * no
    X = np.empty((M, 3))
    for r in range(nb):
        for i in range(n):
            for c in range(3):
                A = J[fa[r], c]
                X[r * n + i, c] = A + t[i] * (J[fb[r], c] - A)
    for k in range(na):
        for c in range(3):
            X[ns + k, c] = J[an_idx[k], c]
    o = ns + na
    for k in range(no):
        for c in range(3):
            A = J[ol_a[k], c]
            B = J[ol_b[k], c]
            X[o + k, c] = A
            X[o + no + k, c] = B
            X[o + 2 * no + k, c] = 0.5 * (A + B)
    uv = np.empty((V, M, 2))
    z = np.empty((V, M))
    for v in range(V):
        for m in range(M):
            xc = Rc[v, 0, 0] * X[m, 0] + Rc[v, 0, 1] * X[m, 1] + Rc[v, 0, 2] * X[m, 2] + tc[v, 0]
            yc = Rc[v, 1, 0] * X[m, 0] + Rc[v, 1, 1] * X[m, 1] + Rc[v, 1, 2] * X[m, 2] + tc[v, 1]
            zc = Rc[v, 2, 0] * X[m, 0] + Rc[v, 2, 1] * X[m, 1] + Rc[v, 2, 2] * X[m, 2] + tc[v, 2]
            if not zc > 1e-9:
                return math.nan
            xn = xc / zc
            yn = yc / zc
            if has_dist[v]:
                k1, k2, p1, p2, k3, k4, k5, k6 = dist[v, 0], dist[v, 1], dist[v, 2], dist[v, 3], dist[v, 4], \
                    dist[v, 5], dist[v, 6], dist[v, 7]
                r2 = xn * xn + yn * yn
                radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
                xd = xn * radial + 2 * p1 * xn * yn + p2 * (r2 + 2 * xn * xn)
                yd = yn * radial + p1 * (r2 + 2 * yn * yn) + 2 * p2 * xn * yn
            else:
                xd, yd = xn, yn
            uv[v, m, 0] = Kc[v, 0] * xd + Kc[v, 1] * yd + Kc[v, 2]
            uv[v, m, 1] = Kc[v, 3] * yd + Kc[v, 4]
            z[v, m] = zc
    total = 0.0
    # eq. 4's sides (pointwise and capped, or per bone and view), then inside
    if use_sides:
        acc = 0.0
        g = 0.0
        for k in range(side_v.shape[0]):
            v = side_v[k]
            u, w = uv[v, side_i[k], 0], uv[v, side_i[k], 1]
            ox, oy = origin[v, 0], origin[v, 1]
            wl, hl = size[v, 0] - 1.001, size[v, 1] - 1.001
            d1 = _bilinear(maps, v, side_c1[k], u, w, ox, oy, wl, hl, scale)
            d2 = _bilinear(maps, v, side_c2[k], u, w, ox, oy, wl, hl, scale)
            if pointwise:
                dd = abs(d1 - d2)
                if cap > 0:
                    dd = min(dd, cap)
                acc += dd
            else:
                g += d1 - d2
                if (k + 1) % n == 0:
                    acc += abs(g)
                    g = 0.0
        total += acc
    if inside > 0:
        acc = 0.0
        for v in range(V):
            ox, oy = origin[v, 0], origin[v, 1]
            wl, hl = size[v, 0] - 1.001, size[v, 1] - 1.001
            for i in range(ns):
                acc += _bilinear(maps, v, 0, uv[v, i, 0], uv[v, i, 1], ox, oy, wl, hl, scale)
        total += inside * acc
    if na:
        acc = 0.0
        for v in range(V):
            for a in range(na):
                e = math.nan
                u, w = uv[v, ns + a, 0], uv[v, ns + a, 1]
                for q in range(an_c.shape[2]):
                    cx, cy = an_c[v, a, q, 0], an_c[v, a, q, 1]
                    if math.isnan(cx) or math.isnan(cy):
                        continue
                    d = math.sqrt((cx - u) ** 2 + (cy - w) ** 2)
                    if math.isnan(e) or d < e:
                        e = d
                if not math.isnan(e):
                    acc += min(e, an_cap) * an_w[a]
        total += an_weight * n * acc
    if no:
        acc = 0.0
        Q = ol_pts.shape[1]
        seg = np.empty((no, 6))  # per moving capsule of a view: a, b - a, 1 / |b - a|^2, radius
        for v in range(V):
            for k in range(no):
                ax, ay = uv[v, o + k, 0], uv[v, o + k, 1]
                abx, aby = uv[v, o + no + k, 0] - ax, uv[v, o + no + k, 1] - ay
                seg[k, 0], seg[k, 1], seg[k, 2], seg[k, 3] = ax, ay, abx, aby
                seg[k, 4] = 1.0 / max(abx * abx + aby * aby, 1e-9)
                seg[k, 5] = ol_fr[v, k] / max(z[v, o + 2 * no + k], 0.1)
            for q in range(Q):
                qx, qy = ol_pts[v, q, 0], ol_pts[v, q, 1]
                dmin = math.inf
                for k in range(no):
                    abx, aby = seg[k, 2], seg[k, 3]
                    aqx, aqy = qx - seg[k, 0], qy - seg[k, 1]
                    tt = (aqx * abx + aqy * aby) * seg[k, 4]
                    tt = min(max(tt, 0.0), 1.0)
                    dx, dy = aqx - tt * abx, aqy - tt * aby
                    d = math.sqrt(dx * dx + dy * dy) - seg[k, 5]
                    if d < dmin:
                        dmin = d
                if has_fixed:
                    f = ol_fixed[v, q]
                    if math.isnan(f):
                        dmin = math.nan
                    elif f < dmin:
                        dmin = f
                if math.isnan(dmin):
                    dmin = ol_cap
                acc += min(abs(dmin), ol_cap) * ol_w[v, q]
        total += ol_weight * n * n_bones * acc
    # the parameters' terms: limits, temporal prior, rest prior
    if lim_w > 0 and lim_k.shape[0]:
        viol_lo = 0.0
        viol_hi = 0.0
        for k in range(lim_k.shape[0]):
            xv = x[lim_k[k]]
            viol_lo += max(lim_lo[k] - xv, 0.0)
            viol_hi += max(xv - lim_hi[k], 0.0)
        total += lim_w * n * math.degrees(viol_lo + viol_hi)
    if tmp_w > 0 and has_ref:
        acc = 0.0
        for k in range(x.shape[0]):
            e = (x[k] - ref[k]) / ref_scale[k]
            acc += e * e
        total += tmp_w * n * acc
    if rest_w > 0 and rest_k.shape[0]:
        acc = 0.0
        for k in range(rest_k.shape[0]):
            e = x[rest_k[k]] / rest_s[k]
            acc += e * e
        total += rest_w * n * acc
    return total


#: the kinds of step of :func:`_nelder_mead`'s trace, by code (those of mvpose.fit.neldermead)
STEP_KINDS = ("init", "reflect", "expand", "contract_outside", "contract_inside", "shrink")


@_jit
def _f_at(x, base, index, J0, F0, torso, plan, rigid, n, t, cams, maps_t, samples_t, anchors_t, outline_t,
          params_t, J_out):
    J = _joints(x, base, index, J0, F0, torso, plan, rigid)
    for i in range(J.shape[0]):
        for c in range(3):
            J_out[i, c] = J[i, c]
    return _cost(x, J, n, t, cams, maps_t, samples_t, anchors_t, outline_t, params_t)


@_jit
def _stable_order(fs):
    """``np.argsort(fs, kind="stable")`` (insertion sort: a handful of vertices)."""
    m = fs.shape[0]
    order = np.arange(m)
    for i in range(1, m):
        k = order[i]
        j = i - 1
        while j >= 0 and fs[order[j]] > fs[k]:
            order[j + 1] = order[j]
            j -= 1
        order[j + 1] = k
    return order


@_jit
def _nelder_mead(x0, steps, xtol, max_iter, max_evals, emb_idx, etol, base, index, J0, F0, torso, plan, rigid, n,
                 t, cams, maps_t, samples_t, anchors_t, outline_t, params_t):
    """:func:`mvpose.fit.neldermead.minimize` over the compiled objective, step for step (the
    same coefficients, order of operations, ties and stopping rules; ``emb_idx`` the joints of
    the embedding, none for no embedding). Returns (simplices, costs, kinds, iterations,
    n_evals, converged, ok); ``ok`` False when an evaluation needed the numpy path (a point
    behind a camera), and the search must be run there."""
    RHO, CHI, GAMMA, SIGMA = 1.0, 2.0, 0.5, 0.5
    d = x0.shape[0]
    m = d + 1
    ne = emb_idx.shape[0]
    sim = np.empty((m, d))
    for i in range(m):
        for j in range(d):
            sim[i, j] = x0[j]
        if i > 0:
            sim[i, i - 1] += steps[i - 1]
    fs = np.empty(m)
    Jv = np.empty((J0.shape[0], 3))
    Je = np.empty((J0.shape[0], 3))
    emb = np.empty((m, ne, 3))
    n_evals = 0
    sims = np.empty((max_iter + 1, m, d))
    costs = np.empty((max_iter + 1, m))
    kinds = np.zeros(max_iter + 1, np.int64)
    for i in range(m):
        v = _f_at(sim[i], base, index, J0, F0, torso, plan, rigid, n, t, cams, maps_t, samples_t, anchors_t,
                  outline_t, params_t, Jv)
        n_evals += 1
        if math.isnan(v):
            return sims, costs, kinds, 0, n_evals, False, False
        fs[i] = v if math.isfinite(v) else math.inf
        for q in range(ne):
            for c in range(3):
                emb[i, q, c] = Jv[emb_idx[q], c]
    sim2 = np.empty((m, d))
    fs2 = np.empty(m)
    emb2 = np.empty((m, ne, 3))
    order = _stable_order(fs)
    for i in range(m):  # plain loops, not fancy indexing: numba compiles those slowly
        k = order[i]
        fs2[i] = fs[k]
        costs[0, i] = fs[k]
        for j in range(d):
            sim2[i, j] = sim[k, j]
            sims[0, i, j] = sim[k, j]
        for q in range(ne):
            for c in range(3):
                emb2[i, q, c] = emb[k, q, c]
    sim, sim2 = sim2, sim
    fs, fs2 = fs2, fs
    emb, emb2 = emb2, emb
    it = 0
    xbar = np.empty(d)
    xr = np.empty(d)
    xe = np.empty(d)
    xc = np.empty(d)
    while True:
        # done(): the diameter, or the embedded points, within tolerance
        diam = 0.0
        for i in range(1, m):
            acc = 0.0
            for j in range(d):
                e = sim[i, j] - sim[0, j]
                acc += e * e
            diam = max(diam, math.sqrt(acc))
        converged = diam <= xtol
        if not converged and ne > 0 and d > 0:
            worst_e = 0.0
            for i in range(1, m):
                for q in range(ne):
                    acc = 0.0
                    for c in range(3):
                        e = emb[i, q, c] - emb[0, q, c]
                        acc += e * e
                    worst_e = max(worst_e, acc)
            converged = math.sqrt(worst_e) <= etol
        if converged or it >= max_iter or n_evals >= max_evals:
            break
        it += 1
        for j in range(d):
            acc = 0.0
            for i in range(d):
                acc += sim[i, j]
            xbar[j] = acc / d
        for j in range(d):
            xr[j] = (1 + RHO) * xbar[j] - RHO * sim[d, j]
        fr = _f_at(xr, base, index, J0, F0, torso, plan, rigid, n, t, cams, maps_t, samples_t, anchors_t, outline_t,
                   params_t, Jv)
        n_evals += 1
        if math.isnan(fr):
            return sims, costs, kinds, it, n_evals, False, False
        if not math.isfinite(fr):
            fr = math.inf
        kind = 0
        new = xr
        fnew = fr
        if fr < fs[0]:
            for j in range(d):
                xe[j] = xbar[j] + CHI * (xr[j] - xbar[j])
            for i in range(Jv.shape[0]):
                for c in range(3):
                    Je[i, c] = Jv[i, c]
            fe = _f_at(xe, base, index, J0, F0, torso, plan, rigid, n, t, cams, maps_t, samples_t, anchors_t,
                       outline_t, params_t, Jv)
            n_evals += 1
            if math.isnan(fe):
                return sims, costs, kinds, it, n_evals, False, False
            if not math.isfinite(fe):
                fe = math.inf
            if fe < fr:
                kind, new, fnew = 2, xe, fe
            else:
                kind, new, fnew = 1, xr, fr
                for i in range(Jv.shape[0]):
                    for c in range(3):
                        Jv[i, c] = Je[i, c]
        elif fr < fs[d - 1]:
            kind = 1
        elif fr < fs[d]:
            for j in range(d):
                xc[j] = xbar[j] + GAMMA * (xr[j] - xbar[j])
            fc = _f_at(xc, base, index, J0, F0, torso, plan, rigid, n, t, cams, maps_t, samples_t, anchors_t,
                       outline_t, params_t, Jv)
            n_evals += 1
            if math.isnan(fc):
                return sims, costs, kinds, it, n_evals, False, False
            if not math.isfinite(fc):
                fc = math.inf
            if fc <= fr:
                kind, new, fnew = 3, xc, fc
        else:
            for j in range(d):
                xc[j] = sim[d, j] + GAMMA * (xbar[j] - sim[d, j])
            fcc = _f_at(xc, base, index, J0, F0, torso, plan, rigid, n, t, cams, maps_t, samples_t, anchors_t,
                        outline_t, params_t, Jv)
            n_evals += 1
            if math.isnan(fcc):
                return sims, costs, kinds, it, n_evals, False, False
            if not math.isfinite(fcc):
                fcc = math.inf
            if fcc < fs[d]:
                kind, new, fnew = 4, xc, fcc
        if kind == 0:
            kind = 5
            for i in range(1, m):
                for j in range(d):
                    sim[i, j] = sim[0, j] + SIGMA * (sim[i, j] - sim[0, j])
                v = _f_at(sim[i], base, index, J0, F0, torso, plan, rigid, n, t, cams, maps_t, samples_t, anchors_t,
                          outline_t, params_t, Jv)
                n_evals += 1
                if math.isnan(v):
                    return sims, costs, kinds, it, n_evals, False, False
                fs[i] = v if math.isfinite(v) else math.inf
                for q in range(ne):
                    for c in range(3):
                        emb[i, q, c] = Jv[emb_idx[q], c]
        else:
            for j in range(d):
                sim[d, j] = new[j]
            fs[d] = fnew
            for q in range(ne):
                for c in range(3):
                    emb[d, q, c] = Jv[emb_idx[q], c]
        order = _stable_order(fs)
        for i in range(m):
            k = order[i]
            fs2[i] = fs[k]
            costs[it, i] = fs[k]
            for j in range(d):
                sim2[i, j] = sim[k, j]
                sims[it, i, j] = sim[k, j]
            for q in range(ne):
                for c in range(3):
                    emb2[i, q, c] = emb[k, q, c]
        sim, sim2 = sim2, sim
        fs, fs2 = fs2, fs
        emb, emb2 = emb2, emb
        kinds[it] = kind
    return sims, costs, kinds, it, n_evals, converged, True


def _i(a, shape=None) -> np.ndarray:
    return _typed(a, np.int64, shape)


def _f(a, shape=None) -> np.ndarray:
    return _typed(a, np.float64, shape)


def _typed(a, dtype, shape) -> np.ndarray:
    """``a`` as a C-contiguous, writable array of ``dtype``: numba compiles one version per
    array type, and a read-only array is another type."""
    a = np.ascontiguousarray(np.asarray(a, dtype=dtype))
    if not a.flags.writeable:
        a = a.copy()
    return a.reshape(shape) if shape is not None else a


class StageKernel:
    """One :class:`mvpose.fit.objective.StageObjective`'s evaluation, compiled.

    ``evaluate(x) -> (cost, joints (15, 3))``: the cost NaN where the numpy path must decide
    (a point behind a camera). ``joints(x)``: the stage's forward kinematics alone. Built from
    the objective's own set-up tables, so it computes the same terms with the same constants.
    """

    def __init__(self, obj):
        from ..skeleton import BONE_INDEX, BONES, JOINT_INDEX, KinematicPlan, TORSO_ROTATION, TRANSLATION

        M = obj.prepared.maps
        cfg = obj.config
        nbones = len(BONES)
        self.base = _f(obj.base)
        self.index = _i(obj.index)
        self.J0 = _f(obj.base_joints)
        F0 = np.zeros((nbones, 3, 3))
        for name, R in obj.base_frames.items():
            F0[BONE_INDEX[name]] = R
        self.F0 = F0
        self.torso = obj.stage == "torso"
        if self.torso:
            m = obj.moved_joints()
            R0 = obj.base_frames["torso"]
            pel = obj.base_joints[JOINT_INDEX["pelvis"]]
            L = (obj.base_joints[m] - pel) @ R0
            pl = obj._planted
            self.rigid = (TORSO_ROTATION.start, TRANSLATION.start, _i(m), _f(L), _f(R0), _f(pel),
                          _i([(a, mid, b) for a, mid, b, *_ in pl], (len(pl), 3)),
                          _f([e[3] for e in pl], (len(pl), 3)), _f([e[4] for e in pl], (len(pl), 3)),
                          _f([e[5] for e in pl]), _f([(e[6], e[7]) for e in pl], (len(pl), 2)))
            self.plan = _empty_plan()
        else:
            steps = KinematicPlan(obj.moving, obj.skeleton).steps
            axk = np.full((len(steps), 3), -1, np.int64)
            axi = np.zeros((len(steps), 3), np.int64)
            for s, st in enumerate(steps):
                for q, (k, i) in enumerate(st[5]):
                    axk[s, q], axi[s, q] = k, i
            self.plan = (_i([BONE_INDEX[st[0]] for st in steps]),
                         _i([BONE_INDEX[st[3]] if st[3] is not None else -1 for st in steps]),
                         _i([st[1] for st in steps]), _i([st[2] for st in steps]),
                         _f([st[4] for st in steps], (len(steps), 3)), axk, axi)
            self.rigid = _empty_rigid()
        self.n = int(obj.n)
        self.t = _f(obj.t)
        cams = [v.camera for v in obj.prepared.views]
        frame = M.__dict__.get("_kernel_tables")  # the frame's cameras and maps, once per frame
        if frame is None:
            dist = np.zeros((len(cams), 8))
            for k, c in enumerate(cams):
                d = np.asarray(c.dist, float).ravel()[:8]
                dist[k, :d.size] = d
            frame = M.__dict__["_kernel_tables"] = (
                (_f([c.R for c in cams]), _f([c.t for c in cams]),
                 _f([(c.K[0, 0], c.K[0, 1], c.K[0, 2], c.K[1, 1], c.K[1, 2]) for c in cams]), dist,
                 np.array([bool(c.has_distortion) for c in cams])),
                (np.ascontiguousarray(M.maps), float(M.scale), _f(M.origin), _f(M.size)),
                _f(M.outline), _f(M.outline_w))
        self.cams, self.maps, outline_pts, outline_w = frame
        use_sides = bool(len(obj._sv))
        self.samples = (_i(obj._fa), _i(obj._fb), float(cfg.inside), use_sides, _i(obj._sv), _i(obj._si),
                        _i(obj._c1), _i(obj._c2), bool(cfg.pointwise), float(cfg.pointwise_cap))
        from .objective import ANCHOR_CAP, OUTLINE_CAP

        if cfg.anchors > 0 and obj._an_c is not None:
            self.anchors = (_i(obj._an_idx), _f(obj._an_c), _f(obj._an_w), float(cfg.anchors), ANCHOR_CAP)
        else:
            self.anchors = (np.zeros(0, np.int64), np.zeros((len(cams), 0, 1, 2)), np.zeros(0), 0.0, ANCHOR_CAP)
        if cfg.outline > 0:
            fixed = obj._ol_fixed_v
            self.outline = (_i(obj._ol_a), _i(obj._ol_b), _f(obj._ol_fr),
                            _f(fixed) if fixed is not None else np.zeros((len(cams), 1)), fixed is not None,
                            outline_pts, outline_w, float(cfg.outline), OUTLINE_CAP, float(nbones))
        else:
            self.outline = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((len(cams), 0)),
                            np.zeros((len(cams), 1)), False, np.zeros((len(cams), 0, 2)), np.zeros((len(cams), 0)),
                            0.0, OUTLINE_CAP, float(nbones))
        has_ref = obj.reference is not None
        self.params = (_i(obj._lim_k), _f(obj._lim_lo), _f(obj._lim_hi), float(cfg.limits), float(cfg.temporal),
                       _f(obj.reference if has_ref else np.zeros(len(obj.index))), _f(obj.ref_scale), has_ref,
                       _i(obj._rest_k), _f(obj._rest_s), float(cfg.rest_weight))

    def evaluate(self, x) -> tuple[float, np.ndarray]:
        x = _f(x)
        J = _joints(x, self.base, self.index, self.J0, self.F0, self.torso, self.plan, self.rigid)
        return _cost(x, J, self.n, self.t, self.cams, self.maps, self.samples, self.anchors, self.outline,
                     self.params), J

    def joints(self, x) -> np.ndarray:
        return _joints(_f(x), self.base, self.index, self.J0, self.F0, self.torso, self.plan, self.rigid)

    def minimize(self, x0, step, xtol: float, max_iter: int, max_evals, embed_joints=(), etol: float = 0.0):
        """:func:`mvpose.fit.neldermead.minimize` of this stage's cost, compiled, with the joints
        ``embed_joints`` as the embedding; None where the search must run in numpy (a point
        behind a camera)."""
        from .types import NelderMeadResult

        x0 = _f(x0)
        steps = _f(np.broadcast_to(np.asarray(step, float), x0.shape))
        cap = np.iinfo(np.int64).max if max_evals is None else int(max_evals)
        sims, costs, kinds, it, n_evals, converged, ok = _nelder_mead(
            x0, steps, float(xtol), int(max_iter), cap, _i(embed_joints), float(etol), self.base, self.index,
            self.J0, self.F0, self.torso, self.plan, self.rigid, self.n, self.t, self.cams, self.maps, self.samples,
            self.anchors, self.outline, self.params)
        if not ok:
            return None
        return NelderMeadResult(x=sims[it, 0].copy(), cost=float(costs[it, 0]), simplices=sims[:it + 1].copy(),
                                costs=costs[:it + 1].copy(), steps=tuple(STEP_KINDS[k] for k in kinds[:it + 1]),
                                n_evals=int(n_evals), converged=bool(converged))


def _empty_plan():
    return (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64),
            np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros((0, 3), np.int64))


def _empty_rigid():
    return (0, 0, np.zeros(0, np.int64), np.zeros((0, 3)), np.eye(3), np.zeros(3), np.zeros((0, 3), np.int64),
            np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros((0, 2)))


def warm_up() -> None:
    """Compile the kernels (or load them from numba's on-disk cache) on a tiny problem of the
    types a real stage passes, so that the first frame's fit does not wait for it; the pipeline
    calls this while the first frame's features are being extracted."""
    if not AVAILABLE:
        return
    V, nb = 1, 1
    i0 = np.zeros(0, np.int64)
    plan = (np.zeros(1, np.int64), np.full(1, -1, np.int64), np.zeros(1, np.int64), np.ones(1, np.int64),
            np.zeros((1, 3)), np.zeros((1, 3), np.int64), np.zeros((1, 3), np.int64))
    args = (np.zeros(29), np.zeros(1, np.int64), np.zeros((15, 3)), np.zeros((14, 3, 3)), False, plan, _empty_rigid(),
            2, np.linspace(0.0, 1.0, 2),
            (np.eye(3)[None].copy(), np.array([[0.0, 0.0, 5.0]]), np.array([[500.0, 0.0, 32.0, 500.0, 32.0]]),
             np.zeros((V, 8)), np.zeros(V, bool)),
            (np.zeros((V, 3, 8, 8), np.float32), 0.5, np.zeros((V, 2)), np.full((V, 2), 8.0)),
            (np.zeros(nb, np.int64), np.ones(nb, np.int64), 1.0, True, np.zeros(2, np.int64), np.arange(2),
             np.ones(2, np.int64), np.full(2, 2, np.int64), True, 50.0),
            (i0, np.zeros((V, 0, 1, 2)), np.zeros(0), 0.0, 60.0),
            (i0, i0, np.zeros((V, 0)), np.zeros((V, 1)), False, np.zeros((V, 0, 2)), np.zeros((V, 0)), 0.0, 30.0, 14.0),
            (i0, np.zeros(0), np.zeros(0), 0.0, 0.0, np.zeros(1), np.ones(1), False, i0, np.zeros(0), 0.0))
    x = np.zeros(1)
    J = _joints(x, *args[:7])
    _cost(x, J, *args[7:])
    _nelder_mead(x, np.full(1, 0.1), 1e-3, 2, 10, i0, 0.0, *args)
