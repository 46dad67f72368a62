"""Nelder-Mead simplex search (paper section 5, eqs. 7-11; Lagarias et al. 1998).

The algorithm of Lagarias, Reeds, Wright and Wright (1998), "Convergence properties of the
Nelder-Mead simplex method in low dimensions", with the standard coefficients of eq. 7:
reflection ``rho = 1``, expansion ``chi = 2``, contraction ``gamma = 0.5``, shrink
``sigma = 0.5``. One iteration, with the vertices sorted ``f(x_1) <= ... <= f(x_{n+1})`` and
``xbar`` the centroid of the ``n`` best:

* reflect ``x_r = (1 + rho) xbar - rho x_{n+1}`` (eq. 8); accept if ``f_1 <= f_r < f_n``;
* if ``f_r < f_1`` expand ``x_e = xbar + chi (x_r - xbar)`` (eq. 9); keep the better of x_e, x_r;
* if ``f_n <= f_r < f_{n+1}`` contract outside ``x_c = xbar + gamma (x_r - xbar)``; accept if
  ``f_c <= f_r``;
* if ``f_r >= f_{n+1}`` contract inside ``x_cc = x_{n+1} + gamma (xbar - x_{n+1})`` (eq. 10);
  accept if ``f_cc < f_{n+1}``;
* otherwise shrink towards the best vertex: ``x_i = x_1 + sigma (x_i - x_1)`` (eq. 11).

The search stops when the simplex diameter -- the largest distance of a vertex from the best
vertex -- falls to ``xtol`` or below (and, if ``ftol`` is given, the spread of the costs to
``ftol`` or below), or when ``max_iter`` iterations or ``max_evals`` evaluations are used up.
With ``embed`` (a map of a vertex to points, e.g. the joints a pose places) it also stops when no
vertex places any point farther than ``etol`` from where the best vertex does: a direction of the
parameters that moves nothing (an upper arm's twist with the elbow straight) then no longer keeps
the search going until its budget is spent.
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

from .types import NelderMeadResult

RHO, CHI, GAMMA, SIGMA = 1.0, 2.0, 0.5, 0.5


def initial_simplex(x0: np.ndarray, step) -> np.ndarray:
    """The (n+1, n) starting simplex: ``x0`` and ``x0 + step_i e_i`` for each axis i.

    Parameters
    ----------
    x0 : (n,) array
        Starting point.
    step : float or (n,) array
        Edge length along each axis (same units as ``x0``). Zero steps are not allowed.
    """
    x0 = np.asarray(x0, float).ravel()
    n = x0.size
    s = np.broadcast_to(np.asarray(step, float), (n,)).copy()
    if np.any(s == 0) or not np.all(np.isfinite(s)):
        raise ValueError("Nelder-Mead steps must be finite and non-zero")
    sim = np.tile(x0, (n + 1, 1))
    sim[1:] += np.diag(s)
    return sim


def minimize(
    f: Callable[[np.ndarray], float],
    x0,
    *,
    step=0.1,
    xtol: float = 1e-4,
    ftol: float | None = None,
    max_iter: int = 1000,
    max_evals: int | None = None,
    record: bool = True,
    embed: Callable[[np.ndarray], np.ndarray] | None = None,
    etol: float = 0.0,
) -> NelderMeadResult:
    """Minimise ``f`` by the Nelder-Mead simplex method, recording every iteration.

    Parameters
    ----------
    f : callable
        Objective, ``f(x: (n,) array) -> float``. Non-finite values are treated as +inf.
    x0 : (n,) array_like
        Starting point.
    step : float or (n,) array_like
        Initial simplex edge per axis (units of x).
    xtol : float
        Stop when the simplex diameter ``max_i ||x_i - x_1||`` is ``<= xtol`` (units of x).
    ftol : float, optional
        If given, also require ``max_i |f_i - f_1| <= ftol`` to stop.
    max_iter : int
        Iteration limit.
    max_evals : int, optional
        Limit on objective evaluations (None: only ``max_iter`` limits the search). The limit
        is checked before each iteration, so it may be exceeded by up to ``n + 2``.
    record : bool
        Keep the simplex and costs of every iteration (default). If False only the last is kept.
    embed : callable, optional
        ``embed(x) -> (k, d) array`` of points; with it the search also stops when every vertex's
        points lie within ``etol`` (Euclidean, per point) of the best vertex's.
    etol : float
        Tolerance of the ``embed`` test (units of the points).

    Returns
    -------
    NelderMeadResult
        ``simplices[0]`` / ``costs[0]`` / ``steps[0] == "init"`` are the sorted initial simplex;
        row ``k > 0`` is the sorted simplex after iteration ``k``. ``n_iterations`` therefore
        counts the initial simplex too; the number of iterations proper is ``n_iterations - 1``.
    """
    sim = initial_simplex(x0, step)
    n = sim.shape[1]
    n_evals = 0

    def fe(x):
        nonlocal n_evals
        n_evals += 1
        v = float(f(x))
        return v if math.isfinite(v) else math.inf

    fs = np.array([fe(v) for v in sim])
    order = np.argsort(fs, kind="stable")
    sim, fs = sim[order], fs[order]
    # the embedded vertices, kept in the simplex's order (one new embedding per iteration)
    emb = None if embed is None else np.stack([np.asarray(embed(v), float) for v in sim])
    sims = [sim.copy()]
    costs = [fs.copy()]
    kinds = ["init"]
    converged = False
    it = 0
    max_evals = np.inf if max_evals is None else max_evals

    def done() -> bool:
        d = sim[1:] - sim[0]  # (np.linalg.norm's own sum, without its wrappers)
        diam = np.maximum.reduce(np.sqrt(np.add.reduce(d * d, axis=1)), axis=None) if n else 0.0
        if diam > xtol and not (emb is not None and n and float(np.sqrt(
                np.maximum.reduce(np.add.reduce((emb[1:] - emb[0]) ** 2, axis=-1), axis=None))) <= etol):
            return False
        if ftol is not None and np.max(np.abs(fs[1:] - fs[0])) > ftol:
            return False
        return True

    converged = done()
    while not converged and it < max_iter and n_evals < max_evals:
        it += 1
        xbar = np.add.reduce(sim[:-1], axis=0) / n  # (the mean of the n best, as ndarray.mean computes it)
        worst = sim[-1]
        xr = (1 + RHO) * xbar - RHO * worst
        fr = fe(xr)
        kind = None
        if fr < fs[0]:
            xe = xbar + CHI * (xr - xbar)
            fe_ = fe(xe)
            if fe_ < fr:
                sim[-1], fs[-1], kind = xe, fe_, "expand"
            else:
                sim[-1], fs[-1], kind = xr, fr, "reflect"
        elif fr < fs[-2]:
            sim[-1], fs[-1], kind = xr, fr, "reflect"
        elif fr < fs[-1]:
            xc = xbar + GAMMA * (xr - xbar)
            fc = fe(xc)
            if fc <= fr:
                sim[-1], fs[-1], kind = xc, fc, "contract_outside"
        else:
            xcc = worst + GAMMA * (xbar - worst)
            fcc = fe(xcc)
            if fcc < fs[-1]:
                sim[-1], fs[-1], kind = xcc, fcc, "contract_inside"
        if kind is None:
            kind = "shrink"
            sim[1:] = sim[0] + SIGMA * (sim[1:] - sim[0])
            for i in range(1, n + 1):
                fs[i] = fe(sim[i])
            if emb is not None:
                emb[1:] = np.stack([np.asarray(embed(v), float) for v in sim[1:]])
        elif emb is not None:
            emb[-1] = embed(sim[-1])
        order = np.argsort(fs, kind="stable")
        sim, fs = sim[order], fs[order]
        if emb is not None:
            emb = emb[order]
        if record:
            sims.append(sim.copy())
            costs.append(fs.copy())
            kinds.append(kind)
        else:
            sims[-1:] = [sim.copy()]
            costs[-1:] = [fs.copy()]
            kinds[-1:] = [kind]
        converged = done()

    return NelderMeadResult(
        x=sim[0].copy(),
        cost=float(fs[0]),
        simplices=np.asarray(sims),
        costs=np.asarray(costs),
        steps=tuple(kinds),
        n_evals=n_evals,
        converged=bool(converged),
    )
