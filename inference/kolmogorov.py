"""The two-sided one-sample Kolmogorov–Smirnov distribution, exactly, without ``scipy.stats``.

The adequacy checks (:mod:`.adequacy`) test LOO-PIT values for uniformity with
the KS distance ``D_n = sup |F_n(u) − u|``. ``scipy.stats.kstest`` gives its
p-value, but importing ``scipy.stats`` costs 0.5–0.7 s (its distributions'
docstrings are templated at import; cProfile of ``janssen fit
data/stickslip.csv``: 1.4 s of a 10 s profile), more than any check itself, and
nothing else a fit runs imports it. The other checks need ``scipy.special``'s
normal, χ² and F tails only; this module gives the KS tail.

Method
    Marsaglia, Tsang & Wang (2003), "Evaluating Kolmogorov's distribution",
    J. Stat. Softw. 8(18): ``P(D_n < d) = n!/nⁿ · (Hⁿ)_{kk}`` with ``k = ⌊n d⌋ + 1``
    and ``H`` the ``(2k−1)²`` matrix of their eq. (2), raised to the ``n``-th power by
    squaring with the exponent kept apart (no overflow). Exact to rounding: the
    p-value ``1 − P(D_n < d)`` is good to ~1e-13 absolute (so to ~1e-10 relative
    where p ≥ 1e-3, the range a check decides on), which is what the same formula
    in 50-digit arithmetic and ``scipy.stats.kstwo.sf`` (exact up to n = 140) give
    (``tests/inference/test_kolmogorov.py``); above n = 140 SciPy approximates, to ~1e-6.
    Beyond :data:`MAX_MATRIX` rows (``n d > 200``: n above several hundred with a
    large distance) the limiting Kolmogorov law with Stephens' (1970) finite-n
    correction, ``K((√n + 0.12 + 0.11/√n) d)``, accurate to ~1e-3 relative in p,
    far finer than any decision taken on it.
"""

import math

import numpy as np

__all__ = ["MAX_MATRIX", "ks_two_sided_sf", "ks_uniform"]

#: Largest matrix order ``2⌊n d⌋ + 1`` of the exact method (cost ∝ order³ log n).
MAX_MATRIX = 401

_SCALE = 1e140  # rescaling step of the matrix power (as the paper's C code)


def _matrix(n: int, d: float):
    k = int(math.floor(n * d)) + 1
    m = 2 * k - 1
    h = k - n * d
    i, j = np.indices((m, m))
    diff = i - j + 1
    H = (diff >= 0).astype(float)
    H[:, 0] -= h ** np.arange(1, m + 1)
    H[m - 1, :] -= h ** np.arange(m, 0, -1)
    if 2 * h - 1 > 0:
        H[m - 1, 0] += (2 * h - 1) ** m
    # 1/g! as exp(−ln g!): beyond 170! it underflows to 0, as the entry does
    inverse_factorial = np.exp(-np.array([math.lgamma(g + 1) for g in range(m + 1)]))
    H = np.where(diff > 0, H * inverse_factorial[np.clip(diff, 0, m)], H)
    return H, k


def _rescaled(M, e):
    """``(M, e)`` of the same ``M · 10^e``, with ``M`` brought back below 1e140."""
    return (M / _SCALE, e + 140) if np.abs(M).max() > _SCALE else (M, e)


def _power(H, n: int):
    """``Hⁿ`` as ``(M, e)`` with ``Hⁿ = M · 10^e`` (squaring, rescaled by 1e140)."""
    result, e_result = None, 0
    base, e_base = H, 0
    while n:
        if n & 1:
            if result is None:
                result, e_result = base.copy(), e_base
            else:
                result, e_result = _rescaled(result @ base, e_result + e_base)
        n >>= 1
        if n:
            base, e_base = _rescaled(base @ base, 2 * e_base)
    return result, e_result


def _cdf_exact(n: int, d: float) -> float:
    H, k = _matrix(n, d)
    Q, e = _power(H, n)
    s = Q[k - 1, k - 1]
    for i in range(1, n + 1):  # · n!/nⁿ, kept in range
        s = s * i / n
        if s < 1e-140:
            s, e = s * _SCALE, e - 140
    return float(s * 10.0 ** e)


def ks_two_sided_sf(d: float, n: int) -> float:
    """``P(D_n ≥ d)``: the p-value of a two-sided KS distance ``d`` from ``n`` points.

    Parameters
    ----------
    d : float
        The KS distance, in [0, 1].
    n : int
        Number of points (≥ 1).

    Returns
    -------
    float
        In [0, 1]: 1 for ``d ≤ 1/(2n)`` (every sample is that far), 0 for ``d ≥ 1``.
    """
    n = int(n)
    if n < 1:
        raise ValueError(f"n must be at least 1, got {n}")
    if not np.isfinite(d):
        raise ValueError(f"d must be finite, got {d}")
    if d <= 0.5 / n:
        return 1.0
    if d >= 1.0:
        return 0.0
    if 2 * math.floor(n * d) + 1 > MAX_MATRIX:
        # local: scipy.special is light (scipy.stats is what this module avoids)
        from scipy.special import kolmogorov

        rn = math.sqrt(n)
        return float(kolmogorov((rn + 0.12 + 0.11 / rn) * d))
    return float(min(1.0, max(0.0, 1.0 - _cdf_exact(n, d))))


def ks_uniform(u) -> tuple:
    """``(D, p)``: the KS distance of ``u`` from U(0, 1) and its two-sided p-value
    (what ``scipy.stats.kstest(u, "uniform")`` gives)."""
    x = np.sort(np.asarray(u, float))
    n = x.size
    if n == 0:
        raise ValueError("no points to test")
    ranks = np.arange(1, n + 1)
    d = float(max(np.max(ranks / n - x), np.max(x - (ranks - 1) / n)))
    return d, ks_two_sided_sf(d, n)
