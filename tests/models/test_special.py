"""log exprel and its slope against mpmath, at every edge its guards protect.

``log exprel(z) = log((eᶻ − 1)/z)`` carries every likelihood of the column
force (DESIGN.md §2), so it must be finite, accurate and have finite, correct
gradients from ``z = 0`` exactly to ``|z| = 10⁴`` for both signs, across the
series/closed-form switch (``SERIES_BELOW``) and the ``expm1`` cap
(``EXPM1_CAP``). References are mpmath at ``helpers.references.DPS`` digits.
"""

import warnings

import numpy as np
import pytest
from helpers.checks import assert_rel, check_grad, run
from helpers.references import DPS, mp, mp_dlog_exprel, mp_log_exprel, mpf
from janssen.models.special import (
    CURVATURE_SERIES_BELOW,
    EXPM1_CAP,
    SERIES_BELOW,
    d2log_exprel,
    d3log_exprel,
    dlog_exprel,
    exprel,
    log_exprel,
    log_exprel_prime,
)

RTOL = 1e-10  # the bound for log force; log exprel is its only non-trivial term

_B, _C = SERIES_BELOW, EXPM1_CAP
#: The edges the issue lists, both signs, plus both sides of each guard.
EDGES = np.array(sorted({
    0.0,
    *(s * z for s in (1.0, -1.0) for z in (
        1e-300, 1e-12, 1e-8, 1e-3, 1.0, 30.0, 700.0, 1e4,
        np.nextafter(_B, 0.0), _B, np.nextafter(_B, 1.0), _B * (1 - 1e-9), _B * (1 + 1e-9),
        np.nextafter(_C, 0.0), _C, np.nextafter(_C, np.inf), 709.78, 710.0, 800.0,
    )),
}))
#: A dense log grid, both signs, from 1e-14 to 1e4.
GRID = np.concatenate([-np.logspace(-14, 4, 91)[::-1], [0.0], np.logspace(-14, 4, 91)])


def mp_log_exprel_prime(z):
    """``log exprel′(z)``: ``exprel′(z) = (eᶻ(z − 1) + 1)/z²``, or near 0 its Taylor
    series ``Σₙ (n + 1) zⁿ/(n + 2)!`` (the closed form's numerator cancels to z²/2)."""
    z = mpf(z)
    if abs(z) < 0.5:
        return mp.log(mp.fsum((n + 1) * z**n / mp.factorial(n + 2) for n in range(80)))
    return mp.log((mp.exp(z) * (z - 1) + 1) / z**2)


def reference(fn, z):
    return np.array([float(fn(v)) for v in np.ravel(z)]).reshape(np.shape(z))


@pytest.mark.parametrize("points", [EDGES, GRID], ids=["edges", "log-grid"])
def test_log_exprel_matches_mpmath(points):
    """log exprel is accurate to 1e-10 relative at every edge and across 18 decades."""
    assert_rel(log_exprel(points), reference(mp_log_exprel, points), RTOL, "log_exprel",
               where=points)


@pytest.mark.parametrize("points", [EDGES, GRID], ids=["edges", "log-grid"])
def test_dlog_exprel_matches_mpmath_derivative(points):
    """dlog_exprel equals mpmath's derivative of log((eᶻ−1)/z) to 1e-10 relative."""
    assert_rel(dlog_exprel(points), reference(mp_dlog_exprel, points), RTOL, "dlog_exprel",
               where=points)


@pytest.mark.parametrize("points", [EDGES, GRID], ids=["edges", "log-grid"])
def test_log_exprel_prime_matches_mpmath(points):
    """log exprel′ is accurate to 1e-10 (absolute where it crosses 0 at z = 1, relative
    elsewhere)."""
    got, ref = log_exprel_prime(points), reference(mp_log_exprel_prime, points)
    miss = np.abs(got - ref) / np.maximum(np.abs(ref), 1.0)
    worst = int(np.argmax(miss))
    assert np.all(miss <= RTOL), (
        f"log_exprel_prime missed by {miss[worst]:.2e} at z={points[worst]!r} "
        f"(got {got[worst]!r}, mpmath {ref[worst]!r})")


def test_exprel_matches_mpmath_and_overflows_only_with_its_value():
    """exprel is 1e-10 accurate up to z = 709, and is inf only where (eᶻ−1)/z > float max."""
    z = EDGES[np.abs(EDGES) <= 709.78]
    ref = np.array([float(mp.expm1(mpf(v)) / mpf(v)) if v != 0 else 1.0 for v in z])
    assert_rel(exprel(z), ref, RTOL, "exprel", where=z)
    with np.errstate(over="ignore"):
        assert np.isinf(exprel(800.0)), "exprel(800) ≈ 10^344 should overflow to inf"
    assert exprel(0.0) == 1.0, f"exprel(0) = {exprel(0.0)!r}, not exactly 1"


def test_exact_values_at_zero():
    """At z = 0 exactly: log exprel = 0, slope = ½, log exprel′ = log ½ (no 0/0)."""
    assert log_exprel(0.0) == 0.0, f"log_exprel(0) = {log_exprel(0.0)!r}"
    assert dlog_exprel(0.0) == 0.5, f"dlog_exprel(0) = {dlog_exprel(0.0)!r}"
    assert_rel(log_exprel_prime(0.0), np.log(0.5), 1e-15, "log_exprel_prime(0)")


@pytest.mark.parametrize("fn", [log_exprel, dlog_exprel, log_exprel_prime],
                         ids=lambda f: f.__name__)
def test_no_floating_point_warning_anywhere(fn):
    """No overflow, invalid or divide-by-zero in NumPy at any edge (errstate 'raise'),
    including the branch that `where` evaluates and discards. (Underflow is allowed:
    z² at z = 1e-300 rounds to 0, which is the right answer.)"""
    with np.errstate(over="raise", invalid="raise", divide="raise", under="ignore"):
        out = fn(np.concatenate([EDGES, GRID]))
    assert np.all(np.isfinite(out)), f"{fn.__name__} not finite at {EDGES[~np.isfinite(out)]}"


def test_expm1_cap_is_needed_and_holds():
    """Beyond 355 the square of expm1, which the gradient of 1/expm1 holds, overflows
    (the guard's reason, below EXPM1_CAP it does not); dlog_exprel is finite and
    continuous across the cap to 1e-15."""
    with np.errstate(over="raise"), pytest.raises(FloatingPointError):
        np.expm1(356.0) ** 2
    with np.errstate(over="raise"):
        assert np.isfinite(np.expm1(EXPM1_CAP) ** 2)
    below, at, above = np.nextafter(EXPM1_CAP, 0), EXPM1_CAP, np.nextafter(EXPM1_CAP, np.inf)
    with np.errstate(all="raise"):
        values = dlog_exprel(np.array([below, at, above, 710.0, 1e4]))
    jump = np.max(np.abs(np.diff(values[:3])))
    assert jump < 1e-15, f"dlog_exprel jumps by {jump:.2e} across EXPM1_CAP"
    assert_rel(values, reference(mp_dlog_exprel, [below, at, above, 710.0, 1e4]), RTOL,
               "dlog_exprel beyond EXPM1_CAP")


@pytest.mark.parametrize("fn", [log_exprel, dlog_exprel, log_exprel_prime],
                         ids=lambda f: f.__name__)
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_series_switch_is_continuous(fn, sign):
    """At |z| = SERIES_BELOW the series (inside) and the closed form (outside) agree:
    the jump between neighbouring floats is below 1e-13 relative (the closed form
    cancels there, log(−expm1(−z)) − log z ≈ z/2, and keeps ~14 digits)."""
    inside, edge = np.nextafter(sign * SERIES_BELOW, 0.0), sign * SERIES_BELOW
    outside = np.nextafter(edge, sign * np.inf)
    values = fn(np.array([inside, edge, outside]))
    jump = np.max(np.abs(np.diff(values))) / np.abs(values[1])
    assert jump < 1e-13, (
        f"{fn.__name__} jumps by {jump:.2e} (relative) across z = {edge}: {values!r}")


def test_log_exprel_gradient_is_exact_slope_at_edges():
    """pytensor.grad of log exprel is finite at every edge (no NaN from the unused switch
    branch, e.g. the closed form's 0/0 at z = 0) and equals the mpmath slope to 1e-10."""
    import pytensor
    import pytensor.tensor as pt

    z = pt.dvector("z")
    grad = pytensor.function([z], pt.grad(log_exprel(z).sum(), z))(EDGES)
    assert np.all(np.isfinite(grad)), f"non-finite gradient at z = {EDGES[~np.isfinite(grad)]}"
    assert_rel(grad, reference(mp_dlog_exprel, EDGES), RTOL, "d log_exprel/dz", where=EDGES)


@pytest.mark.parametrize("fn", [log_exprel, dlog_exprel, log_exprel_prime],
                         ids=lambda f: f.__name__)
def test_gradient_matches_finite_differences_at_edges(fn):
    """pytensor.grad of each function matches central finite differences to 1e-6 at
    every edge, both signs: both sides of both guards, 0, ±1e-12 … ±1e4."""
    check_grad(lambda z: fn(z), {"z": EDGES}, rtol=1e-6, atol=1e-12, h_rel=1e-5)


def test_exprel_gradient_matches_finite_differences():
    """exprel = exp(log exprel) differentiates correctly where it is finite (|z| ≤ 700)."""
    z = EDGES[np.abs(EDGES) <= 700]
    check_grad(lambda z: exprel(z), {"z": z}, rtol=1e-6, atol=1e-12, h_rel=1e-5)


@pytest.mark.parametrize("fn", [log_exprel, dlog_exprel, log_exprel_prime, exprel],
                         ids=lambda f: f.__name__)
def test_numpy_and_pytensor_agree(fn, input_kind):
    """One implementation: ndarray, TensorConstant and TensorVariable inputs give the same
    values (1e-13 relative) at every edge."""
    z = EDGES[np.abs(EDGES) <= 700]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a PyTensor graph should not warn either
        got = run(lambda z: fn(z), input_kind, {"z": z})
    want = fn(z)
    miss = np.abs(got - want) / np.maximum(np.abs(want), 1.0)
    assert np.all(miss <= 1e-13), (
        f"{fn.__name__} on {input_kind} differs from NumPy by {miss.max():.2e} at "
        f"z = {z[np.argmax(miss)]!r}")


def test_broadcast_batch_equals_loop(input_kind):
    """A 2-D batch gives exactly what the function gives one scalar at a time."""
    z = np.reshape(EDGES[: 6 * (EDGES.size // 6)], (6, -1))
    batched = run(lambda z: log_exprel(z), input_kind, {"z": z})
    looped = np.vectorize(lambda v: float(log_exprel(v)))(z)
    assert batched.shape == z.shape, f"shape {batched.shape} != {z.shape}"
    assert_rel(batched, looped, 1e-13, f"batched vs looped log_exprel ({input_kind})")


# ---------------------------------------------------------------------------
# second and third derivatives (the stick-slip solver's curvature and its gradient)
# ---------------------------------------------------------------------------

_S = CURVATURE_SERIES_BELOW
#: The edges of the curvature functions: 0, the series switch at |z| = 1 from both
#: sides, the range of the Janssen argument, and far beyond ``exp``'s underflow.
CURVATURE_EDGES = np.array(sorted({0.0, *(s * z for s in (1.0, -1.0) for z in (
    1e-300, 1e-12, 1e-3, 0.3, np.nextafter(_S, 0.0), _S, np.nextafter(_S, 2.0),
    _S * (1 + 1e-9), 2.0, 6.0, 30.0, 700.0, 746.0, 1e4))}))


def mp_dlog_exprel_closed(z, order):
    """``dᵏ log exprel/dzᵏ`` (k = 2, 3) in mpmath from the closed forms in ``sinh``,
    ``1/z² − 1/(4 sinh²(z/2))`` and ``cosh(z/2)/(4 sinh³(z/2)) − 2/z³``, evaluated at
    enough digits that their cancellation near 0 costs nothing (0 and ``1/12`` at
    ``z = 0``)."""
    z = mpf(z)
    if z == 0:
        return mp.mpf(1) / 12 if order == 2 else mp.mpf(0)
    with mp.workdps(DPS + 700):  # the 2/z³ terms cancel to z/120: 3·300 digits at 1e-300
        half = z / 2
        if order == 2:
            return 1 / z**2 - 1 / (4 * mp.sinh(half) ** 2)
        return mp.cosh(half) / (4 * mp.sinh(half) ** 3) - 2 / z**3


@pytest.mark.parametrize("order, fn", [(2, d2log_exprel), (3, d3log_exprel)],
                         ids=["d2", "d3"])
@pytest.mark.parametrize("points", [CURVATURE_EDGES, GRID], ids=["edges", "log-grid"])
def test_higher_derivatives_match_mpmath(order, fn, points):
    """d² and d³ log exprel agree with mpmath to 1e-12 relative on both sides of the
    series switch and from 1e-300 to 1e4, both signs (the closed form of d³ loses 2.5
    digits at |z| = 1: 7e-14 measured)."""
    ref = np.array([float(mp_dlog_exprel_closed(z, order)) for z in points])
    assert_rel(fn(points), ref, 1e-12, f"d{order}log_exprel", where=points)


def test_higher_derivatives_are_the_slopes_of_the_lower_ones():
    """d2log_exprel is the derivative of dlog_exprel, d3log_exprel that of d2log_exprel
    (central differences, Richardson, at 1e-6 relative), across the switch at |z| = 1."""
    z = CURVATURE_EDGES[(np.abs(CURVATURE_EDGES) > 1e-3) & (np.abs(CURVATURE_EDGES) < 700)]
    h = 1e-4 * np.maximum(np.abs(z), 1.0)
    for low, high, name in ((dlog_exprel, d2log_exprel, "d2"), (d2log_exprel, d3log_exprel,
                                                                 "d3")):
        fd = (8 * (low(z + h) - low(z - h)) - (low(z + 2 * h) - low(z - 2 * h))) / (12 * h)
        miss = np.abs(high(z) - fd) / np.maximum(np.abs(fd), 1e-6)
        assert np.all(miss < 1e-6), (
            f"{name}log_exprel is not the slope of the lower derivative: off by "
            f"{miss.max():.1e} at z = {z[miss.argmax()]}")


def test_higher_derivatives_at_zero_and_far_out():
    """Exact at 0 (1/12 and 0), and the asymptotes 1/z², −2/z³ far out with no NaN or
    overflow where e^{−|z|} underflows."""
    assert d2log_exprel(0.0) == 1 / 12, d2log_exprel(0.0)
    assert d3log_exprel(0.0) == 0.0, d3log_exprel(0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        far = np.array([-1e6, -800.0, 800.0, 1e6])
        assert_rel(d2log_exprel(far), 1 / far**2, 1e-14, "d2 far out", where=far)
        assert_rel(d3log_exprel(far), -2 / far**3, 1e-14, "d3 far out", where=far)
