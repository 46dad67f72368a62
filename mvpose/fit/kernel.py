"""The objective's inner loop compiled: one stage's forward kinematics and cost over the
distance maps, and the Nelder-Mead search over them, in one call each (a Cython extension,
:mod:`mvpose.fit.ckernel`, built when the package is installed), beside the plain-numpy path of
:class:`mvpose.fit.objective.StageObjective` that defines it.

A search evaluates the objective about 1,500 times a frame, each over a few hundred sample
points. In numpy every evaluation is some sixty small array operations, and their Python
overhead, not the arithmetic, is what costs (about 0.4 ms an evaluation). Here the same
arithmetic -- the stage's joints (:class:`mvpose.skeleton.KinematicPlan`, or the torso's rigid
turn and planted arms), the sample points, anchors and outline capsules projected through each
camera's pinhole and lens model, the bilinear lookups in the distance maps and every term in
the same order -- runs as one compiled loop (tens of microseconds), and so does the whole
Nelder-Mead search of a stage (:func:`mvpose.fit.neldermead.minimize`, step for step).

The numpy path stays the reference: :class:`StageKernel` is used only where it computes the
same thing (``lookup="dt"``, every point in front of every camera; otherwise it returns NaN and
the caller takes the numpy path), and ``tests/test_kernel.py`` checks the two equal to 1e-9
relative on real stages. Without the extension (a machine with no C compiler at install time),
or with ``MVPOSE_KERNEL=numpy`` in the environment, the numpy path runs everywhere (slower, the
same results up to the order of floating-point sums).

Why compiled ahead of time, not with numba: numba compiles on first use, so every fresh install
(every CI run, every new Dask worker image) would pay the compilation in its first run; the
extension is compiled once, by ``pip install``.
"""
from __future__ import annotations

import os

import numpy as np

try:  # built by setup.py at install time; the numpy path is the fallback and the reference
    from . import ckernel
except ImportError:  # pragma: no cover - an install without a C compiler
    ckernel = None

#: Whether the compiled kernel is used (the extension built and not switched off).
AVAILABLE = (ckernel is not None and np.dtype(np.int64).itemsize == np.dtype("l").itemsize
             and os.environ.get("MVPOSE_KERNEL", "compiled").lower() != "numpy")

#: the kinds of step of a compiled search's trace, by code (those of mvpose.fit.neldermead)
STEP_KINDS = ("init", "reflect", "expand", "contract_outside", "contract_inside", "shrink")


def _i(a, shape=None) -> np.ndarray:
    return _typed(a, np.int64, shape)


def _f(a, shape=None) -> np.ndarray:
    return _typed(a, np.float64, shape)


def _typed(a, dtype, shape) -> np.ndarray:
    """``a`` as a C-contiguous, writable array of ``dtype`` (what the extension's typed
    memoryviews take)."""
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
                (_typed(M.maps, np.float32, None), float(M.scale), _f(M.origin), _f(M.size)),
                _f(M.outline), _f(M.outline_w))
        self.cams, self.maps, outline_pts, outline_w = frame
        use_sides = bool(len(obj._sv))
        self.samples = (_i(obj._fa), _i(obj._fb), float(cfg.inside), use_sides, _i(obj._sv), _i(obj._si),
                        _i(obj._c1), _i(obj._c2), bool(cfg.pointwise), float(obj.side_cap))
        if cfg.anchors > 0 and obj._an_c is not None:
            self.anchors = (_i(obj._an_idx), _f(obj._an_c), _f(obj._an_w), float(cfg.anchors), float(obj.anchor_cap))
        else:
            self.anchors = (np.zeros(0, np.int64), np.zeros((len(cams), 0, 1, 2)), np.zeros(0), 0.0, float(obj.anchor_cap))
        if cfg.outline > 0:
            fixed = obj._ol_fixed_v
            self.outline = (_i(obj._ol_a), _i(obj._ol_b), _f(obj._ol_fr),
                            _f(fixed) if fixed is not None else np.zeros((len(cams), 1)), fixed is not None,
                            outline_pts, outline_w, float(cfg.outline), float(obj.outline_cap), float(nbones))
        else:
            self.outline = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((len(cams), 0)),
                            np.zeros((len(cams), 1)), False, np.zeros((len(cams), 0, 2)), np.zeros((len(cams), 0)),
                            0.0, float(obj.outline_cap), float(nbones))
        has_ref = obj.reference is not None
        self.params = (_i(obj._lim_k), _f(obj._lim_lo), _f(obj._lim_hi), float(cfg.limits), float(cfg.temporal),
                       _f(obj.reference if has_ref else np.zeros(len(obj.index))), _f(obj.ref_scale), has_ref,
                       _i(obj._rest_k), _f(obj._rest_s), float(cfg.rest_weight))
        self._problem = ckernel.Problem(self.base, self.index, self.J0, self.F0, self.torso, self.plan, self.rigid,
                                        self.n, self.t, self.cams, self.maps, self.samples, self.anchors,
                                        self.outline, self.params)

    def evaluate(self, x) -> tuple[float, np.ndarray]:
        return self._problem.evaluate(_f(x))

    def joints(self, x) -> np.ndarray:
        return self._problem.joints(_f(x))

    def minimize(self, x0, step, xtol: float, max_iter: int, max_evals, embed_joints=(), etol: float = 0.0):
        """:func:`mvpose.fit.neldermead.minimize` of this stage's cost, compiled, with the joints
        ``embed_joints`` as the embedding; None where the search must run in numpy (a point
        behind a camera)."""
        from .types import NelderMeadResult

        x0 = _f(x0)
        steps = _f(np.broadcast_to(np.asarray(step, float), x0.shape))
        cap = np.iinfo(np.int64).max if max_evals is None else int(max_evals)
        sims, costs, kinds, it, n_evals, converged, ok = self._problem.minimize(
            x0, steps, float(xtol), int(max_iter), cap, _i(embed_joints), float(etol))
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
