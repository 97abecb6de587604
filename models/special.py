"""Stable special functions for the Janssen force: log exprel and its slope.

``exprel(z) = (eᶻ − 1)/z`` with ``exprel(0) = 1`` is the Janssen profile
(DESIGN.md §2). Likelihoods work on ``log exprel``, which must stay finite,
with finite gradients, from ``z = 0`` exactly to ``|z| = 10⁴`` for both
signs: the naive ``log(expm1(z)/z)`` overflows for ``z > 709``, is 0/0 at
``z = 0`` and loses digits near 0. Each function here is one implementation
that runs on NumPy arrays and PyTensor tensors (see :mod:`.backend`).

Guards (each named, each tested at the edge it protects):

``SERIES_BELOW``
    Below this ``|z|`` a Taylor series replaces the closed form, which
    cancels near 0. Both branches are evaluated (``where``/``switch``), so the
    closed form is fed ``z = 1`` where the series is used: no 0/0 and no NaN
    leaking into a gradient through the unused branch.
``EXPM1_CAP``
    ``1/expm1(z)`` is evaluated at ``min(z, 300)``: the value is 5e-131 there,
    invisible beside ``1 − 1/z``, and the cap keeps ``expm1`` and its square from
    overflowing. The square matters: the gradient of ``1/expm1(y)`` is
    ``−eʸ/expm1(y)²``, whose denominator overflows beyond ``y ≈ 355``; a finite
    over an infinite value is 0, but PyTensor's rewrites (``local_mul_switch_sink``)
    rearranged it into ``inf·0`` = NaN inside the column stick-slip Jacobian at
    ``K·βs = 19`` (a NaN gradient of the model's log density under FAST_RUN, finite
    without rewrites). A cap of 700 only kept ``expm1`` itself finite.
``CURVATURE_SERIES_BELOW``
    The second and third derivatives (:func:`d2log_exprel`, :func:`d3log_exprel`,
    which the stick-slip solver's gradients need) cancel far worse near 0 (``2/z³``
    against ``2/z³ − z/120``), so their Bernoulli series is used up to ``|z| = 1``,
    where the closed forms lose at most 2.5 digits.
"""

from fractions import Fraction
from math import factorial

from .backend import namespace

__all__ = ["log_exprel", "exprel", "dlog_exprel", "log_exprel_prime", "log_exprel_formula",
           "dlog_exprel_formula", "d2log_exprel", "d3log_exprel", "d2log_exprel_formula",
           "d3log_exprel_formula", "SERIES_BELOW", "EXPM1_CAP", "CURVATURE_SERIES_BELOW"]

#: |z| below which Taylor series are used (truncation error < 1e-15 there).
SERIES_BELOW = 0.05
#: Argument cap for ``1/expm1(z)``, which is below 1e-304 (≈ 0) beyond it.
EXPM1_CAP = 300.0


def log_exprel_formula(z, where, absolute, maximum, log, expm1):
    """The one formula of ``log exprel``, written against the elementwise functions it uses.

    :func:`log_exprel` passes NumPy's or PyTensor's functions; the stick-time
    loops of :mod:`.stick_loops` pass scalar ones and compile this same
    function with Numba (no second copy of the series or the guards).
    """
    small = absolute(z) < SERIES_BELOW
    z2 = z * z
    series = z / 2 + z2 / 24 * (1 - z2 / 120 * (1 - z2 / 63))
    zc = where(small, 1.0, z)  # guard: keep the closed form away from 0/0
    a = absolute(zc)
    closed = maximum(zc, 0.0) + log(-expm1(-a)) - log(a)
    return where(small, series, closed)


def log_exprel(z):
    """Natural log of ``exprel(z) = (eᶻ − 1)/z``, stable for all real ``z``.

    Uses ``log exprel(z) = max(z, 0) + log((1 − e^{−|z|})/|z|)``, exact for
    both signs and free of overflow, and near 0 the series of
    ``z/2 + log(sinh(z/2)/(z/2))``.

    Parameters
    ----------
    z : array_like or TensorVariable
        Argument ``ε·x`` of the Janssen profile (dimensionless).

    Returns
    -------
    same type as ``z``
        ``log exprel(z)``; 0 at ``z = 0``, ``≈ z − log z`` for large ``z``,
        ``≈ −log|z|`` for large negative ``z``.
    """
    xp = namespace(z)
    return log_exprel_formula(xp.asarray(z), xp.where, xp.abs, xp.maximum, xp.log, xp.expm1)


def exprel(z):
    """``exprel(z) = (eᶻ − 1)/z``, ``exprel(0) = 1`` (overflows only when the value does)."""
    xp = namespace(z)
    return xp.exp(log_exprel(z))


def dlog_exprel_formula(z, where, absolute, minimum, expm1):
    """The one formula of ``d log exprel/dz`` (see :func:`log_exprel_formula`)."""
    small = absolute(z) < SERIES_BELOW
    z2 = z * z
    series = 0.5 + z / 12 * (1 - z2 / 60 * (1 - z2 / 42))
    zc = where(small, 1.0, z)
    # Guard: 1/expm1(z) < 5e-131 beyond EXPM1_CAP; capping keeps expm1(z)² finite.
    closed = 1 + 1 / expm1(minimum(zc, EXPM1_CAP)) - 1 / zc
    return where(small, series, closed)


def dlog_exprel(z):
    """Derivative ``d log exprel(z) / dz = 1 + 1/expm1(z) − 1/z`` (positive).

    Equal to ``½ + ½·coth(z/2) − 1/z``; ``½ + z/12 − z³/720 + z⁵/30240``
    near 0; tends to 1 for large ``z`` and to ``−1/z`` for large negative
    ``z``.
    """
    xp = namespace(z)
    return dlog_exprel_formula(xp.asarray(z), xp.where, xp.abs, xp.minimum, xp.expm1)


def log_exprel_prime(z):
    """Natural log of ``exprel'(z) = (eᶻ(z − 1) + 1)/z²`` (always positive)."""
    xp = namespace(z)
    return log_exprel(z) + xp.log(dlog_exprel(z))


#: |z| below which the Bernoulli series gives ``d²`` and ``d³ log exprel`` (see the
#: module docstring); its terms fall by ``z²/4π²`` ≤ 1/39 each.
CURVATURE_SERIES_BELOW = 1.0

#: Bernoulli numbers B₂ … B₂₄ (exact): ``log exprel(z) = z/2 + Σₙ B₂ₙ z²ⁿ/(2n (2n)!)``
#: (Abramowitz & Stegun 23.1.1 with ``log((eᶻ − 1)/z)``), convergent for ``|z| < 2π``.
_BERNOULLI_EVEN = (Fraction(1, 6), Fraction(-1, 30), Fraction(1, 42), Fraction(-1, 30),
                   Fraction(5, 66), Fraction(-691, 2730), Fraction(7, 6),
                   Fraction(-3617, 510), Fraction(43867, 798), Fraction(-174611, 330),
                   Fraction(854513, 138), Fraction(-236364091, 2730))
_C = [b / factorial(2 * n) for n, b in enumerate(_BERNOULLI_EVEN, start=1)]
#: Horner coefficients in ``z²``, highest power first: ``d² log exprel = Σₘ (2m + 1)
#: c₍ₘ₊₁₎ z²ᵐ`` and ``d³ log exprel = z Σₘ (2m + 3)(2m + 2) c₍ₘ₊₂₎ z²ᵐ``, ``cₙ = B₂ₙ/(2n)!``;
#: 12 and 11 terms leave a truncation below 1e-17 relative at ``|z| = 1``.
D2_SERIES = tuple(float((2 * m + 1) * _C[m]) for m in range(len(_C)))[::-1]
D3_SERIES = tuple(float((2 * m + 3) * (2 * m + 2) * _C[m + 1]) for m in range(len(_C) - 1))[::-1]


def d2log_exprel_formula(z, where, absolute, exp, expm1):
    """The one formula of ``d² log exprel/dz² = 1/z² − e^{−|z|}/(1 − e^{−|z|})²``
    (see :func:`log_exprel_formula` for the argument convention)."""
    small = absolute(z) < CURVATURE_SERIES_BELOW
    z2 = z * z
    series = 0.0 * z
    for c in D2_SERIES:
        series = series * z2 + c
    zc = where(small, 1.0, z)  # guard: the closed form only away from 0
    a = absolute(zc)
    one_minus_w = -expm1(-a)
    closed = 1.0 / (zc * zc) - exp(-a) / (one_minus_w * one_minus_w)
    return where(small, series, closed)


def d3log_exprel_formula(z, where, absolute, exp, expm1):
    """The one formula of ``d³ log exprel/dz³ = sign(z) w(1 + w)/(1 − w)³ − 2/z³``,
    ``w = e^{−|z|}`` (see :func:`log_exprel_formula`)."""
    small = absolute(z) < CURVATURE_SERIES_BELOW
    z2 = z * z
    series = 0.0 * z
    for c in D3_SERIES:
        series = series * z2 + c
    zc = where(small, 1.0, z)
    a = absolute(zc)
    w = exp(-a)
    one_minus_w = -expm1(-a)
    closed = (zc / a) * w * (1.0 + w) / (one_minus_w * one_minus_w * one_minus_w) - 2.0 / (
        zc * zc * zc)
    return where(small, series * z, closed)


def d2log_exprel(z):
    """``d² log exprel(z)/dz²`` (= ``d dlog_exprel/dz``), stable for all real ``z``.

    ``1/12`` at 0, even in ``z``, falls as ``1/z²`` for large ``|z|``. Used by the
    stick-slip solver for the curvature of ``g`` at its maximum and its gradient
    (:mod:`.stick_loops`).
    """
    xp = namespace(z)
    return d2log_exprel_formula(xp.asarray(z), xp.where, xp.abs, xp.exp, xp.expm1)


def d3log_exprel(z):
    """``d³ log exprel(z)/dz³``, stable for all real ``z``; odd, ``≈ −z/120`` near 0,
    ``≈ −2/z³`` for large ``|z|``."""
    xp = namespace(z)
    return d3log_exprel_formula(xp.asarray(z), xp.where, xp.abs, xp.exp, xp.expm1)
