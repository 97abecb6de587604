"""BFGS in NumPy: the posterior mode of the Laplace approximation and NUTS's warm start.

Every NUTS fit starts from the Laplace approximation (:mod:`.engines`), which
needs the mode of ``logp``. ``scipy.optimize.minimize`` found it before, but
importing ``scipy.optimize`` (it pulls in ``scipy.linalg``, ``scipy.sparse`` and
the linear-programming solvers) costs 0.3–0.4 s of a 4 s stick-slip fit, more
than the optimisation itself (a few hundred gradients at ~50 µs). This module
is the same algorithm in ~100 lines of NumPy: BFGS with a line search that
meets the strong Wolfe conditions (Nocedal & Wright, *Numerical
Optimization*, 2nd ed., Algorithms 6.1, 3.5 and 3.6), started as SciPy starts
it (a first step of length ~1, then the step the last decrease predicts).

It minimises ``f`` given ``fun_and_grad(x) -> (f, ∇f)``. A non-finite ``f``
(a point outside the model's support) is treated as "too far": the line
search shortens the step, so the optimiser never leaves the support it
started in.
"""

from typing import NamedTuple

import numpy as np

__all__ = ["BFGSResult", "minimize_bfgs"]

#: Sufficient decrease (Armijo) and curvature constants of the strong Wolfe
#: conditions, the usual quasi-Newton values (Nocedal & Wright §3.1).
ARMIJO_C1 = 1e-4
CURVATURE_C2 = 0.9
#: Trial steps per line search before it gives up.
LINE_SEARCH_STEPS = 25


class BFGSResult(NamedTuple):
    """The end point of :func:`minimize_bfgs`.

    Attributes
    ----------
    x : ndarray (d,)
    fun : float
    jac : ndarray (d,)
        Gradient at ``x``.
    hess_inv : ndarray (d, d)
        BFGS's estimate of the inverse Hessian at ``x``.
    success : bool
        ``max |jac| <= gtol`` was reached (not: the iterations ran out or a
        line search found no step that decreases ``f``).
    nit : int
        Iterations (accepted steps).
    nfev : int
        Calls of ``fun_and_grad``.
    """

    x: np.ndarray
    fun: float
    jac: np.ndarray
    hess_inv: np.ndarray
    success: bool
    nit: int
    nfev: int


def _interpolate(lo, f_lo, d_lo, hi, f_hi):
    """Minimiser of the quadratic through ``f_lo, d_lo`` at ``lo`` and ``f_hi`` at ``hi``,
    kept inside the middle 80 % of the bracket (bisection where it is not finite)."""
    width = hi - lo
    curvature = f_hi - f_lo - d_lo * width
    a = lo - d_lo * width**2 / (2.0 * curvature) if curvature > 0 else np.nan
    low, high = sorted((lo + 0.1 * width, hi - 0.1 * width))
    return a if np.isfinite(a) and low <= a <= high else lo + 0.5 * width


def _line_search(phi, f0, d0, step):
    """A step meeting the strong Wolfe conditions along a descent direction.

    ``phi(a) -> (f, dphi, x, g)`` is ``f`` along the direction; ``f0, d0`` its
    value and slope at 0 (``d0 < 0``). Returns ``(a, f, x, g)`` or None.
    Algorithm 3.5 (bracketing, doubling the step) and 3.6 (zoom) of Nocedal &
    Wright; a non-finite value counts as a failed decrease.
    """
    def armijo_fails(a, f):
        return not np.isfinite(f) or f > f0 + ARMIJO_C1 * a * d0

    def zoom(lo, f_lo, d_lo, x_lo, g_lo, hi, f_hi, budget):
        for _ in range(budget):
            a = _interpolate(lo, f_lo, d_lo, hi, f_hi) if np.isfinite(f_hi) else 0.5 * (lo + hi)
            f, d, x, g = phi(a)
            if armijo_fails(a, f) or f >= f_lo:
                hi, f_hi = a, f
            else:
                if abs(d) <= -CURVATURE_C2 * d0:
                    return a, f, x, g
                if d * (hi - lo) >= 0:
                    hi, f_hi = lo, f_lo
                lo, f_lo, d_lo, x_lo, g_lo = a, f, d, x, g
        # Out of trials: the best point with sufficient decrease, if any (BFGS then
        # skips its update when the curvature condition fails).
        return (lo, f_lo, x_lo, g_lo) if lo > 0 else None

    prev, f_prev, d_prev, x_prev, g_prev = 0.0, f0, d0, None, None
    a = step
    for i in range(LINE_SEARCH_STEPS):
        f, d, x, g = phi(a)
        if armijo_fails(a, f) or (i > 0 and f >= f_prev):
            return zoom(prev, f_prev, d_prev, x_prev, g_prev, a, f, LINE_SEARCH_STEPS - i)
        if abs(d) <= -CURVATURE_C2 * d0:
            return a, f, x, g
        if d >= 0:  # past the minimum along the line: bracketed from above
            return zoom(a, f, d, x, g, prev, f_prev, LINE_SEARCH_STEPS - i)
        prev, f_prev, d_prev, x_prev, g_prev = a, f, d, x, g
        a *= 2.0
    return None


def minimize_bfgs(fun_and_grad, x0, *, gtol=1e-6, max_iter=2000) -> BFGSResult:
    """Minimise ``f`` by BFGS with a strong-Wolfe line search.

    Parameters
    ----------
    fun_and_grad : callable
        ``x -> (f, ∇f)``, ``x`` a float vector of shape (d,).
    x0 : array_like (d,)
        Start; ``f(x0)`` must be finite.
    gtol : float
        Stop when ``max |∇f| <= gtol`` (SciPy's ``gtol``, the ∞-norm).
    max_iter : int
        Iterations at most.

    Returns
    -------
    BFGSResult
    """
    x = np.array(x0, dtype=float)
    calls = [0]

    def evaluate(z):
        calls[0] += 1
        f, g = fun_and_grad(z)
        return float(f), np.asarray(g, dtype=float)

    f, g = evaluate(x)
    if not np.isfinite(f):
        raise ValueError(f"minimize_bfgs: f(x0) is not finite ({f})")
    d = len(x)
    H = np.eye(d)
    f_before = f + 0.5 * np.linalg.norm(g)  # SciPy's start: a first step of length ~1
    success, nit = bool(np.max(np.abs(g), initial=0.0) <= gtol), 0
    while not success and nit < max_iter:
        p = -H @ g
        d0 = float(g @ p)
        if not d0 < 0:  # H lost positive definiteness to rounding: steepest descent
            H, p = np.eye(d), -g
            d0 = float(g @ p)

        def phi(a, p=p, x=x):
            z = x + a * p
            fz, gz = evaluate(z)
            return fz, float(gz @ p), z, gz

        step = min(1.0, 1.01 * 2.0 * (f - f_before) / d0) if f_before > f else 1.0
        found = _line_search(phi, f, d0, step if step > 0 else 1.0)
        if found is None:
            break  # no decrease along p: at the precision of f, as SciPy reports it
        _, f_new, x_new, g_new = found
        s, y = x_new - x, g_new - g
        sy = float(s @ y)
        if sy > 1e-12 * np.linalg.norm(s) * np.linalg.norm(y):
            if nit == 0:  # scale the start (Nocedal & Wright eq. 6.20)
                H = np.eye(d) * (sy / float(y @ y))
            rho = 1.0 / sy
            Hy = H @ y
            H = H - rho * (np.outer(s, Hy) + np.outer(Hy, s)) + (
                rho * rho * float(y @ Hy) + rho) * np.outer(s, s)
        f_before, x, f, g = f, x_new, f_new, g_new
        nit += 1
        success = bool(np.max(np.abs(g)) <= gtol)
    return BFGSResult(x=x, fun=f, jac=g, hess_inv=H, success=success, nit=nit, nfev=calls[0])
