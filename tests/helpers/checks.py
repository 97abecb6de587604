"""Assertions that say by how much they missed, input-type runners, a gradient checker.

``check_grad`` is the one gradient test used on every op: it compares the
Jacobian built from ``pytensor.grad`` with central finite differences
(4-point, Richardson-extrapolated), element by element. ``run`` evaluates a
forward function on one of :data:`INPUT_KINDS` (the ``input_kind`` fixture of
``tests/conftest.py`` runs a test on each).
"""

import numpy as np
import pytensor
import pytensor.tensor as pt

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
# running forward functions on the three input types
# ---------------------------------------------------------------------------

INPUT_KINDS = ("ndarray", "TensorConstant", "TensorVariable")


def run(fn, kind, arrays, **fixed):
    """Evaluate ``fn(**arrays, **fixed)`` with the arrays passed as ``kind``; return NumPy.

    ``arrays`` holds the arguments converted to the input type; ``fixed``
    (constants, keyword-only Python values) is passed unchanged. A tuple result
    is returned as a tuple of arrays.
    """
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


__all__ = ["INPUT_KINDS", "assert_rel", "check_grad", "rel_miss", "run"]


def chi2_against_density(y, grid, density, edges):
    """Pearson's χ² of the draws ``y`` binned at ``edges`` against the probabilities
    the ``density`` (evaluated on ``grid``) gives each bin by the trapezoidal rule,
    normalised over the bins: ``(χ², degrees of freedom, p)``. The likelihood tests
    hold a simulator's draws to the density the model writes for them."""
    from scipy import stats

    mass = np.array([np.trapezoid(density[(grid >= a) & (grid <= b)],
                                  grid[(grid >= a) & (grid <= b)])
                     for a, b in zip(edges[:-1], edges[1:], strict=True)])
    expected = len(y) * mass / mass.sum()
    observed = np.histogram(y, edges)[0]
    chi2 = float(np.sum((observed - expected) ** 2 / expected))
    dof = len(observed) - 1
    return chi2, dof, float(stats.chi2.sf(chi2, dof))
