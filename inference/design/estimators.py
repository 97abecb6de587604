"""Expected information gain: nested Monte Carlo on today's draws, with a Gaussian fallback.

Notation: θ_m, m = 1…M, today's draws (the prior of the next experiment) with prior
weights ``w0_m`` (1/M for one fit; ``π_l / M_l`` for the draws of law l in the gap);
the outer draws θ_n are N of them, with observations y_n simulated from θ_n.

Parameter target t (:func:`parameter_eig`). After y_n the draws are reweighted,
``w_m ∝ w0_m p(y_n | θ_m)`` (self-normalised importance sampling with the inner draws
reused across n, the outer draw itself left out), and the expected reduction of the
entropy of t's marginal is taken Gaussian::

    EIG = E_n[ ½ log(Var_now(t) / Var_w(t | y_n)) ],   eig_se = sd_n / √N

(exact for a linear-Gaussian model, where ``Var(t | y)`` does not depend on y; the
Gaussian entropy is a lower bound on a marginal's entropy for a given variance, and
the ratio is what a physicist reads as "the error bar shrinks by e^EIG").

Degeneracy guard: when the effective sample size ``1/Σ w²`` falls under
:data:`ESS_MIN` for more than :data:`DEGENERATE_FRACTION` of the outer draws, the
measurement is too informative for M draws to resolve, and the linearised Gaussian
(ensemble-Kalman / Fisher) update is used instead (:func:`linear_gaussian_eig`): t
and the candidate's predictions f(θ) are taken jointly Gaussian with today's draws'
covariances, the noise with its mean variance, ``Var(t | y) = Var(t) − C_tf (C_ff +
R)⁻¹ C_ft``; its se from a bootstrap of the draws. Each candidate says which was used.

Measured (``tests/inference/design/test_design_closed_form.py``): on a linear-Gaussian
slider with 4000 draws the importance estimate is within 0.5 % of the closed-form
rank-one update (0.837 against 0.836 nats, 0.142 against 0.142, 0.036 against 0.035),
the Gaussian fallback 0.366 against 0.366, a two-candidate batch 1.039 ± 0.01 against
1.025; over 20 replicates simulated from known truths the realised reduction of a refit
is the predicted one within its se (``inference/validation/design_study.py``).

Where the weights are borderline the two estimators differ: after ``data/stickslip.csv``
(target βs, µd from its prior) wall-stress candidates at 1, 5 and 20 µm/s give 0.048,
0.041, 0.034 nats by the Gaussian update at 2 × 500 draws (median ESS 72–79), and 0.072,
0.053, 0.047 by importance sampling at 2 × 3000 draws (ESS 440–470): the Gaussian
update is low by about a third there but keeps the order; importance sampling at ESS
≈ 75 had given 0.092 for the first (biased up), which is why :data:`ESS_MIN` is 50.

Gap target (:func:`gap_eig`): the mutual information between the law indicator l and
y, nested Monte Carlo: ``p(y | l) ≈ mean over law l's draws of p(y | θ)`` (the same
reweighting, summed within each law), ``MI = H(π) − E_n[H(P(l | y_n))]``, the outer
draws taken from each law in proportion to π.
"""

import math

import numpy as np
from scipy.special import logsumexp

__all__ = ["ESS_MIN", "DEGENERATE_FRACTION", "BOOTSTRAP", "normalised_weights",
           "parameter_eig", "linear_gaussian_eig", "gap_eig", "law_entropy"]

#: Effective sample size of the reweighted draws below which an outer draw is degenerate.
ESS_MIN = 50.0
#: Share of degenerate outer draws above which the Gaussian update replaces importance
#: sampling for a candidate.
DEGENERATE_FRACTION = 0.1
#: Bootstrap resamples of the draws for the Gaussian update's standard error.
BOOTSTRAP = 30


def normalised_weights(log_lik, log_w0, outer):
    """Importance weights ``(N, M)`` after each outer observation, and their ESS ``(N,)``.

    ``log_lik[n, m] = log p(y_n | θ_m)``; the outer draw itself (``outer[n]``) is left
    out of its own reweighting (a draw always explains its own data best, which would
    bias the gain up when few draws carry the weight).
    """
    log_w = log_lik + log_w0[None, :]
    log_w[np.arange(len(outer)), outer] = -np.inf
    log_w -= logsumexp(log_w, axis=1, keepdims=True)
    w = np.exp(log_w)
    return w, 1.0 / np.sum(w * w, axis=1)


def _var_after(w, t):
    mean = w @ t
    return np.maximum(w @ (t * t) - mean * mean, 0.0)


def parameter_eig(log_lik, t, log_w0, outer) -> dict:
    """Importance-sampling EIG about the draws ``t`` (M,) (module docstring).

    Returns
    -------
    dict
        ``eig``, ``eig_se`` [nats], ``var_now``, ``var_after`` (the expected
        posterior variance, ``Var_now·e^(−2 EIG)``), ``ess_median``, ``degenerate``
        (share of outer draws with ESS < :data:`ESS_MIN`).
    """
    w0 = np.exp(log_w0)
    var_now = float(w0 @ (t * t) - (w0 @ t) ** 2)
    w, ess = normalised_weights(log_lik, log_w0, outer)
    gains = 0.5 * np.log(var_now / np.maximum(_var_after(w, t), var_now * 1e-300))
    eig = float(gains.mean())
    return {"eig": eig, "eig_se": float(gains.std(ddof=1) / math.sqrt(len(gains))),
            "var_now": var_now, "var_after": var_now * math.exp(-2.0 * eig),
            "ess_median": float(np.median(ess)),
            "degenerate": float(np.mean(ess < ESS_MIN))}


def _kalman_gain(t, f, noise_var):
    """``½ log(Var(t)/Var(t | y))`` for t and f (M, J) jointly Gaussian, noise ``noise_var``."""
    tc = t - t.mean()
    fc = f - f.mean(0)
    m = len(t)
    c_tf = tc @ fc / (m - 1)
    c_ff = fc.T @ fc / (m - 1) + np.diag(noise_var)
    var_t = tc @ tc / (m - 1)
    var_after = var_t - c_tf @ np.linalg.solve(c_ff, c_tf)
    return 0.5 * math.log(var_t / max(var_after, var_t * 1e-300))


def linear_gaussian_eig(t, predictions, noise_var, rng, *, boot=BOOTSTRAP) -> dict:
    """Linearised Gaussian EIG about ``t`` from measurements with per-draw predictions.

    Parameters
    ----------
    t : ndarray (M,)
        Draws of the target.
    predictions : ndarray (M, J)
        Each draw's prediction of the J measurements (the mean of a candidate's
        repeats on its likelihood's scale).
    noise_var : ndarray (J,)
        Noise variance of each measurement (the draws' mean of σ²/repeats).
    rng : numpy.random.Generator
        For the bootstrap.
    """
    ok = np.all(np.isfinite(predictions), axis=1)
    t, predictions = t[ok], predictions[ok]
    eig = _kalman_gain(t, predictions, noise_var)
    boots = []
    for _ in range(boot):
        i = rng.integers(0, len(t), len(t))
        boots.append(_kalman_gain(t[i], predictions[i], noise_var))
    var_now = float(np.var(t))
    return {"eig": eig, "eig_se": float(np.std(boots, ddof=1)), "var_now": var_now,
            "var_after": var_now * math.exp(-2.0 * eig), "ess_median": None,
            "degenerate": None}


def law_entropy(p) -> float:
    """Shannon entropy [nats] of law probabilities ``p`` (last axis)."""
    p = np.asarray(p, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return -np.sum(np.where(p > 0, p * np.log(p), 0.0), axis=-1)


def gap_eig(log_lik, labels, log_w0, outer, prior) -> dict:
    """Nested Monte Carlo mutual information between the law and new data (module docstring).

    ``labels[m]``: the law index of draw m; ``prior``: today's law probabilities π. Each
    law's outer draws are averaged apart and combined with the weights π, so that a law
    of small weight still gets its share of outer draws.
    """
    w, ess = normalised_weights(log_lik, log_w0, outer)
    prior = np.asarray(prior, float)
    post = np.stack([w[:, labels == k].sum(1) for k in range(len(prior))], axis=1)
    gains = law_entropy(prior) - law_entropy(post)
    outer_law = labels[outer]
    eig, var = 0.0, 0.0
    for k, pi in enumerate(prior):
        g = gains[outer_law == k]
        if pi > 0 and g.size:
            eig += pi * g.mean()
            var += pi * pi * (g.var(ddof=1) / g.size if g.size > 1 else 0.0)
    return {"eig": float(eig), "eig_se": float(math.sqrt(var)),
            "ess_median": float(np.median(ess)), "degenerate": float(np.mean(ess < ESS_MIN)),
            "p_true_law": float(sum(prior[j] * post[outer_law == j, j].mean()
                                    for j in range(len(prior))
                                    if prior[j] > 0 and np.any(outer_law == j)))}
