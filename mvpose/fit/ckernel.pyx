# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""The compiled half of :mod:`mvpose.fit.kernel` (built when the package is installed).

One stage's forward kinematics, cost and Nelder-Mead search in C, line for line the arithmetic
of the numpy objective (:class:`mvpose.fit.objective.StageObjective`) and of
:func:`mvpose.fit.neldermead.minimize`; ``tests/test_kernel.py`` checks both equal. Every table
is handed over once per stage (:class:`Problem`); an evaluation then allocates nothing.
"""
from libc.math cimport sqrt, cos, sin, atan2, fabs, isnan, isfinite, INFINITY, NAN, M_PI

import numpy as np

ctypedef long i64  # numpy's int64 on the platforms this is built for (checked in kernel.py)


cdef inline void _rotation(double rx, double ry, double rz, double[:, ::1] R) noexcept nogil:
    # Rz @ Ry @ Rx (mvpose.skeleton.rotation_xyz)
    cdef double cx = cos(rx), sx = sin(rx), cy = cos(ry), sy = sin(ry), cz = cos(rz), sz = sin(rz)
    R[0, 0] = cz * cy
    R[0, 1] = cz * sy * sx - sz * cx
    R[0, 2] = cz * sy * cx + sz * sx
    R[1, 0] = sz * cy
    R[1, 1] = sz * sy * sx + cz * cx
    R[1, 2] = sz * sy * cx - cz * sx
    R[2, 0] = -sy
    R[2, 1] = cy * sx
    R[2, 2] = cy * cx


cdef class Problem:
    """One stage's tables (see :class:`mvpose.fit.kernel.StageKernel`, which builds them) and
    the work arrays its evaluations reuse."""
    # the stage's parameters and joints
    cdef double[::1] base
    cdef i64[::1] index
    cdef double[:, ::1] J0
    cdef double[:, :, ::1] F0
    cdef bint torso
    # the kinematic plan
    cdef i64[::1] st_bone, st_parent, st_ja, st_jb
    cdef double[:, ::1] st_off
    cdef i64[:, ::1] st_axk, st_axi
    # the torso's rigid turn and planted arms
    cdef i64 rot0, tr0
    cdef i64[::1] rigid_m
    cdef double[:, ::1] rigid_L, R0
    cdef double[::1] pelvis0
    cdef i64[:, ::1] pl_j
    cdef double[:, ::1] pl_end, pl_axis, pl_len
    cdef double[::1] pl_side
    # sample points along the bones
    cdef i64 n
    cdef double[::1] t
    # cameras
    cdef double[:, :, ::1] Rc
    cdef double[:, ::1] tc, Kc, dist
    cdef unsigned char[::1] has_dist
    # distance maps
    cdef float[:, :, :, ::1] maps
    cdef double scale
    cdef double[:, ::1] origin, size
    # eq. 4's sides and the inside term
    cdef i64[::1] fa, fb
    cdef double inside
    cdef bint use_sides, pointwise
    cdef i64[::1] side_v, side_i, side_c1, side_c2
    cdef double cap
    # anchors
    cdef i64[::1] an_idx
    cdef double[:, :, :, ::1] an_c
    cdef double[::1] an_w
    cdef double an_weight, an_cap
    # the outline
    cdef i64[::1] ol_a, ol_b
    cdef double[:, ::1] ol_fr, ol_fixed, ol_w
    cdef bint has_fixed
    cdef double[:, :, ::1] ol_pts
    cdef double ol_weight, ol_cap, n_bones
    # the parameters' terms
    cdef i64[::1] lim_k, rest_k
    cdef double[::1] lim_lo, lim_hi, ref, ref_scale, rest_s
    cdef double lim_w, tmp_w, rest_w
    cdef bint has_ref
    # work arrays
    cdef double[::1] p
    cdef double[:, ::1] J, R, D, T, X, z, seg
    cdef double[:, :, ::1] F, uv

    def __init__(self, base, index, J0, F0, torso, plan, rigid, n, t, cams, maps, samples, anchors, outline,
                 params):
        self.base, self.index, self.J0, self.F0, self.torso = base, index, J0, F0, bool(torso)
        self.st_bone, self.st_parent, self.st_ja, self.st_jb, self.st_off, self.st_axk, self.st_axi = plan
        (self.rot0, self.tr0, self.rigid_m, self.rigid_L, self.R0, self.pelvis0, self.pl_j, self.pl_end,
         self.pl_axis, self.pl_side, self.pl_len) = rigid
        self.n, self.t = n, t
        Rc, tc, Kc, dist, has_dist = cams
        self.Rc, self.tc, self.Kc, self.dist = Rc, tc, Kc, dist
        self.has_dist = np.ascontiguousarray(has_dist, dtype=np.uint8)
        self.maps, self.scale, self.origin, self.size = maps
        (self.fa, self.fb, self.inside, self.use_sides, self.side_v, self.side_i, self.side_c1, self.side_c2,
         self.pointwise, self.cap) = samples
        self.an_idx, self.an_c, self.an_w, self.an_weight, self.an_cap = anchors
        (self.ol_a, self.ol_b, self.ol_fr, self.ol_fixed, self.has_fixed, self.ol_pts, self.ol_w, self.ol_weight,
         self.ol_cap, self.n_bones) = outline
        (self.lim_k, self.lim_lo, self.lim_hi, self.lim_w, self.tmp_w, self.ref, self.ref_scale, self.has_ref,
         self.rest_k, self.rest_s, self.rest_w) = params
        cdef Py_ssize_t V = self.Rc.shape[0], no = self.ol_a.shape[0]
        cdef Py_ssize_t M = self.fa.shape[0] * self.n + self.an_idx.shape[0] + 3 * no
        self.p = np.empty(self.base.shape[0])
        self.J = np.empty((self.J0.shape[0], 3))
        self.F = np.empty((self.F0.shape[0], 3, 3))
        self.R = np.empty((3, 3))
        self.D = np.empty((3, 3))
        self.T = np.empty((3, 3))
        self.X = np.empty((M, 3))
        self.uv = np.empty((V, M, 2))
        self.z = np.empty((V, M))
        self.seg = np.empty((max(no, 1), 6))

    # -- forward kinematics -------------------------------------------------------------------
    cdef void _joints(self, const double[::1] x) noexcept nogil:
        """The stage's joints for x into self.J."""
        cdef Py_ssize_t i, c
        for i in range(self.base.shape[0]):
            self.p[i] = self.base[i]
        for i in range(self.index.shape[0]):
            self.p[self.index[i]] = x[i]
        for i in range(self.J0.shape[0]):
            for c in range(3):
                self.J[i, c] = self.J0[i, c]
        if self.torso:
            self._fk_torso()
        else:
            self._fk_plan()

    cdef void _fk_plan(self) noexcept nogil:
        # mvpose.skeleton.KinematicPlan.apply: the plan's bones placed in J, their frames in F
        cdef Py_ssize_t s, q, i, j, c, b, par, ja, jb
        cdef i64 k
        cdef double a[3]
        cdef bint have
        cdef double[:, ::1] R = self.R
        for b in range(self.F0.shape[0]):
            for i in range(3):
                for j in range(3):
                    self.F[b, i, j] = self.F0[b, i, j]
        for s in range(self.st_bone.shape[0]):
            a[0] = 0.0
            a[1] = 0.0
            a[2] = 0.0
            have = False
            for q in range(3):
                k = self.st_axk[s, q]
                if k >= 0:
                    have = True
                    a[k] = self.p[self.st_axi[s, q]]
            par = self.st_parent[s]
            b = self.st_bone[s]
            if have:
                _rotation(a[0], a[1], a[2], R)
            else:
                for i in range(3):
                    for j in range(3):
                        R[i, j] = 1.0 if i == j else 0.0
            for i in range(3):
                for j in range(3):
                    if par >= 0:
                        self.F[b, i, j] = self.F[par, i, 0] * R[0, j] + self.F[par, i, 1] * R[1, j] \
                            + self.F[par, i, 2] * R[2, j]
                    else:
                        self.F[b, i, j] = R[i, j]
            ja = self.st_ja[s]
            jb = self.st_jb[s]
            for c in range(3):
                self.J[jb, c] = self.J[ja, c] + self.F[b, c, 0] * self.st_off[s, 0] \
                    + self.F[b, c, 1] * self.st_off[s, 1] + self.F[b, c, 2] * self.st_off[s, 2]

    cdef void _two_bone_ik(self, Py_ssize_t ja, Py_ssize_t jmid, Py_ssize_t jend, double ex, double ey, double ez,
                           double ax, double ay, double az, double side, double l1, double l2) noexcept nogil:
        # mvpose.skeleton.two_bone_ik, the same scalar arithmetic
        cdef double rx = self.J[ja, 0], ry = self.J[ja, 1], rz = self.J[ja, 2]
        cdef double dx = ex - rx, dy = ey - ry, dz = ez - rz
        cdef double d = sqrt(dx * dx + dy * dy + dz * dz)
        cdef double k, nx, ny, nz, nn, fx, fy, fz, d_c, ca, sa
        if d < 1e-9:
            dx, dy, dz, d = 0.0, 0.0, -1.0, 1.0
        dx, dy, dz = dx / d, dy / d, dz / d
        k = ax * dx + ay * dy + az * dz
        nx, ny, nz = ax - k * dx, ay - k * dy, az - k * dz
        nn = sqrt(nx * nx + ny * ny + nz * nz)
        if nn < 1e-9:
            nx, ny, nz = dy, -dx, 0.0
            nn = max(sqrt(nx * nx + ny * ny), 1e-12)
        nx, ny, nz = nx / nn, ny / nn, nz / nn
        fx, fy, fz = side * (ny * dz - nz * dy), side * (nz * dx - nx * dz), side * (nx * dy - ny * dx)
        d_c = min(max(d, fabs(l1 - l2) + 1e-9), l1 + l2)
        ca = min(1.0, max(-1.0, (l1 * l1 + d_c * d_c - l2 * l2) / (2.0 * l1 * d_c)))
        sa = sqrt(1.0 - ca * ca)
        self.J[jmid, 0] = rx + l1 * (ca * dx + sa * fx)
        self.J[jmid, 1] = ry + l1 * (ca * dy + sa * fy)
        self.J[jmid, 2] = rz + l1 * (ca * dz + sa * fz)
        self.J[jend, 0] = rx + d_c * dx
        self.J[jend, 1] = ry + d_c * dy
        self.J[jend, 2] = rz + d_c * dz

    cdef void _fk_torso(self) noexcept nogil:
        # every moved joint turned rigidly about the pelvis; the planted arms' ends turned with
        # the torso's tilt and reached by two-bone IK (StageObjective._joints)
        cdef Py_ssize_t i, j, c, k, jj
        cdef double w, vz, yaw, co, si
        cdef double target[3]
        cdef double[:, ::1] R = self.R, D = self.D, T = self.T
        _rotation(self.p[self.rot0], self.p[self.rot0 + 1], self.p[self.rot0 + 2], R)
        for i in range(self.rigid_m.shape[0]):
            jj = self.rigid_m[i]
            for c in range(3):
                self.J[jj, c] = self.p[self.tr0 + c] + self.rigid_L[i, 0] * R[c, 0] + self.rigid_L[i, 1] * R[c, 1] \
                    + self.rigid_L[i, 2] * R[c, 2]
        if self.pl_j.shape[0] == 0:
            return
        for i in range(3):  # _tilt(R @ R0.T): R's turn less its twist about the vertical
            for j in range(3):
                D[i, j] = R[i, 0] * self.R0[j, 0] + R[i, 1] * self.R0[j, 1] + R[i, 2] * self.R0[j, 2]
        w = 0.5 * sqrt(max(0.0, 1.0 + D[0, 0] + D[1, 1] + D[2, 2]))
        vz = (D[1, 0] - D[0, 1]) / max(4.0 * w, 1e-12)
        yaw = 2.0 * atan2(vz, w)
        co, si = cos(yaw), sin(yaw)
        for i in range(3):  # D @ [[c, s, 0], [-s, c, 0], [0, 0, 1]]
            T[i, 0] = D[i, 0] * co - D[i, 1] * si
            T[i, 1] = D[i, 0] * si + D[i, 1] * co
            T[i, 2] = D[i, 2]
        for k in range(self.pl_j.shape[0]):
            for i in range(3):
                target[i] = self.pelvis0[i] + T[i, 0] * (self.pl_end[k, 0] - self.pelvis0[0]) \
                    + T[i, 1] * (self.pl_end[k, 1] - self.pelvis0[1]) + T[i, 2] * (self.pl_end[k, 2] - self.pelvis0[2])
            self._two_bone_ik(self.pl_j[k, 0], self.pl_j[k, 1], self.pl_j[k, 2], target[0], target[1], target[2],
                              self.pl_axis[k, 0], self.pl_axis[k, 1], self.pl_axis[k, 2], self.pl_side[k],
                              self.pl_len[k, 0], self.pl_len[k, 1])

    # -- the cost -----------------------------------------------------------------------------
    cdef inline double _bilinear(self, Py_ssize_t v, Py_ssize_t c, double u, double w, double ox, double oy,
                                 double wl, double hl) noexcept nogil:
        cdef double s = self.scale
        cdef double gx = (u - ox) * s, gy = (w - oy) * s
        cdef double cx = min(max(gx, 0.0), wl), cy = min(max(gy, 0.0), hl)
        cdef double extra = (fabs(gx - cx) + fabs(gy - cy)) * (1.0 / s)
        cdef Py_ssize_t ix = <Py_ssize_t>cx, iy = <Py_ssize_t>cy
        cdef double fx = cx - ix, fy = cy - iy, gx1 = 1 - fx
        cdef double a = self.maps[v, c, iy, ix] * gx1 + self.maps[v, c, iy, ix + 1] * fx
        cdef double b = self.maps[v, c, iy + 1, ix] * gx1 + self.maps[v, c, iy + 1, ix + 1] * fx
        return a + (b - a) * fy + extra

    cdef double _cost(self, const double[::1] x) noexcept nogil:
        """The cost of the joints in self.J (NaN where a point is behind a camera: the caller's
        numpy path handles that case)."""
        cdef Py_ssize_t V = self.Rc.shape[0], nb = self.fa.shape[0], na = self.an_idx.shape[0]
        cdef Py_ssize_t no = self.ol_a.shape[0], n = self.n
        cdef Py_ssize_t ns = nb * n, M = ns + na + 3 * no, o = ns + na
        cdef Py_ssize_t r, i, c, k, v, m, a, q, Q
        cdef double A, B, xc, yc, zc, xn, yn, xd, yd, r2, radial, k1, k2, p1, p2, k3, k4, k5, k6
        cdef double total = 0.0, acc, g, u, w, ox, oy, wl, hl, d1, d2, dd, e, cx, cy, d
        cdef double ax, ay, abx, aby, qx, qy, dmin, aqx, aqy, tt, dx, dy, f, xv, viol_lo, viol_hi
        cdef double[:, ::1] X = self.X, seg = self.seg
        cdef double[:, :, ::1] uv = self.uv
        cdef double[:, ::1] J = self.J
        for r in range(nb):
            for i in range(n):
                for c in range(3):
                    A = J[self.fa[r], c]
                    X[r * n + i, c] = A + self.t[i] * (J[self.fb[r], c] - A)
        for k in range(na):
            for c in range(3):
                X[ns + k, c] = J[self.an_idx[k], c]
        for k in range(no):
            for c in range(3):
                A = J[self.ol_a[k], c]
                B = J[self.ol_b[k], c]
                X[o + k, c] = A
                X[o + no + k, c] = B
                X[o + 2 * no + k, c] = 0.5 * (A + B)
        for v in range(V):
            for m in range(M):
                xc = self.Rc[v, 0, 0] * X[m, 0] + self.Rc[v, 0, 1] * X[m, 1] + self.Rc[v, 0, 2] * X[m, 2] + self.tc[v, 0]
                yc = self.Rc[v, 1, 0] * X[m, 0] + self.Rc[v, 1, 1] * X[m, 1] + self.Rc[v, 1, 2] * X[m, 2] + self.tc[v, 1]
                zc = self.Rc[v, 2, 0] * X[m, 0] + self.Rc[v, 2, 1] * X[m, 1] + self.Rc[v, 2, 2] * X[m, 2] + self.tc[v, 2]
                if not zc > 1e-9:
                    return NAN
                xn = xc / zc
                yn = yc / zc
                if self.has_dist[v]:
                    k1, k2, p1, p2 = self.dist[v, 0], self.dist[v, 1], self.dist[v, 2], self.dist[v, 3]
                    k3, k4, k5, k6 = self.dist[v, 4], self.dist[v, 5], self.dist[v, 6], self.dist[v, 7]
                    r2 = xn * xn + yn * yn
                    radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
                    xd = xn * radial + 2 * p1 * xn * yn + p2 * (r2 + 2 * xn * xn)
                    yd = yn * radial + p1 * (r2 + 2 * yn * yn) + 2 * p2 * xn * yn
                else:
                    xd, yd = xn, yn
                uv[v, m, 0] = self.Kc[v, 0] * xd + self.Kc[v, 1] * yd + self.Kc[v, 2]
                uv[v, m, 1] = self.Kc[v, 3] * yd + self.Kc[v, 4]
                self.z[v, m] = zc
        # eq. 4's sides (pointwise and capped, or per bone and view), then inside
        if self.use_sides:
            acc = 0.0
            g = 0.0
            for k in range(self.side_v.shape[0]):
                v = self.side_v[k]
                u, w = uv[v, self.side_i[k], 0], uv[v, self.side_i[k], 1]
                ox, oy = self.origin[v, 0], self.origin[v, 1]
                wl, hl = self.size[v, 0] - 1.001, self.size[v, 1] - 1.001
                d1 = self._bilinear(v, self.side_c1[k], u, w, ox, oy, wl, hl)
                d2 = self._bilinear(v, self.side_c2[k], u, w, ox, oy, wl, hl)
                if self.pointwise:
                    dd = fabs(d1 - d2)
                    if self.cap > 0:
                        dd = min(dd, self.cap)
                    acc += dd
                else:
                    g += d1 - d2
                    if (k + 1) % n == 0:
                        acc += fabs(g)
                        g = 0.0
            total += acc
        if self.inside > 0:
            acc = 0.0
            for v in range(V):
                ox, oy = self.origin[v, 0], self.origin[v, 1]
                wl, hl = self.size[v, 0] - 1.001, self.size[v, 1] - 1.001
                for i in range(ns):
                    acc += self._bilinear(v, 0, uv[v, i, 0], uv[v, i, 1], ox, oy, wl, hl)
            total += self.inside * acc
        if na:
            acc = 0.0
            for v in range(V):
                for a in range(na):
                    e = NAN
                    u, w = uv[v, ns + a, 0], uv[v, ns + a, 1]
                    for q in range(self.an_c.shape[2]):
                        cx, cy = self.an_c[v, a, q, 0], self.an_c[v, a, q, 1]
                        if isnan(cx) or isnan(cy):
                            continue
                        d = sqrt((cx - u) * (cx - u) + (cy - w) * (cy - w))
                        if isnan(e) or d < e:
                            e = d
                    if not isnan(e):
                        acc += min(e, self.an_cap) * self.an_w[a]
            total += self.an_weight * n * acc
        if no:
            acc = 0.0
            Q = self.ol_pts.shape[1]
            for v in range(V):  # per moving capsule of a view: a, b - a, 1 / |b - a|^2, radius
                for k in range(no):
                    ax, ay = uv[v, o + k, 0], uv[v, o + k, 1]
                    abx, aby = uv[v, o + no + k, 0] - ax, uv[v, o + no + k, 1] - ay
                    seg[k, 0], seg[k, 1], seg[k, 2], seg[k, 3] = ax, ay, abx, aby
                    seg[k, 4] = 1.0 / max(abx * abx + aby * aby, 1e-9)
                    seg[k, 5] = self.ol_fr[v, k] / max(self.z[v, o + 2 * no + k], 0.1)
                for q in range(Q):
                    qx, qy = self.ol_pts[v, q, 0], self.ol_pts[v, q, 1]
                    dmin = INFINITY
                    for k in range(no):
                        abx, aby = seg[k, 2], seg[k, 3]
                        aqx, aqy = qx - seg[k, 0], qy - seg[k, 1]
                        tt = (aqx * abx + aqy * aby) * seg[k, 4]
                        tt = min(max(tt, 0.0), 1.0)
                        dx, dy = aqx - tt * abx, aqy - tt * aby
                        d = sqrt(dx * dx + dy * dy) - seg[k, 5]
                        if d < dmin:
                            dmin = d
                    if self.has_fixed:
                        f = self.ol_fixed[v, q]
                        if isnan(f):
                            dmin = NAN
                        elif f < dmin:
                            dmin = f
                    if isnan(dmin):
                        dmin = self.ol_cap
                    acc += min(fabs(dmin), self.ol_cap) * self.ol_w[v, q]
            total += self.ol_weight * n * self.n_bones * acc
        # the parameters' terms: limits, temporal prior, rest prior
        if self.lim_w > 0 and self.lim_k.shape[0]:
            viol_lo = 0.0
            viol_hi = 0.0
            for k in range(self.lim_k.shape[0]):
                xv = x[self.lim_k[k]]
                viol_lo += max(self.lim_lo[k] - xv, 0.0)
                viol_hi += max(xv - self.lim_hi[k], 0.0)
            total += self.lim_w * n * ((viol_lo + viol_hi) * (180.0 / M_PI))
        if self.tmp_w > 0 and self.has_ref:
            acc = 0.0
            for k in range(x.shape[0]):
                e = (x[k] - self.ref[k]) / self.ref_scale[k]
                acc += e * e
            total += self.tmp_w * n * acc
        if self.rest_w > 0 and self.rest_k.shape[0]:
            acc = 0.0
            for k in range(self.rest_k.shape[0]):
                e = x[self.rest_k[k]] / self.rest_s[k]
                acc += e * e
            total += self.rest_w * n * acc
        return total

    cdef double _f(self, const double[::1] x) noexcept nogil:
        self._joints(x)
        return self._cost(x)

    cdef bint _vertex(self, double[:, ::1] sim, Py_ssize_t i, double[::1] fs, double[:, :, ::1] emb,
                      const i64[::1] emb_idx) noexcept nogil:
        """Evaluate the simplex's vertex i into fs[i] and its embedded joints into emb[i];
        False when the numpy path must decide (NaN)."""
        cdef Py_ssize_t q, c
        cdef double v = self._f(sim[i])
        if isnan(v):
            return False
        fs[i] = v if isfinite(v) else INFINITY
        for q in range(emb_idx.shape[0]):
            for c in range(3):
                emb[i, q, c] = self.J[emb_idx[q], c]
        return True

    # -- the Python side ----------------------------------------------------------------------
    def joints(self, const double[::1] x):
        """The stage's joints (15, 3) for parameters x."""
        self._joints(x)
        return np.asarray(self.J).copy()

    def evaluate(self, const double[::1] x):
        """(cost, joints (15, 3)); the cost NaN where the numpy path must decide."""
        cdef double f
        with nogil:
            f = self._f(x)
        return f, np.asarray(self.J).copy()

    def minimize(self, const double[::1] x0, const double[::1] steps, double xtol, Py_ssize_t max_iter,
                 i64 max_evals, const i64[::1] emb_idx, double etol):
        """mvpose.fit.neldermead.minimize over this objective, step for step (the same
        coefficients, order of operations, ties and stopping rules; ``emb_idx`` the joints of
        the embedding, none for no embedding). Returns (simplices, costs, kinds, iterations,
        n_evals, converged, ok); ``ok`` False when an evaluation needed the numpy path (a point
        behind a camera), and the search must be run there."""
        cdef Py_ssize_t d = x0.shape[0], m = d + 1, ne = emb_idx.shape[0], nj = self.J.shape[0]
        sims_a = np.empty((max_iter + 1, m, d))
        costs_a = np.empty((max_iter + 1, m))
        kinds_a = np.zeros(max_iter + 1, np.int64)
        cdef double[:, :, ::1] sims = sims_a
        cdef double[:, ::1] costs = costs_a
        cdef i64[::1] kinds = kinds_a
        cdef double[:, ::1] sim = np.empty((m, d)), sim2 = np.empty((m, d)), swap2
        cdef double[::1] fs = np.empty(m), fs2 = np.empty(m), swap1
        cdef double[:, :, ::1] emb = np.empty((m, ne, 3)), emb2 = np.empty((m, ne, 3)), swap3
        cdef double[:, ::1] Je = np.empty((nj, 3))
        cdef double[::1] xbar = np.empty(d), xr = np.empty(d), xe = np.empty(d), xc = np.empty(d), new
        cdef i64[::1] order = np.empty(m, np.int64)
        cdef i64 n_evals = 0, kind
        cdef Py_ssize_t it = 0, i, j, q, c, jj
        cdef double diam, acc, e, worst_e, fr, fe, fc, fcc, fnew
        cdef bint converged = False, ok = True
        with nogil:
            for i in range(m):
                for j in range(d):
                    sim[i, j] = x0[j]
                if i > 0:
                    sim[i, i - 1] += steps[i - 1]
            for i in range(m):
                n_evals += 1
                if not self._vertex(sim, i, fs, emb, emb_idx):
                    ok = False
                    break
            if ok:
                _reorder(fs, sim, emb, order, fs2, sim2, emb2, costs[0], sims[0])
                sim, sim2 = sim2, sim
                fs, fs2 = fs2, fs
                emb, emb2 = emb2, emb
            while ok:
                # done(): the diameter, or the embedded points, within tolerance
                diam = 0.0
                for i in range(1, m):
                    acc = 0.0
                    for j in range(d):
                        e = sim[i, j] - sim[0, j]
                        acc += e * e
                    diam = max(diam, sqrt(acc))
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
                    converged = sqrt(worst_e) <= etol
                if converged or it >= max_iter or n_evals >= max_evals:
                    break
                it += 1
                for j in range(d):
                    acc = 0.0
                    for i in range(d):
                        acc += sim[i, j]
                    xbar[j] = acc / d
                for j in range(d):
                    xr[j] = (1 + 1.0) * xbar[j] - 1.0 * sim[d, j]
                fr = self._f(xr)
                n_evals += 1
                if isnan(fr):
                    ok = False
                    break
                if not isfinite(fr):
                    fr = INFINITY
                kind = 0
                new = xr
                fnew = fr
                if fr < fs[0]:
                    for j in range(d):
                        xe[j] = xbar[j] + 2.0 * (xr[j] - xbar[j])
                    for jj in range(nj):
                        for c in range(3):
                            Je[jj, c] = self.J[jj, c]
                    fe = self._f(xe)
                    n_evals += 1
                    if isnan(fe):
                        ok = False
                        break
                    if not isfinite(fe):
                        fe = INFINITY
                    if fe < fr:
                        kind, new, fnew = 2, xe, fe
                    else:
                        kind, new, fnew = 1, xr, fr
                        for jj in range(nj):
                            for c in range(3):
                                self.J[jj, c] = Je[jj, c]
                elif fr < fs[d - 1]:
                    kind = 1
                elif fr < fs[d]:
                    for j in range(d):
                        xc[j] = xbar[j] + 0.5 * (xr[j] - xbar[j])
                    fc = self._f(xc)
                    n_evals += 1
                    if isnan(fc):
                        ok = False
                        break
                    if not isfinite(fc):
                        fc = INFINITY
                    if fc <= fr:
                        kind, new, fnew = 3, xc, fc
                else:
                    for j in range(d):
                        xc[j] = sim[d, j] + 0.5 * (xbar[j] - sim[d, j])
                    fcc = self._f(xc)
                    n_evals += 1
                    if isnan(fcc):
                        ok = False
                        break
                    if not isfinite(fcc):
                        fcc = INFINITY
                    if fcc < fs[d]:
                        kind, new, fnew = 4, xc, fcc
                if kind == 0:
                    kind = 5
                    for i in range(1, m):
                        for j in range(d):
                            sim[i, j] = sim[0, j] + 0.5 * (sim[i, j] - sim[0, j])
                        n_evals += 1
                        if not self._vertex(sim, i, fs, emb, emb_idx):
                            ok = False
                            break
                    if not ok:
                        break
                else:
                    for j in range(d):
                        sim[d, j] = new[j]
                    fs[d] = fnew
                    for q in range(ne):
                        for c in range(3):
                            emb[d, q, c] = self.J[emb_idx[q], c]
                _reorder(fs, sim, emb, order, fs2, sim2, emb2, costs[it], sims[it])
                sim, sim2 = sim2, sim
                fs, fs2 = fs2, fs
                emb, emb2 = emb2, emb
                kinds[it] = kind
        return sims_a, costs_a, kinds_a, it, n_evals, bool(converged), bool(ok)


cdef void _stable_order(const double[::1] fs, i64[::1] order) noexcept nogil:
    # np.argsort(fs, kind="stable") (insertion sort: a handful of vertices)
    cdef Py_ssize_t m = fs.shape[0], i, j
    cdef i64 k
    for i in range(m):
        order[i] = i
    for i in range(1, m):
        k = order[i]
        j = i - 1
        while j >= 0 and fs[order[j]] > fs[k]:
            order[j + 1] = order[j]
            j -= 1
        order[j + 1] = k


cdef void _reorder(const double[::1] fs, const double[:, ::1] sim, const double[:, :, ::1] emb, i64[::1] order,
                   double[::1] fs_out, double[:, ::1] sim_out, double[:, :, ::1] emb_out, double[::1] costs_row,
                   double[:, ::1] sims_row) noexcept nogil:
    # the simplex sorted by cost (stable) into the *_out buffers and the trace's row
    cdef Py_ssize_t m = fs.shape[0], d = sim.shape[1], ne = emb.shape[1], i, j, q, c
    cdef i64 k
    _stable_order(fs, order)
    for i in range(m):
        k = order[i]
        fs_out[i] = fs[k]
        costs_row[i] = fs[k]
        for j in range(d):
            sim_out[i, j] = sim[k, j]
            sims_row[i, j] = sim[k, j]
        for q in range(ne):
            for c in range(3):
                emb_out[i, q, c] = emb[k, q, c]
