"""Sensitivity by importance reweighting (``gap/reweight.py``) against answers known in
closed form: a Gaussian mean with a Gaussian prior whose sd is changed, the setting the
gap's prior-width sensitivity is. Milliseconds; the comparison with refits of the gap's
own models is ``test_gap.py::test_reweighted_sensitivity_agrees_with_refits`` (slow)."""

import types

import numpy as np
import pytest
from arviz_base import from_dict
from janssen.inference.fitting import FitResult
from janssen.inference.gap.loo import joint_loo
from janssen.inference.gap.reweight import (
    good_k,
    reweighted_fit,
    reweighted_loo,
    smoothed_log_weights,
)

#: Rows y_i ~ N(θ, SIGMA²), prior θ ~ N(0, TAU²): the prior, as K's in the gap, is wider
#: than the posterior (sd 1 against 0.24), and the settings multiply its sd by 3 and 1/3.
Y, SIGMA, TAU = np.array([0.4, 1.1, -0.3, 0.9]), 0.5, 1.0


def _posterior(y, tau):
    """Mean and variance of θ given rows ``y`` under the prior N(0, tau²)."""
    v = 1.0 / (1.0 / tau**2 + len(y) / SIGMA**2)
    return v * np.sum(y) / SIGMA**2, v


def _exact_loo(tau):
    """Σ_i log N(y_i | m₋ᵢ, v₋ᵢ + SIGMA²), the LOO predictive with row i left out."""
    total = 0.0
    for i in range(len(Y)):
        m, v = _posterior(np.delete(Y, i), tau)
        s2 = v + SIGMA**2
        total += -0.5 * (Y[i] - m) ** 2 / s2 - 0.5 * np.log(2 * np.pi * s2)
    return total


def _fit(draws=4000, seed=0):
    m, v = _posterior(Y, TAU)
    theta = m + np.sqrt(v) * np.random.default_rng(seed).standard_normal((2, draws))
    ll = -0.5 * ((Y - theta[..., None]) / SIGMA) ** 2 - np.log(SIGMA * np.sqrt(2 * np.pi))
    tree = from_dict({"posterior": {"theta": theta}, "log_likelihood": {"obs": ll}})
    fit = FitResult(spec=types.SimpleNamespace(parameters=["theta"]), tree=tree, summary={},
                    diagnostics={"ok": True}, engine="nuts", ci_prob=0.94)
    return fit, theta


def _log_prior_ratio(theta, factor):
    """log N(θ | 0, (factor·TAU)²) − log N(θ | 0, TAU²) per draw."""
    t = np.ravel(theta)
    return -np.log(factor) - 0.5 * t**2 / TAU**2 * (1 / factor**2 - 1)


def test_zero_weights_give_the_plain_psis_loo():
    fit, theta = _fit()
    base, _ = joint_loo(fit, moment_match=False)
    elpd, info = reweighted_loo(fit, np.zeros(theta.size))
    diff = np.max(np.abs(np.asarray(elpd.elpd_i) - np.asarray(base.elpd_i)))
    assert diff < 1e-10, f"pointwise elpd differs by {diff:.2e}"
    assert info["n_high_k"] == 0, info


@pytest.mark.parametrize("factor", [3.0, 1 / 3])
def test_scaled_prior_recovers_the_exact_posterior_and_loo(factor):
    fit, theta = _fit()
    log_w = _log_prior_ratio(theta, factor)
    lw, k_hat = smoothed_log_weights(log_w)
    assert k_hat < good_k(lw.size), f"k̂ {k_hat:.2f} above good_k"
    m_new, v_new = _posterior(Y, factor * TAU)
    rw = reweighted_fit(fit, lw, seed=1, settings={"prior_scales": {"theta": factor}})
    mc_se = np.sqrt(v_new / (theta.size / 4))  # a generous MC se (ESS ≥ S/4)
    got = rw.summary["theta"]["mean"]
    assert abs(got - m_new) < 3 * mc_se, (
        f"reweighted mean {got:.4f}, exact {m_new:.4f} (±{mc_se:.4f})")
    assert abs(rw.summary["theta"]["sd"] - np.sqrt(v_new)) < 0.05 * np.sqrt(v_new), (
        rw.summary["theta"], np.sqrt(v_new))
    assert rw.timing["settings"]["prior_scales"] == {"theta": factor}
    # IS-LOO of a Gaussian mean is noisy: raw IS under the × 3 prior at 40000 draws gave
    # −4.611, −4.579, −4.581, −4.554 for seeds 0–3 (exact −4.580); hence 0.05, and the
    # estimate must sit nearer the new prior's exact value than the base prior's.
    _, info = reweighted_loo(fit, log_w)
    exact, before = _exact_loo(factor * TAU), _exact_loo(TAU)
    got = info["elpd_loo"]
    assert abs(got - exact) < 0.05 and abs(got - exact) < abs(got - before), (
        f"reweighted elpd {got:.4f}, exact {exact:.4f}; the base prior's {before:.4f}")


def test_constant_weights_are_uniform():
    lw, k_hat = smoothed_log_weights(np.full(100, 0.3))
    assert k_hat == -np.inf and np.allclose(lw, -np.log(100)), (k_hat, lw[:3])


def test_good_k_threshold():
    assert abs(good_k(1000) - (1 - 1 / 3)) < 1e-12
    assert good_k(10**6) == 0.7
