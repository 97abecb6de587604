"""The exact two-sided KS distribution (inference/kolmogorov.py), against references.

References: the same Marsaglia–Tsang–Wang formula evaluated in 50-digit mpmath
(rounding of the float version), ``scipy.stats.kstwo.sf`` where SciPy is exact
(n ≤ 140; above it SciPy approximates, to ~1e-6), the closed form for one point
(``P(D₁ ≥ d) = 2(1 − d)`` on [1/2, 1]), and ``scipy.stats.kstest`` for the
statistic of a sample. Edges: the smallest possible distance 1/(2n), d = 1,
either side of the switch to the limiting law, and bad input.
"""

import math

import mpmath as mp
import numpy as np
import pytest
from janssen.inference.kolmogorov import MAX_MATRIX, ks_two_sided_sf, ks_uniform
from scipy.stats import kstest, kstwo


def _mp_sf(n, d, dps=50):
    """1 − n!/nⁿ (Hⁿ)_kk in ``dps`` digits (Marsaglia, Tsang & Wang 2003, eq. 2)."""
    with mp.workdps(dps):
        d = mp.mpf(d)
        k = int(mp.floor(n * d)) + 1
        m = 2 * k - 1
        h = k - n * d
        H = mp.matrix(m, m)
        for i in range(m):
            for j in range(m):
                H[i, j] = 1 if i - j + 1 >= 0 else 0
        for i in range(m):
            H[i, 0] -= h ** (i + 1)
            H[m - 1, i] -= h ** (m - i)
        if 2 * h - 1 > 0:
            H[m - 1, 0] += (2 * h - 1) ** m
        for i in range(m):
            for j in range(m):
                if i - j + 1 > 0:
                    H[i, j] /= mp.factorial(i - j + 1)
        return 1 - (H ** n)[k - 1, k - 1] * mp.factorial(n) / mp.mpf(n) ** n


@pytest.mark.parametrize("n, d", [(2, 0.3), (5, 0.41), (22, 0.2), (100, 0.15), (141, 0.1),
                                  (200, 0.0759), (300, 0.08), (1000, 0.03)])
def test_equals_the_formula_in_50_digits(n, d):
    """To 1e-12 absolute (p is 1 − a CDF near 1: the tail's relative accuracy is
    1e-12/p) and 1e-10 relative (here p ≥ 5e-5)."""
    want = float(_mp_sf(n, d))
    got = ks_two_sided_sf(d, n)
    assert got == pytest.approx(want, rel=1e-10, abs=1e-12), (
        f"n {n}, d {d}: {got!r} against {want!r} (rel {abs(got - want) / want:.1e})")


def test_equals_scipy_where_scipy_is_exact():
    """Relative 1e-10 where p ≥ 1e-3 (what a check decides on), absolute 1e-12 below."""
    worst = (0.0, None)
    for n in (1, 2, 3, 7, 22, 60, 140):
        for d in np.linspace(0.5 / n + 1e-9, 0.999, 41):
            want, got = kstwo.sf(d, n), ks_two_sided_sf(d, n)
            miss = abs(got - want) / want if want >= 1e-3 else abs(got - want) / 1e-2
            worst = max(worst, (miss, (n, float(d), got, want)), key=lambda w: w[0])
    assert worst[0] < 1e-10, f"largest scaled difference {worst[0]:.1e} at (n, d, p, scipy) = " \
                             f"{worst[1]}"


@pytest.mark.parametrize("d", [0.5, 0.5 + 1e-12, 0.6, 0.99, 1 - 1e-12])
def test_one_point_is_the_closed_form(d):
    """D₁ = max(u, 1 − u) for u ~ U(0, 1): P(D₁ ≥ d) = 2(1 − d)."""
    assert ks_two_sided_sf(d, 1) == pytest.approx(2 * (1 - d), rel=1e-12, abs=1e-15)


@pytest.mark.parametrize("n", [1, 5, 300, 10_000])
def test_edges_of_the_distance(n):
    smallest = 0.5 / n  # every sample of n points is at least this far from U(0, 1)
    assert ks_two_sided_sf(smallest, n) == 1.0 and ks_two_sided_sf(0.0, n) == 1.0
    assert ks_two_sided_sf(1.0, n) == 0.0 and ks_two_sided_sf(1.5, n) == 0.0
    p = ks_two_sided_sf(smallest * (1 + 1e-9), n)
    assert 0.999 < p <= 1.0, f"n {n}: just above 1/(2n), p = {p}"


def test_the_limiting_law_takes_over_smoothly():
    """Either side of the largest exact matrix the two methods agree to 1e-3 (n = 1000:
    the switch is at d = 0.2, where p ≈ 1e-35; n = 3000 at d ≈ 0.067, p ≈ 2e-12)."""
    for n in (1000, 3000):
        edge = ((MAX_MATRIX - 1) // 2) / n
        below = ks_two_sided_sf(edge * (1 - 1e-9), n)   # exact
        above = ks_two_sided_sf(edge * (1 + 1e-6), n)   # limiting law
        assert above == pytest.approx(below, rel=1e-3), f"n {n}: {below} | {above}"
    # and a moderate p in the limiting law: scipy (itself approximate there) to 1e-3
    n, d = 40_000, 0.0065
    assert ks_two_sided_sf(d, n) == pytest.approx(kstwo.sf(d, n), rel=1e-3)


@pytest.mark.parametrize("n", [3, 40, 139, 800])
def test_a_samples_distance_and_p_value_are_kstests(n):
    u = np.random.default_rng(n).uniform(size=n)
    d, p = ks_uniform(u)
    ref = kstest(u, "uniform")
    assert d == pytest.approx(ref.statistic, abs=1e-15), (d, ref.statistic)
    # scipy is exact up to n = 140, within ~1e-6 beyond
    assert p == pytest.approx(ref.pvalue, rel=1e-10 if n <= 140 else 1e-5), (p, ref.pvalue)


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="at least 1"):
        ks_two_sided_sf(0.3, 0)
    with pytest.raises(ValueError, match="finite"):
        ks_two_sided_sf(math.nan, 10)
    with pytest.raises(ValueError, match="no points"):
        ks_uniform([])
