"""PSIS-LOO of the gap on legal data that arviz's PSIS cannot smooth (``gap/loo.py``).

A chain stuck at one point (the study's K_moves seed 1160: the shared fit's
second chain at one point for all 500 draws) makes the largest importance
ratios of an observation all equal, and ``arviz.loo`` raised "All tail
values are the same"; so does an observation whose likelihood depends on no
sampled parameter, and a sample of fewer than 25 draws raises "n_draws_tail
must be at least 5". :func:`janssen.inference.gap.loo.psis_log_weights`
gives raw weights and k̂ = +inf there (exact uniform weights and k̂ = −inf
for the constant observation). Each test below builds its draws by hand
(milliseconds); the real dataset is the slow test at the end (~1 min).
"""

import json
import types

import arviz as az
import numpy as np
import pytest
import xarray as xr
from arviz_base import from_dict
from janssen.inference.gap.loo import joint_loo, psis_log_weights, relative_efficiency
from janssen.inference.gap.report import finite_json


def _fit(log_lik, theta):
    """A stand-in for a FitResult: posterior ``theta`` (chain, draw) and ``obs`` (…, rows)."""
    tree = from_dict({"posterior": {"theta": theta},
                      "log_likelihood": {"obs": log_lik}})
    return types.SimpleNamespace(tree=tree, spec=None)


def _normal_draws(chains=2, draws=500, seed=0):
    return np.random.default_rng(seed).normal(size=(chains, draws))


#: sd of the rows about θ: wide against θ's spread of 1, so that PSIS's k̂ is small.
SIGMA = 3.0


def _gaussian_log_lik(theta, y):
    """log N(y_i | θ, SIGMA²) per draw and row: a smooth, non-degenerate likelihood."""
    y = np.asarray(y, float)
    return -0.5 * ((y - theta[..., None]) / SIGMA) ** 2 - np.log(SIGMA * np.sqrt(2 * np.pi))


def _stuck_fit():
    """Chain 1 stuck for all its draws at θ = 5, beyond every draw of chain 0: for y = −1
    that point is the smallest likelihood, so the 500 largest ratios 1/p(y|θ) are all the
    same."""
    theta = _normal_draws()
    theta[1] = 5.0
    return _fit(_gaussian_log_lik(theta, [-1.0, 0.0, 0.5, 1.0]), theta)


def test_arviz_raises_on_a_stuck_chain():
    """The failure the fix is for (a check that the constructed case is the real one)."""
    fit = _stuck_fit()
    tree = xr.DataTree.from_dict({"posterior": fit.tree["posterior"].to_dataset(),
                                  "log_likelihood": fit.tree["log_likelihood"].to_dataset()})
    with pytest.raises(ValueError, match="All tail values are the same"):
        az.loo(tree, var_name="obs")


def test_stuck_chain_gives_raw_weights_and_an_unreliable_k():
    elpd, info = joint_loo(_stuck_fit(), moment_match=False)
    k = np.asarray(elpd.pareto_k)
    assert np.isinf(k[0]) and k[0] > 0, f"k̂ of the stuck row should be +inf, is {k[0]}"
    assert info["degenerate_tails"] >= 1 and info["n_high_k"] >= 1, info
    assert np.isfinite(info["elpd_loo"]) and np.isfinite(info["se"]), info
    # Raw importance sampling, by hand: elpd_0 = −log mean_s 1/p(y_0|θ_s).
    fit = _stuck_fit()
    ll0 = np.asarray(fit.tree["log_likelihood"]["obs"]).reshape(-1, 4)[:, 0]
    raw = -(np.logaddexp.reduce(-ll0) - np.log(ll0.size))
    got = float(np.asarray(elpd.elpd_i)[0])
    assert abs(got - raw) < 1e-9, f"elpd_0 {got} is not the raw IS estimate {raw}"


def test_observation_with_constant_log_likelihood_is_exact():
    """An observation that depends on no sampled parameter (zero variance of its
    log-likelihood): uniform weights, elpd_i = ll_i exactly, k̂ = −inf."""
    theta = _normal_draws()
    ll = _gaussian_log_lik(theta, [0.0, 0.5, 1.0])
    ll[..., 1] = -1.2345
    elpd, info = joint_loo(_fit(ll, theta), moment_match=False)
    k = np.asarray(elpd.pareto_k)
    assert k[1] == -np.inf, k
    assert abs(float(np.asarray(elpd.elpd_i)[1]) + 1.2345) < 1e-12, elpd.elpd_i
    assert np.all(np.isfinite(k[[0, 2]])) and info["n_high_k"] == 0, info


def test_single_observation():
    """One row y = 0.3, prior θ ~ N(0, 1): the posterior is N(v·y/SIGMA², v), v = 1/(1 +
    1/SIGMA²), and leaving y out leaves the prior, so the exact elpd is log N(y | 0, 1 +
    SIGMA²)."""
    y, v = 0.3, 1 / (1 + 1 / SIGMA**2)
    theta = v * y / SIGMA**2 + np.sqrt(v) * _normal_draws(chains=2, draws=2000)
    elpd, info = joint_loo(_fit(_gaussian_log_lik(theta, [y]), theta), moment_match=False)
    assert info["n_observations"] == 1 and info["se"] == 0.0, info
    exact = -0.5 * y**2 / (1 + SIGMA**2) - 0.5 * np.log(2 * np.pi * (1 + SIGMA**2))
    assert abs(info["elpd_loo"] - exact) < 0.01, (
        f"elpd {info['elpd_loo']:.4f} against the exact {exact:.4f}")


def test_fewer_than_25_draws():
    """S = 20 draws: a Pareto tail needs 5 of S/5 draws; raw weights, k̂ = +inf, no error."""
    theta = _normal_draws(chains=2, draws=10)
    elpd, info = joint_loo(_fit(_gaussian_log_lik(theta, [0.0, 1.0]), theta),
                           moment_match=False)
    assert np.all(np.isposinf(np.asarray(elpd.pareto_k))), elpd.pareto_k
    assert info["degenerate_tails"] == 2 and np.isfinite(info["elpd_loo"]), info


def test_nan_shape_estimate_counts_as_unreliable():
    """Many repeated values in a tail, but not all: arviz's Pareto fit returns k̂ = NaN
    (which passes every ``k > good_k`` test); it is +inf here. Chain 1 stuck at θ = 5,
    chain 0 with 20 draws beyond it: the tail is those 20 and the stuck point, which is
    also the cutoff."""
    theta = _normal_draws()
    theta[1] = 5.0
    theta[0, :20] = 6.0 + 0.01 * np.arange(20)
    tree = _fit(_gaussian_log_lik(theta, [-1.0, 0.0]), theta).tree
    from janssen.inference.gap.loo import joint_log_likelihood

    ll = joint_log_likelihood(tree)["log_likelihood"]["joint"]
    _, raw_k = ll.azstats.psislw(r_eff=relative_efficiency(tree), dim=["chain", "draw"])
    assert np.isnan(np.asarray(raw_k)[0]), f"expected arviz's k̂ NaN here, got {raw_k.values}"
    _, k, degenerate = psis_log_weights(joint_log_likelihood(tree))
    assert np.isposinf(np.asarray(k)[0]) and degenerate >= 1, (k.values, degenerate)


def test_relative_efficiency_ignores_a_constant_variable():
    theta = _normal_draws()
    tree = from_dict({"posterior": {"theta": theta, "fixed": np.zeros_like(theta)}})
    r = relative_efficiency(tree)
    assert np.isfinite(r) and 0.3 < r < 3, r


def test_non_finite_numbers_are_null_in_the_json():
    payload = finite_json({"k": float("inf"), "rows": [1.0, float("-inf"), float("nan")],
                           "n": 3, "nested": {"r_hat": float("nan")}})
    text = json.dumps(payload, allow_nan=False)
    assert json.loads(text) == {"k": None, "rows": [1.0, None, None], "n": 3,
                                "nested": {"r_hat": None}}


@pytest.mark.slow
def test_study_seed_that_crashed_now_runs():
    """The study's K_moves dataset of seed 1160 (500 draws, 300 tune, 2 chains), whose
    shared fit had a chain stuck at one point and crashed arviz's PSIS: it now gives a
    verdict. About 40 s on two cores.

    The chain no longer sticks at this seed (the sampler's tuning has changed since:
    ``degenerate_tails`` is 0), so this run shows that the study goes through, not
    how a stuck chain is handled; that is the tests above, on a chain stuck by
    construction (``test_stuck_chain_gives_raw_weights_and_an_unreliable_k``). It
    asserted the stuck rows here too, and failed once the chain moved."""
    from janssen.inference.gap.compare import VERDICT_LABELS
    from janssen.inference.gap.study import confusion_matrix

    counts, runs = confusion_matrix(1, cases=("K_moves",), seed=1160, draws=500, tune=300,
                                    chains=2)
    assert counts["failed"].sum() == 0, runs
    assert runs[0]["label"] in VERDICT_LABELS, runs


@pytest.mark.parametrize("case", ["smooth", "stuck", "constant_row", "twenty_draws",
                                  "low_r_eff"])
def test_fittable_tails_is_true_exactly_where_arviz_stats_fits_the_tail(case):
    """psis_log_weights decides from the draws which tails arviz_stats cannot fit (no
    matching of its error messages): the rule must say "fittable" exactly where
    arviz_stats' psislw does not raise."""
    from janssen.inference.gap.loo import fittable_tails

    theta, r_eff = _normal_draws(), 1.0
    if case == "stuck":
        theta[1] = 5.0
    elif case == "twenty_draws":
        theta = _normal_draws(chains=1, draws=20)
    elif case == "low_r_eff":
        r_eff = 0.05
    ll = _gaussian_log_lik(theta, [-1.0, 0.0, 0.5, 1.0])
    if case == "constant_row":
        ll[..., 2] = -1.0
    flat = ll.reshape(-1, ll.shape[-1])
    got = fittable_tails(flat, r_eff)
    for i in range(flat.shape[1]):
        column = xr.DataArray(ll[..., i:i + 1], dims=("chain", "draw", "observation"))
        try:
            column.azstats.psislw(r_eff=r_eff, dim=["chain", "draw"])
            raised = False
        except ValueError:
            raised = True
        assert got[i] == (not raised), f"{case}, row {i}: fittable {got[i]}, arviz raised {raised}"
