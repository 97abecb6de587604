"""Shared test helpers: mpmath references, a gradient checker, input-type runners.

The references here are written directly from the equations of DESIGN.md §2
in mpmath (``dps`` = :data:`DPS`), without importing any formula from
``janssen.models``: only the constants (R, ρ, g, k) are shared. They are the
"truth" the float64 implementations are tested against.

``check_grad`` is the one gradient test used on every op: it compares the
Jacobian built from ``pytensor.grad`` with central finite differences
(4-point, Richardson-extrapolated), element by element.

Every in-process fit of the session reuses the compiled model of its design
(:func:`_compile_once_per_design`).
"""

import mpmath
import numpy as np
import pytest
from janssen.inference import reuse
from janssen.models import PAPER


@pytest.fixture(autouse=True, scope="session")
def _compile_once_per_design():
    """Fits of one design share a compiled model (:func:`janssen.inference.reuse.across_fits`):
    the many in-process fits of the test suite (``test_columns`` alone fits 50 files of
    20 model structures) compile each structure once; the draws are bit-identical to
    fresh builds (``tests/test_reuse.py``)."""
    with reuse.across_fits():
        yield

#: Decimal digits of the mpmath references (the issue asks for at least 40).
DPS = 50
mp = mpmath.mp
mp.dps = DPS

# ---------------------------------------------------------------------------
# assertions with messages that say by how much they missed
# ---------------------------------------------------------------------------


def rel_miss(actual, expected):
    """Elementwise ``|actual − expected| / |expected|`` (absolute where expected is 0)."""
    actual = np.asarray(actual, dtype=float)
    expected = np.asarray(expected, dtype=float)
    scale = np.where(expected == 0, 1.0, np.abs(expected))
    return np.abs(actual - expected) / scale


def assert_rel(actual, expected, rtol, what, *, where=None):
    """Assert ``actual ≈ expected`` to ``rtol`` relative; the message gives the worst miss."""
    actual, expected = np.broadcast_arrays(np.asarray(actual, float), np.asarray(expected, float))
    assert np.all(np.isfinite(actual)), f"{what}: non-finite values {actual[~np.isfinite(actual)]}"
    miss = rel_miss(actual, expected)
    worst = int(np.argmax(miss)) if miss.size else 0
    at = "" if where is None else f" at {np.ravel(where)[worst]!r}"
    assert np.all(miss <= rtol), (
        f"{what}: relative miss {miss.ravel()[worst]:.3e} > {rtol:.0e}{at} "
        f"(got {actual.ravel()[worst]!r}, reference {expected.ravel()[worst]!r}; "
        f"{int(np.sum(miss > rtol))} of {miss.size} values off)"
    )


# ---------------------------------------------------------------------------
# mpmath references (independent of janssen.models)
# ---------------------------------------------------------------------------


def mpf(x):
    """Exact mpmath copy of a float64 (an mpmath number passes through unchanged)."""
    return x if isinstance(x, mpmath.mpf) else mp.mpf(float(x))


def mp_log_exprel(z):
    """``log((eᶻ − 1)/z)``, with its limit 0 at ``z = 0``."""
    z = mpf(z)
    if z == 0:
        return mp.mpf(0)
    return mp.log(mp.expm1(z) / z)


def mp_dlog_exprel(z):
    """``d/dz log((eᶻ − 1)/z)`` by mpmath's high-precision numerical differentiation."""
    with mp.workdps(DPS):
        return mp.diff(mp_log_exprel, mpf(z))


def mp_weight(height, constants=PAPER):
    """``ρ g π R² H`` [N], with ``ρ = ν ρ_bead``."""
    c = constants
    return (mpf(c.compacity) * mpf(c.bead_density_kg_m3) * mpf(c.gravity_m_s2) * mp.pi
            * mpf(c.radius_m) ** 2 * height)


def mp_janssen(height, p, direction, constants=PAPER):
    """Janssen force ``W(H)·(e^{εx} − 1)/(εx)``, ``x = 2pH/R`` [N], eq. (1)."""
    height, p, direction = mpf(height), mpf(p), mpf(direction)
    z = direction * 2 * p * height / mpf(constants.radius_m)
    w = mp_weight(height, constants)
    return w if z == 0 else w * mp.expm1(z) / z


def _mp_strength_and_slope(t, height, p_s0, q_s, constants):
    """``S(t)`` and ``dS/dt`` with ``K µs(t) = p_s0 + q_s log10 t``; slope from exprel′."""
    r = mpf(constants.radius_m)
    x = 2 * (p_s0 + q_s * mp.log10(t)) * height / r
    w = mp_weight(height, constants)
    if x == 0:
        s, ds_dx = w, w / 2
    else:
        s = w * mp.expm1(x) / x
        ds_dx = w * (mp.exp(x) * (x - 1) + 1) / x**2
    dx_dt = 2 * q_s * height / (r * t * mp.log(10))
    return s, ds_dx * dx_dt


class StickProblem:
    """``g(t) = S(t) − F_min − k V t`` written in mpmath for one row (SI inside)."""

    def __init__(self, *, velocity_um_s, force_min_N, height_m, p_s0, q_s,
                 constants=PAPER):
        self.constants = constants
        self.height, self.p_s0, self.q_s = mpf(height_m), mpf(p_s0), mpf(q_s)
        self.force_min = mpf(force_min_N)
        self.load_rate = mpf(constants.stiffness_N_m) * mpf(velocity_um_s) / 10**6

    def strength(self, t):
        return _mp_strength_and_slope(t, self.height, self.p_s0, self.q_s, self.constants)

    def gap(self, t):
        return self.strength(t)[0] - self.force_min - self.load_rate * t

    def gap_slope(self, t):
        return self.strength(t)[1] - self.load_rate

    def larger_root(self, *, log10_lo=-8, log10_hi=13, n=400):
        """Largest ``t`` with ``g = 0`` where ``g`` falls through zero, or None.

        Scans a log grid of ``t`` for the last + → − sign change of ``g``,
        then refines inside that bracket (Anderson–Björk, then secant).
        """
        with mp.workdps(DPS):
            grid = [mp.mpf(10) ** (log10_lo + (log10_hi - log10_lo) * mp.mpf(i) / (n - 1))
                    for i in range(n)]
            values = [self.gap(t) for t in grid]
            last = None
            for i in range(n - 1):
                if values[i] > 0 and values[i + 1] <= 0:
                    last = i
            if last is None:
                return None
            lo, hi = grid[last], grid[last + 1]
            root = mp.findroot(self.gap, (lo, hi), solver="anderson", verify=False)
            root = mp.findroot(self.gap, root, solver="secant")
            assert lo <= root <= hi, f"mpmath root {root} left its bracket [{lo}, {hi}]"
            return root

    def tangency(self):
        """The merged double root: ``t_c`` with ``S − t S′ = F_min``, and ``V_c`` [µm/s].

        At the transition ``g = 0`` and ``g′ = 0``, so ``S(t) − t S′(t) = F_min``
        and ``k V_c = S′(t_c)``; ``S − t S′`` increases with ``t`` for ``α < 1``.
        """
        with mp.workdps(DPS):
            def h(t):
                s, ds = self.strength(t)
                return s - t * ds - self.force_min

            grid = [mp.mpf(10) ** (mp.mpf(e) / 4) for e in range(-40, 53)]
            values = [h(t) for t in grid]
            i = next(i for i in range(len(grid) - 1) if values[i] < 0 <= values[i + 1])
            t_c = mp.findroot(h, (grid[i], grid[i + 1]), solver="anderson")
            t_c = mp.findroot(h, t_c, solver="secant")
            v_c = self.strength(t_c)[1] / mpf(self.constants.stiffness_N_m) * 10**6
            return t_c, v_c


# ---------------------------------------------------------------------------
# running forward functions on the three input types
# ---------------------------------------------------------------------------

INPUT_KINDS = ("ndarray", "TensorConstant", "TensorVariable")


@pytest.fixture(params=INPUT_KINDS)
def input_kind(request):
    """Input type of the array arguments: ndarray, TensorConstant or TensorVariable."""
    return request.param


def run(fn, kind, arrays, **fixed):
    """Evaluate ``fn(**arrays, **fixed)`` with the arrays passed as ``kind``; return NumPy.

    ``arrays`` holds the arguments converted to the input type; ``fixed``
    (constants, keyword-only Python values) is passed unchanged. A tuple result
    is returned as a tuple of arrays.
    """
    import pytensor
    import pytensor.tensor as pt

    arrays = {k: np.asarray(v, dtype=float) for k, v in arrays.items()}
    if kind == "ndarray":
        out = fn(**arrays, **fixed)
        outs = list(out) if isinstance(out, tuple) else [out]
        if any(type(o).__module__.startswith("pytensor") for o in outs):
            outs = pytensor.function([], outs)()  # a PyTensor-only function (the Op)
        outs = [np.asarray(o) for o in outs]
        return tuple(outs) if isinstance(out, tuple) else outs[0]
    if kind == "TensorConstant":
        args = {k: pt.constant(v) for k, v in arrays.items()}
        inputs, values = [], []
    elif kind == "TensorVariable":
        # Length-1 axes are declared static so that PyTensor may broadcast them.
        args = {k: pt.tensor(name=k, dtype="float64",
                             shape=tuple(1 if n == 1 else None for n in v.shape))
                for k, v in arrays.items()}
        inputs, values = list(args.values()), list(arrays.values())
    else:
        raise ValueError(kind)
    out = fn(**args, **fixed)
    outs = list(out) if isinstance(out, tuple) else [out]
    for o in outs:
        assert type(o).__module__.startswith("pytensor"), (
            f"{kind} input gave a {type(o).__name__}, not a PyTensor graph")
    results = pytensor.function(inputs, outs)(*values)
    results = [np.asarray(r) for r in results]
    return tuple(results) if isinstance(out, tuple) else results[0]


# ---------------------------------------------------------------------------
# gradients against finite differences
# ---------------------------------------------------------------------------


def check_grad(build, point, *, wrt=None, rtol=1e-6, atol=0.0, h_rel=1e-6, h_floor=1.0,
               output=0):
    """Assert ``pytensor.grad`` of ``build`` matches central finite differences.

    Both sides are full Jacobians ``J[j, i] = ∂outⱼ/∂xᵢ`` (``out`` flattened):
    row ``j`` is ``pytensor.grad(eⱼ·out, x)`` (one compiled graph, one-hot
    cotangent ``eⱼ``); column ``i`` is a 4-point central
    difference, Richardson-extrapolated,
    ``[8(f(x+h) − f(x−h)) − (f(x+2h) − f(x−2h))]/(12h)``, with
    ``h = h_rel·max(|xᵢ|, h_floor)``. An entry passes when
    ``|J_ad − J_fd| ≤ atol + rtol·max_i′|J_fd[j, i′]|`` (the scale of output
    ``j``'s derivatives with respect to that input), so the solver noise of an
    unrelated row cannot pose as a gradient error, and every non-zero derivative
    of an elementwise op is tested to ``rtol`` relative.

    Parameters
    ----------
    build : callable
        ``build(**tensors)`` returns a tensor, or a tuple whose ``output``-th
        element is tested.
    point : dict
        Input name → value (array or float) at which to test.
    wrt : list of str, optional
        Inputs to differentiate with respect to (default: all).
    rtol, atol : float
        Tolerances, as above.
    h_rel, h_floor : float or dict
        Finite-difference step, per input if a dict.

    Returns
    -------
    dict
        Input name → (pytensor Jacobian, finite-difference Jacobian), each of
        shape ``(out.size, x.size)``.
    """
    import pytensor
    import pytensor.tensor as pt

    values = {k: np.asarray(v, dtype=float) for k, v in point.items()}
    order = list(values)
    wrt = order if wrt is None else list(wrt)
    tensors = {k: pt.tensor(name=k, dtype="float64", shape=v.shape) for k, v in values.items()}
    out = build(**tensors)
    if isinstance(out, (tuple, list)):
        out = out[output]
    out = pt.as_tensor_variable(out).flatten()
    inputs = [tensors[k] for k in order]
    f_out = pytensor.function(inputs, out)
    n_out = np.asarray(f_out(*[values[k] for k in order])).size
    # Row j of the Jacobian is the gradient of cotangent · out with a one-hot cotangent:
    # one compiled pytensor.grad graph, evaluated once per output element.
    cotangent = pt.dvector("cotangent")
    f_vjp = pytensor.function(
        [*inputs, cotangent], pt.grad((cotangent * out).sum(), [tensors[k] for k in wrt]))
    rows = [f_vjp(*[values[k] for k in order], np.eye(n_out)[j]) for j in range(n_out)]
    jac_ad = {k: np.stack([np.ravel(row[m]) for row in rows]) for m, k in enumerate(wrt)}

    def evaluate(name, x):
        return np.asarray(f_out(*[x if k == name else values[k] for k in order]), float)

    report, failures = {}, []
    for name in wrt:
        x0 = values[name]
        hr = h_rel[name] if isinstance(h_rel, dict) else h_rel
        hf = h_floor[name] if isinstance(h_floor, dict) else h_floor
        jac_fd = np.zeros((n_out, x0.size))
        for i in range(x0.size):
            h = hr * max(abs(float(x0.flat[i])), hf)

            def at(shift, i=i, x0=x0, name=name):
                x = x0.copy()
                x.flat[i] += shift
                return evaluate(name, x)

            jac_fd[:, i] = (8 * (at(h) - at(-h)) - (at(2 * h) - at(-2 * h))) / (12 * h)
        ad = jac_ad[name]
        report[name] = (ad, jac_fd)
        if not np.all(np.isfinite(ad)):
            failures.append(f"d/d{name}: pytensor gradient not finite:\n{ad}")
            continue
        scale = np.max(np.abs(jac_fd), axis=1, keepdims=True)
        miss = np.abs(ad - jac_fd)
        for j, i in zip(*np.nonzero(miss > atol + rtol * scale), strict=True):
            rel = miss[j, i] / max(scale[j, 0], 1e-300)
            failures.append(
                f"d out[{j}] / d {name}[{i}] at {name}={x0.flat[i]!r}: pytensor "
                f"{ad[j, i]!r} vs FD {jac_fd[j, i]!r}, miss {rel:.2e} of scale "
                f"{scale[j, 0]:.3e} > rtol {rtol:.0e} (atol {atol:.0e})")
    assert not failures, "gradient check failed:\n  " + "\n  ".join(failures)
    return report


__all__ = ["DPS", "INPUT_KINDS", "StickProblem", "assert_rel", "check_grad", "mp",
           "mp_dlog_exprel", "mp_janssen", "mp_log_exprel", "mp_weight", "mpf", "rel_miss",
           "run"]
