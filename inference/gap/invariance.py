"""How much a reference choice moves Δelpd, without the Monte Carlo noise of a refit.

A change of V_ref or of K_moves's anchor V_a is a change of variables of the
same family of curves: re-anchoring K(V) = K_dyn·(V/V_a)^κ by Δ decades maps
``K_dyn → K_dyn·10^(κΔ)`` and the column level ``µ_a → µ_a + b_slider·Δ``;
moving V_ref by Δ maps every level ``µ_ref → µ_ref + b·Δ`` (its own b). The
likelihood of a draw is unchanged, so the posterior under the new choice is
the old one times the ratio of the priors (with the Jacobian of the map):
``w = log π'(θ') + log|∂θ'/∂θ| − log π(θ)``. The elpd under the new choice is
then computed from the *same* draws by importance sampling,
``elpd_i = log Σ_s e^{w_s} − log Σ_s e^{w_s − ll_is}`` (leave-one-out by
importance sampling; with ``w = 0`` it is the plain IS-LOO of the fit), so
that the shift of Δelpd(K_moves − mu_differs) is the formulation's own, not
the difference of two noisy LOO estimates. A refit (the sensitivity report)
measures the same thing plus that noise: on the tests' data three seeds at one
anchor gave Δelpd −0.17, +1.25, −0.06 with a pointwise se of 0.6–1.7, against
a ¼-se target of ≈ 0.15.
"""

import functools
import math

import numpy as np
import pymc as pm
import pytensor
import pytensor.tensor as pt
from scipy.special import logsumexp

from .loo import joint_log_likelihood

__all__ = ["anchor_log_weights", "v_ref_log_weights", "reweighted_elpd", "delta_elpd_shift"]


def _draws(post, name):
    return np.asarray(post[name], float).reshape(-1)


@functools.lru_cache(maxsize=32)
def _logp_function(prior):
    """``values ↦ log π(values)``, compiled once per prior (``.eval()`` compiled anew at
    every call: ~0.25 s each, eight a sensitivity run)."""
    x = pt.dvector("x")
    return pytensor.function([x], pm.logp(prior.pymc_dist(), x))


def _logp(prior, values):
    values = np.asarray(values, float)
    return np.asarray(_logp_function(prior)(values.reshape(-1)), float).reshape(values.shape)


def anchor_log_weights(fit, anchor_decades) -> np.ndarray:
    """``w`` per draw of a K_moves fit for K(V)'s anchor at ``anchor_decades``.

    ``anchor_decades`` is log10(V_a'/V_ref); the fit's own anchor is in
    ``fit.timing["settings"]["k_anchor_decades"]``. The map (K_dyn, µ_a, κ) →
    (K_dyn·10^(κΔ), µ_a + b·Δ, κ) has Jacobian 10^(κΔ).

    A pooled column level (``--pool mu_d_ref``): the prior of µ_a is on the
    population's median µ_a,pop and each run's µ_a,r is log-normal about it
    (:mod:`janssen.models.scenes`, K_moves); the map moves every one by
    b·Δ (Jacobian 1 each, the spread unchanged), so the weight adds, per run, the
    ratio of ``Normal(log µ_a,r | log µ_a,pop, s)/µ_a,r`` at the moved and the old
    values.
    """
    post, priors = fit.tree["posterior"], fit.spec.priors
    a = float(fit.timing["settings"]["k_anchor_decades"])
    delta = float(anchor_decades) - a
    k, kappa = _draws(post, "K_dyn"), _draws(post, "kappa")
    b = _draws(post, "b_slider")
    pooled = post["mu_d_ref"].ndim > 2
    mu_a = _draws(post, "mu_d_ref_pop_mean" if pooled else "mu_d_ref") + b * a
    k_new = k * 10.0 ** (kappa * delta)
    w = (_logp(priors["K_dyn"], k_new) - _logp(priors["K_dyn"], k)
         + _logp(priors["mu_d_ref"], mu_a + b * delta) - _logp(priors["mu_d_ref"], mu_a)
         + kappa * delta * math.log(10.0))
    if pooled:
        runs = np.asarray(post["mu_d_ref"].transpose("chain", "draw", ...), float)
        runs = runs.reshape(-1, runs.shape[-1]) + (b * a)[:, None]
        s = _draws(post, "mu_d_ref_pop_sd")[:, None]
        w += (_log_normal(runs + (b * delta)[:, None], (mu_a + b * delta)[:, None], s)
              - _log_normal(runs, mu_a[:, None], s)).sum(axis=1)
    return w


def _log_normal(x, median, s):
    """log density of a log-normal of ``median`` and log-scale sd ``s`` at ``x``."""
    z = (np.log(x) - np.log(median)) / s
    return -0.5 * z ** 2 - np.log(s * x) - 0.5 * math.log(2 * math.pi)


#: The level whose prior sits at V_ref in each law, with the slope that moves it.
_LEVELS = {"shared": (("mu_d_ref", "b_slider"),), "mu_differs": (("mu_d_ref", "b_col"),),
           "K_moves": ()}


def v_ref_log_weights(fit, law, v_ref_um_s) -> np.ndarray:
    """``w`` per draw for V_ref moved to ``v_ref_um_s`` (the fit's is its constants').

    The levels at V_ref (the slider's, and the column's except in K_moves,
    whose column level is at the anchor) become µ_ref + b·Δ; the Jacobian is 1.
    """
    post, priors = fit.tree["posterior"], fit.spec.priors
    delta = math.log10(v_ref_um_s / fit.spec.constants.v_ref_um_s)
    w = np.zeros(post.sizes["chain"] * post.sizes["draw"])
    for level, slope in (("mu_ref_slider", "b_slider"), *_LEVELS[law]):
        if level not in post or level not in priors or slope not in post:
            continue
        mu, b = _draws(post, level), _draws(post, slope)
        w += _logp(priors[level], mu + b * delta) - _logp(priors[level], mu)
    return w


def reweighted_elpd(fit, log_w=None) -> np.ndarray:
    """Pointwise IS-LOO elpd of ``fit`` under the draws' log weights ``log_w`` (None: 0)."""
    ll = joint_log_likelihood(fit.tree)["log_likelihood"]["joint"]
    ll = np.asarray(ll.transpose("chain", "draw", "observation"), float)
    ll = ll.reshape(-1, ll.shape[-1])
    w = np.zeros(ll.shape[0]) if log_w is None else np.asarray(log_w, float)
    return logsumexp(w) - logsumexp(w[:, None] - ll, axis=0)


def delta_elpd_shift(k_moves, mu_differs, *, w_k_moves, w_mu_differs, se=None) -> dict:
    """Δelpd(K_moves − mu_differs) from the same draws before and after a reweighting.

    Returns ``{"before", "after", "se", "shift", "shift_se"}``: ``se`` the
    pointwise standard error of the difference before (or ``se`` if given,
    e.g. the PSIS-LOO one of :func:`.compare.compare_models`), ``shift_se``
    the shift in units of it.
    """
    before = reweighted_elpd(k_moves) - reweighted_elpd(mu_differs)
    after = reweighted_elpd(k_moves, w_k_moves) - reweighted_elpd(mu_differs, w_mu_differs)
    se = float(math.sqrt(before.size * before.var())) if se is None else float(se)
    shift = float(after.sum() - before.sum())
    return {"before": float(before.sum()), "after": float(after.sum()), "se": se,
            "shift": shift, "shift_se": shift / se if se else 0.0}
