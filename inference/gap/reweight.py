"""Sensitivity settings by Pareto-smoothed importance reweighting of the base draws.

A sensitivity setting changes a prior and nothing else: the prior sd of K
(K_dyn) or κ times a factor, or K_moves's K(V) anchor (a prior placed at
another velocity; :mod:`.invariance`: the likelihood of a draw is
unchanged). The posterior under the setting is then the base posterior
times the ratio of the priors, so its draws are the base draws with log
weights

    log w_s = log π'(θ_s) − log π(θ_s)

(a prior width: the ``prior_scaling_<name>`` Potential of the compiled
graph at the factor, :func:`.compiled.prior_scaling_terms`; an anchor:
:func:`.invariance.anchor_log_weights`). With the weights Pareto-smoothed
(PSIS, Vehtari et al. 2024) the setting costs no sampling:

- the posterior summaries (delta_b, κ, the one-wall-law K(V)) are those of
  the base draws resampled by the smoothed weights (systematic resampling,
  :func:`reweighted_fit`);
- its LOO is PSIS-LOO of the reweighted posterior on the *base* draws (never
  on the resampled ones, whose repeats have no Pareto tail): observation i
  gets the importance ratios w_s / p(y_i | θ_s), smoothed, and
  elpd_i = log Σ_s w̃_is p(y_i | θ_s) (:func:`reweighted_loo`).

Reliability is PSIS's own: the k̂ of the weights says whether the base draws
cover the setting's posterior (k̂ ≤ ``good_k`` = min(1 − 1/log10 S, 0.7)),
and the k̂ of each LOO row under them whether its IS-LOO is reliable. Rows
that the base LOO corrected by moment matching keep that correction (a
first-order carry-over, :func:`reweighted_loo`); where the weights' k̂ or a
row the base did not correct is above ``good_k`` the caller refits instead
(:func:`.sensitivity.run_sensitivity`). On the bundled files the factors 3
and 1/3 on K's and κ's prior sd and the two anchors give weights' k̂ from −1.6
to 0.2 (median of the ten −0.07): no refit.

``arviz_stats.loo_approximate_posterior(tree, log_p, log_q)`` computes the same
reweighted PSIS-LOO (ratios ``exp(log_p − log_q) / p(y_i | θ_s)``, smoothed) but
is not used: in arviz_stats 1.3 it smooths with r_eff = 1 whatever the chains'
autocorrelation (the tail length 3·sqrt(S/r_eff) then differs from the base LOO's),
and it raises on a tail it cannot fit, where :func:`.loo.psis_log_weights` gives
raw weights and k̂ = +inf; nor does it carry the base's moment-matching
corrections. Both smoothing steps here are arviz_stats' ``psislw``.
"""

import dataclasses

import arviz as az
import numpy as np
import xarray as xr
from arviz_base import from_dict
from scipy.special import logsumexp

from ..summary import summarize
from .compiled import SAMPLE_DIMS
from .loo import joint_log_likelihood, psis_log_weights, quiet_psis, relative_efficiency

__all__ = ["smoothed_log_weights", "reweighted_fit", "reweighted_loo", "good_k"]


def good_k(n_draws) -> float:
    """PSIS's threshold min(1 − 1/log10 S, 0.7) for S draws (Vehtari et al. 2024)."""
    return float(min(1.0 - 1.0 / np.log10(n_draws), 0.7))


def smoothed_log_weights(log_w, r_eff=1.0):
    """Pareto-smoothed, normalised log weights of draws with raw log weights ``log_w``.

    Returns ``(log_weights (S,), k̂)``; constant ``log_w`` (the setting
    changes no sampled parameter's prior) gives uniform weights and k̂ = −inf,
    a tail that cannot be fitted k̂ = +inf (:func:`.loo.psis_log_weights`).
    """
    log_w = np.asarray(log_w, float).reshape(-1)
    if np.ptp(log_w) == 0:
        return np.full(log_w.size, -np.log(log_w.size)), -np.inf
    # psis_log_weights smooths the ratios 1/p = exp(−ll): "ll" = −log w.
    tree = from_dict({"posterior": {"w": log_w.reshape(1, -1)},
                      "log_likelihood": {"joint": -log_w.reshape(1, -1, 1)}},
                     dims={"joint": ["observation"]})
    with quiet_psis():  # k̂ is returned, and the caller refits where it is high
        lw, k, _ = psis_log_weights(tree, r_eff=r_eff)
    return np.asarray(lw.values, float).reshape(-1), float(np.asarray(k.values)[0])


def _systematic_indices(log_weights, n, rng):
    """``n`` draw indices by systematic resampling of the normalised weights."""
    w = np.exp(log_weights - np.max(log_weights))
    cdf = np.cumsum(w / w.sum())
    cdf[-1] = 1.0
    return np.searchsorted(cdf, (rng.random() + np.arange(n)) / n)


def reweighted_fit(fit, log_weights, *, seed, settings):
    """``fit`` with its posterior resampled by ``log_weights`` (normalised, per draw).

    The posterior keeps its (chain, draw) shape, each chain resampled from
    all draws (the summaries read means and quantiles; their ESS and R-hat
    are not those of a sample and are not used). ``log_likelihood`` and
    ``sample_stats`` are left out: its LOO is :func:`reweighted_loo` of the
    base fit. ``settings`` goes into ``timing["settings"]`` (the factors and
    anchor the draws now stand for).
    """
    post = fit.tree["posterior"].to_dataset().transpose(*SAMPLE_DIMS, ...)
    chains, draws = post.sizes["chain"], post.sizes["draw"]
    idx = _systematic_indices(log_weights, chains * draws, np.random.default_rng(seed))
    idx = np.random.default_rng([seed, 1]).permutation(idx)  # no order across chains
    data = {name: np.asarray(post[name].values).reshape(chains * draws, *post[name].shape[2:])
            [idx].reshape(post[name].shape) for name in post.data_vars}
    resampled = xr.Dataset({name: (post[name].dims, v) for name, v in data.items()},
                           coords=post.coords)
    tree = xr.DataTree.from_dict({"posterior": resampled})
    timing = {**fit.timing, "settings": {**fit.timing.get("settings", {}), **settings}}
    return dataclasses.replace(fit, tree=tree, timing=timing,
                               summary=summarize(tree, fit.spec.parameters,
                                                 ci_prob=fit.ci_prob))


def reweighted_loo(fit, log_w, *, base=None):
    """PSIS-LOO of ``fit``'s posterior reweighted by raw log weights ``log_w`` (S,).

    Parameters
    ----------
    fit : FitResult
        The base fit (its draws and log-likelihood).
    log_w : array_like, shape (S,)
    base : ELPDData, optional
        The base fit's own LOO (:func:`.loo.joint_loo`). Rows it corrected by
        moment matching (PSIS k̂ above ``good_k`` on the base draws) keep that
        correction: elpd_i = elpd_i^PSIS(reweighted) + (elpd_i^MM(base) −
        elpd_i^PSIS(base)), a first-order carry-over that holds while the
        weights' k̂ is small (the setting's posterior near the base's); their
        k̂ is the base's after moment matching.

    Returns
    -------
    elpd : ELPDData
    info : dict
        As :func:`.loo.joint_loo`'s (``moment_matched`` 0; ``p_loo`` from
        the reweighted lppd), with ``carried`` the rows that kept the base's
        correction and ``new_high_k`` the rows above ``good_k`` that the base
        did not correct (a refit's moment matching would be needed there).
    """
    tree = joint_log_likelihood(fit.tree)
    ll = tree["log_likelihood"]["joint"].transpose(*SAMPLE_DIMS, "observation")
    w = xr.DataArray(np.asarray(log_w, float).reshape(ll.shape[:2]), dims=SAMPLE_DIMS)
    r_eff = relative_efficiency(tree)

    def psis_loo(weights):
        ratio_tree = xr.DataTree.from_dict({"posterior": tree["posterior"].to_dataset(),
                                            "log_likelihood": xr.Dataset({"joint": ll - weights})})
        with quiet_psis():  # k̂ is reported with each setting (and refits where high)
            lw, k, degenerate = psis_log_weights(ratio_tree, r_eff=r_eff)
            return az.loo(tree, pointwise=True, var_name="joint", reff=r_eff,
                          log_weights=lw, pareto_k=k), degenerate

    elpd, degenerate = psis_loo(w)
    k = np.asarray(elpd.pareto_k, float).copy()
    carried = np.zeros(k.size, bool)
    if base is not None:
        plain, _ = psis_loo(xr.zeros_like(w))
        carried = np.asarray(plain.pareto_k, float) > plain.good_k
        shift = np.where(carried, np.asarray(base.elpd_i, float) - np.asarray(plain.elpd_i,
                                                                              float), 0.0)
        elpd.elpd_i = elpd.elpd_i + shift
        k[carried] = np.asarray(base.pareto_k, float)[carried]
        elpd.pareto_k = elpd.pareto_k.copy(data=k)
        values = np.asarray(elpd.elpd_i, float)
        elpd.elpd, elpd.se = float(values.sum()), float(np.sqrt(values.size * values.var()))
    flat_ll = np.asarray(ll.values, float).reshape(-1, ll.shape[-1])
    flat_w = np.asarray(w.values, float).reshape(-1)
    flat_w = flat_w - logsumexp(flat_w)
    lppd = float(logsumexp(flat_w[:, None] + flat_ll, axis=0).sum())
    high = k > elpd.good_k
    info = {"max_pareto_k_psis": float(np.asarray(elpd.pareto_k).max()), "moment_matched": 0,
            "degenerate_tails": degenerate, "elpd_loo": float(elpd.elpd), "se": float(elpd.se),
            "p_loo": lppd - float(elpd.elpd), "max_pareto_k": float(k.max()),
            "n_high_k": int(high.sum()), "good_k": float(elpd.good_k),
            "n_observations": int(k.size), "carried": int(carried.sum()),
            "new_high_k": int((high & ~carried).sum())}
    return elpd, info
