"""Bulk ESS and rank-normalised split R-hat of MCMC draws, in NumPy.

The summary of every fit needs these two numbers per parameter. ArviZ 1
computes them in ``arviz_stats``, whose package import pulls in its LOO
machinery (``arviz_stats.loo`` → ``xarray_einstats.stats``): measured with
``python -X importtime``, ~1.1 s of a loaded two-core machine's ~1.1 s for
``import arviz_stats``, more than the sampling of a default fit. This module
is the same estimators on plain arrays, and ``tests/inference/test_convergence.py``
checks them against ``arviz_stats`` on the same draws (to 1e-10).

Both follow Vehtari, Gelman, Simpson, Carpenter & Bürkner, "Rank-normalization,
folding, and localization: an improved R-hat for assessing convergence of
MCMC", Bayesian Analysis 16 (2021) 667, arXiv:1903.08008:

- split chains (each chain's first and last halves as two chains, §4.1);
- rank normalisation ``z = Φ⁻¹((r − 3/8) / (S − 3/4 + 1))`` (Blom 1958,
  their eq. 14), ranks averaged over ties;
- R-hat: ``max(R̂(z), R̂(z_folded))`` with ``R̂ = √((W(N−1)/N + B/N) / W)``
  (their eqs. 3–4) and the folded draws ``|θ − median θ|`` (§4.2);
- bulk ESS: ``S / τ̂`` of the rank-normalised split chains, ``τ̂`` from the
  autocorrelations combined over chains (their eq. 10) truncated by Geyer's
  initial positive and monotone sequences (Geyer 1992), with the floor
  ``τ̂ ≥ 1/log10(S)`` that ArviZ applies;
- tail ESS (:func:`ess_tail`, for the calibration's choice of thinning): the
  ESS of the indicators of the 5 % and 95 % quantiles (§4.3).
"""

import numpy as np

__all__ = ["MIN_DRAWS", "split_chains", "average_ranks", "rank_normalise", "r_hat", "ess_bulk",
           "ess_tail", "e_bfmi"]

#: Fewest draws per chain for which either estimator is defined (ArviZ's rule).
MIN_DRAWS = 4


def split_chains(draws):
    """``(chains, n)`` draws → ``(2·chains, ⌊n/2⌋)``: each chain's halves as chains.

    An odd draw count drops the middle draw (ArviZ keeps the first and last
    ``⌊n/2⌋``).
    """
    a = np.atleast_2d(np.asarray(draws, float))
    half = a.shape[1] // 2
    return np.vstack((a[:, :half], a[:, a.shape[1] - half:]))


def average_ranks(values):
    """Ranks 1…n of the flattened ``values``, ties given their average rank.

    ``scipy.stats.rankdata(values, method="average")`` (the ranks ArviZ uses) by the
    same algorithm, in NumPy: importing ``scipy.stats`` costs 0.4–1.1 s of a fit
    here, for this function alone.
    """
    a = np.ravel(np.asarray(values, float))
    order = np.argsort(a, kind="mergesort")
    inverse = np.empty(a.size, dtype=np.intp)
    inverse[order] = np.arange(a.size)
    ordered = a[order]
    first = np.r_[True, ordered[1:] != ordered[:-1]]  # each run of equal values starts
    dense = np.cumsum(first)[inverse]
    starts = np.r_[np.flatnonzero(first), a.size]
    return 0.5 * (starts[dense] + starts[dense - 1] + 1)


def rank_normalise(draws):
    """Normal scores of the pooled ranks (Blom's offset 3/8), same shape as ``draws``."""
    # scipy.special once draws exist (not at import: janssen check imports .summary)
    from scipy.special import ndtri

    a = np.asarray(draws, float)
    ranks = average_ranks(a).reshape(a.shape)
    return ndtri((ranks - 0.375) / (a.size + 0.25))


def _plain_r_hat(a):
    """Gelman–Rubin R-hat of ``(chains, n)`` draws (Vehtari et al. 2021, eqs. 3–4)."""
    n = a.shape[1]
    between = n * np.var(a.mean(axis=1), ddof=1)
    within = np.mean(np.var(a, axis=1, ddof=1))
    with np.errstate(invalid="ignore", divide="ignore"):  # constant draws: NaN, as ArviZ
        return float(np.sqrt((between / within + n - 1) / n))


def _valid(a, min_chains):
    return (a.ndim == 2 and a.shape[0] >= min_chains and a.shape[1] >= MIN_DRAWS
            and np.all(np.isfinite(a)))


def r_hat(draws) -> float:
    """Rank-normalised split R-hat: the larger of the bulk and the folded (tail) R-hat.

    Parameters
    ----------
    draws : (chains, n) array
        At least 2 chains of :data:`MIN_DRAWS` draws.

    Returns
    -------
    float
        NaN for fewer chains or draws, or non-finite draws.
    """
    a = np.asarray(draws, float)
    if not _valid(a, 2):
        return float("nan")
    split = split_chains(a)
    bulk = _plain_r_hat(rank_normalise(split))
    tail = _plain_r_hat(rank_normalise(np.abs(split - np.median(split))))
    return max(bulk, tail)


def _autocovariance(a):
    """Biased autocovariance of each row at every lag, by FFT (zero-padded to ≥ 2n)."""
    # scipy.fft (+0.5 s over NumPy) once draws exist: janssen check imports .summary
    from scipy.fft import irfft, next_fast_len, rfft

    n = a.shape[1]
    m = next_fast_len(2 * n)
    centred = a - a.mean(axis=1, keepdims=True)
    f = rfft(centred, n=m, axis=1)
    return irfft(f * np.conjugate(f), n=m, axis=1)[:, :n] / n


def _ess(a):
    """ESS of ``(chains, n)`` draws: ``S/τ̂`` with Geyer's truncation (Vehtari eq. 10)."""
    chains, n = a.shape
    if np.ptp(a) < np.finfo(float).resolution:  # constant draws: every draw counts
        return float(a.size)
    acov = _autocovariance(a)
    mean_var = np.mean(acov[:, 0]) * n / (n - 1.0)
    var_plus = mean_var * (n - 1.0) / n
    if chains > 1:
        var_plus += np.var(a.mean(axis=1), ddof=1)
    rho = np.zeros(n)
    rho[0] = even = 1.0
    rho[1] = odd = 1.0 - (mean_var - np.mean(acov[:, 1])) / var_plus
    # Geyer's initial positive sequence: sums of adjacent pairs while they are positive.
    t = 1
    while t < n - 3 and even + odd > 0.0:
        even = 1.0 - (mean_var - np.mean(acov[:, t + 1])) / var_plus
        odd = 1.0 - (mean_var - np.mean(acov[:, t + 2])) / var_plus
        if even + odd >= 0:
            rho[t + 1], rho[t + 2] = even, odd
        t += 2
    max_t = t - 2
    if even > 0:
        rho[max_t + 1] = even
    # Geyer's initial monotone sequence: the pair sums may not increase.
    t = 1
    while t <= max_t - 2:
        if rho[t + 1] + rho[t + 2] > rho[t - 1] + rho[t]:
            rho[t + 1] = rho[t + 2] = (rho[t - 1] + rho[t]) / 2.0
        t += 2
    tau = -1.0 + 2.0 * np.sum(rho[:max_t + 1]) + np.sum(rho[max_t + 1:max_t + 2])
    tau = max(tau, 1.0 / np.log10(a.size))  # ArviZ's floor: ESS ≤ S·log10(S)
    return float("nan") if np.isnan(rho).any() else float(a.size / tau)


def _chains(draws):
    """``draws`` as a (chains, n) float array (one chain if 1-d), or None where an ESS
    is undefined (too few or non-finite draws)."""
    a = np.asarray(draws, float)
    if a.ndim == 1:
        a = a[None, :]
    return a if _valid(a, 1) else None


def ess_bulk(draws) -> float:
    """Bulk effective sample size: the ESS of the rank-normalised split chains.

    Parameters
    ----------
    draws : (chains, n) array
        One chain or more, of at least :data:`MIN_DRAWS` draws.

    Returns
    -------
    float
        NaN for too few draws or non-finite draws.
    """
    a = _chains(draws)
    return float("nan") if a is None else _ess(rank_normalise(split_chains(a)))


def ess_tail(draws, prob=0.05) -> float:
    """Tail effective sample size: the smaller ESS of the indicators θ ≤ q(prob) and
    θ ≤ q(1 − prob) of the split chains (Vehtari et al. 2021, §4.3; ArviZ's
    ``method="tail"``, quantiles by linear interpolation).

    Parameters
    ----------
    draws : (chains, n) array
    prob : float
        The lower tail probability (5 %: the 5 % and 95 % quantiles).

    Returns
    -------
    float
        NaN for too few draws or non-finite draws.
    """
    a = _chains(draws)
    if a is None:
        return float("nan")
    low, high = np.quantile(a, sorted((prob, 1.0 - prob)))
    return min(_ess(split_chains((a <= q).astype(float))) for q in (low, high))


def e_bfmi(energy):
    """The energy Bayesian fraction of missing information of each chain.

    ``E-BFMI = mean((E_n − E_{n−1})²) / var(E)`` (sample variance, ddof 1) of the
    Hamiltonian energies ``E`` of a chain's transitions (Betancourt, "Diagnosing
    suboptimal cotangent disintegrations in Hamiltonian Monte Carlo",
    arXiv:1604.00695, eq. 9, as ``arviz_stats.bfmi`` computes it; checked against it
    in ``tests/inference/test_convergence.py``). Below 0.3 the momentum resampling
    moves the energy too little for the chain to explore its energy levels.

    Parameters
    ----------
    energy : array_like (chains, draws)

    Returns
    -------
    ndarray (chains,)
    """
    e = np.atleast_2d(np.asarray(energy, float))
    return np.square(np.diff(e, axis=1)).mean(axis=1) / np.var(e, axis=1, ddof=1)
