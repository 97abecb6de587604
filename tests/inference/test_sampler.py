"""The NUTS sampler (``inference/sampler.py``) on targets whose moments are known exactly.

Each test states the truth and fails with the miss in Monte Carlo standard
errors (the chains' ESS), so a sampler that is merely close does not pass by a
loose tolerance, and one that is wrong by a few per cent fails.
"""

import math

import numpy as np
import pytest
from janssen.inference.convergence import ess_bulk
from janssen.inference.sampler import (
    Metric,
    StepSizeAdaptation,
    adaptation_windows,
    nuts_chain,
)
from scipy.special import digamma, polygamma

#: Misses beyond this many Monte Carlo standard errors fail (two-sided p ≈ 1e-4 per check).
Z_FAIL = 4.0


def _gaussian(mean, cov):
    precision = np.linalg.inv(cov)

    def f(x):
        r = x - mean
        g = -(precision @ r)
        return 0.5 * float(r @ g), g

    return f


def _chains(f, x0, inverse_mass, *, chains=2, draws=1000, tune=300, seed=0, **kw):
    out, stats = [], []
    for c in range(chains):
        X, st, info = nuts_chain(f, np.asarray(x0, float), draws=draws, tune=tune,
                                 rng=np.random.default_rng([seed, c]),
                                 inverse_mass=inverse_mass, **kw)
        out.append(X)
        stats.append(st)
    return np.stack(out), stats, info


def _check_moments(X, mean, sd, label):
    """Means within Z_FAIL Monte Carlo errors (ESS-based) and sds within the same."""
    problems = []
    for j in range(X.shape[-1]):
        draws = X[..., j]
        ess = float(ess_bulk(draws))
        m, s = draws.mean(), draws.std()
        z_mean = (m - mean[j]) / (sd[j] / math.sqrt(ess))
        # sd of a sample sd ≈ sd/√(2 ESS) for a near-Gaussian marginal
        z_sd = (s - sd[j]) / (sd[j] / math.sqrt(2 * ess))
        if abs(z_mean) > Z_FAIL or abs(z_sd) > Z_FAIL:
            problems.append(f"{label} dim {j}: mean {m:.4g} vs {mean[j]:.4g} ({z_mean:+.1f} MCSE), "
                            f"sd {s:.4g} vs {sd[j]:.4g} ({z_sd:+.1f} MCSE), ESS {ess:.0f}")
    assert not problems, "; ".join(problems)


@pytest.mark.parametrize("dense", [True, False], ids=["dense", "diagonal"])
def test_a_correlated_gaussian_has_its_exact_means_and_sds(dense):
    rng = np.random.default_rng(7)
    d = 6
    a = rng.standard_normal((d, d))
    cov = a @ a.T / d + np.diag(np.geomspace(0.01, 4.0, d))  # sds over a factor ~20
    mean = np.linspace(-3.0, 3.0, d)
    start_cov = np.eye(d) if dense else np.ones(d)  # a cold metric: tuning must find it
    X, stats, info = _chains(_gaussian(mean, cov), np.zeros(d), start_cov, tune=1000)
    _check_moments(X, mean, np.sqrt(np.diag(cov)), "dense" if dense else "diagonal")
    assert not any(s["diverging"].any() for s in stats), "divergences on a Gaussian"
    # the tuned metric is the posterior covariance (dense) or its variances (diagonal)
    est = info["inverse_mass"]
    target = cov if dense else np.diag(cov)
    rel = np.abs(est - target).max() / np.abs(target).max()
    assert rel < 0.35, f"tuned metric off the covariance by {rel:.0%} of its largest entry"


def test_a_skewed_target_log_gamma_has_its_exact_mean_and_variance():
    # y = log x with x ~ Gamma(3, 1): logp(y) = 3y − eʸ; E y = ψ(3), Var y = ψ′(3).
    shape = 3.0

    def f(x):
        e = math.exp(x[0])
        return shape * x[0] - e, np.array([shape - e])

    X, stats, _ = _chains(f, [0.0], np.ones(1), chains=2, draws=2000, tune=500)
    draws = X[..., 0]
    ess = float(ess_bulk(draws))
    mean, var = float(digamma(shape)), float(polygamma(1, shape))
    z_mean = (draws.mean() - mean) / math.sqrt(var / ess)
    assert abs(z_mean) < Z_FAIL, (f"mean {draws.mean():.4f} vs ψ(3) = {mean:.4f}: "
                                  f"{z_mean:+.1f} MCSE (ESS {ess:.0f})")
    # the third moment: a sampler that symmetrised the target would miss it
    skew = float(np.mean((draws - draws.mean()) ** 3) / draws.std() ** 3)
    exact_skew = float(polygamma(2, shape) / polygamma(1, shape) ** 1.5)
    assert abs(skew - exact_skew) < 0.15, f"skewness {skew:.3f} vs exact {exact_skew:.3f}"


def test_the_step_size_reaches_the_target_acceptance():
    f = _gaussian(np.zeros(3), np.diag([1.0, 4.0, 0.25]))
    for target in (0.65, 0.9):
        _, stats, _ = _chains(f, np.zeros(3), np.ones(3), chains=1, draws=1000, tune=500,
                              target_accept=target)
        accept = float(stats[0]["acceptance_rate"].mean())
        # dual averaging's averaged iterate lands a little above its target (Stan too)
        assert target - 0.05 < accept < target + 0.1, \
            f"mean acceptance {accept:.3f} for a target of {target}"


def test_a_region_of_zero_density_is_a_divergence_and_never_a_draw():
    # a unit Gaussian cut at x = 1: logp = −inf beyond, where a leapfrog lands often
    def f(x):
        if x[0] > 1.0:
            return -np.inf, np.zeros(1)
        return -0.5 * x[0] ** 2, -x

    X, stats, _ = _chains(f, [0.0], np.ones(1), chains=1, draws=1000, tune=300)
    assert X.max() <= 1.0, f"a draw at x = {X.max():.3f}, where the density is zero"
    assert stats[0]["diverging"].sum() > 0, "no divergence although trajectories hit logp = −inf"
    # the truncated normal's mean is −φ(1)/Φ(1) = −0.2876
    from scipy.special import ndtr

    exact = -math.exp(-0.5) / math.sqrt(2 * math.pi) / float(ndtr(1.0))
    ess = float(ess_bulk(X[..., 0]))
    z = (X.mean() - exact) / (X.std() / math.sqrt(ess))
    assert abs(z) < Z_FAIL, f"truncated mean {X.mean():.4f} vs {exact:.4f}: {z:+.1f} MCSE"


def test_the_tree_depth_is_capped():
    # a scale ratio of 1e4 with the metric left at unity: the wide direction needs
    # thousands of steps of the narrow one's size, so every tree hits the cap
    f = _gaussian(np.zeros(2), np.diag([1e-4, 1.0]))
    _, stats, _ = _chains(f, np.zeros(2), np.ones(2), chains=1, draws=50, tune=50,
                          adapt_metric=False, max_depth=4)
    st = stats[0]
    assert st["tree_depth"].max() <= 4 and st["n_steps"].max() <= 2 ** 4 - 1, \
        f"depth {st['tree_depth'].max()}, {st['n_steps'].max()} steps past a cap of 4"
    assert st["reached_max_treedepth"].mean() > 0.5, "the cap was not reached as it should be"


def test_a_start_of_zero_density_is_refused():
    with pytest.raises(ValueError, match="non-finite log density"):
        nuts_chain(lambda x: (-np.inf, np.zeros(1)), np.zeros(1), draws=1, tune=0,
                   rng=np.random.default_rng(0), inverse_mass=np.ones(1))


def test_the_metric_draws_momenta_of_the_inverse_covariance():
    cov = np.array([[2.0, 0.6], [0.6, 0.5]])
    rng = np.random.default_rng(3)
    for metric in (Metric(cov), Metric(np.diag(cov))):
        p = np.array([metric.momentum(rng) for _ in range(40_000)])
        want = np.linalg.inv(cov) if metric.dense else np.diag(1 / np.diag(cov))
        got = np.cov(p, rowvar=False)
        assert np.allclose(got, want, rtol=0.05, atol=0.02), f"momentum covariance {got}"
        assert np.allclose(metric.velocity(np.array([1.0, -1.0])),
                           (cov if metric.dense else np.diag(np.diag(cov))) @ [1.0, -1.0])


@pytest.mark.parametrize(("tune", "windows"), [
    (0, []),
    (19, []),  # too short: step size only
    (20, [(3, 18)]),  # 15 % / 75 % / 10 %
    (100, [(15, 90)]),
    (150, [(75, 100)]),  # exactly 75 + 25 + 50
    (175, [(75, 100), (100, 125)]),  # the first window is never stretched
    (300, [(75, 100), (100, 150), (150, 250)]),  # the warm start's tuning
    (1000, [(75, 100), (100, 150), (150, 250), (250, 450), (450, 950)]),
])
def test_adaptation_windows_follow_stans_schedule(tune, windows):
    assert adaptation_windows(tune) == windows


def _stans_windows(num_warmup, init_buffer=75, term_buffer=50, base_window=25):
    """Stan's ``windowed_adaptation`` run iteration by iteration (its ``set_window_params``,
    ``restart``, ``adaptation_window``, ``end_adaptation_window`` and
    ``compute_next_window``, as in ``stan/mcmc/windowed_adaptation.hpp``): the slow
    windows as ``(first, end exclusive)``."""
    if num_warmup < 20:
        return []
    if init_buffer + base_window + term_buffer > num_warmup:
        init_buffer, term_buffer = int(0.15 * num_warmup), int(0.10 * num_warmup)
        base_window = num_warmup - (init_buffer + term_buffer)
    size, next_end = base_window, init_buffer + base_window - 1
    windows, first = [], None
    for counter in range(num_warmup):
        in_window = (init_buffer <= counter < num_warmup - term_buffer
                     and counter != num_warmup)
        if in_window and first is None:
            first = counter
        if counter == next_end and counter != num_warmup:
            windows.append((first, counter + 1))
            first = None
            # compute_next_window
            if next_end == num_warmup - term_buffer - 1:
                continue
            size *= 2
            next_end = counter + size
            if next_end == num_warmup - term_buffer - 1:
                continue
            if next_end + 2 * size >= num_warmup - term_buffer:
                next_end = num_warmup - term_buffer - 1
    return windows


def test_adaptation_windows_are_stans_for_every_tune_below_3000():
    """Stan never stretches the first slow window: for 151 <= tune <= 199 the old rule
    (stretch any window whose successor would not fit) gave one window where Stan has
    two (tune 175: (75, 125) against (75, 100), (100, 125))."""
    wrong = [(t, adaptation_windows(t), _stans_windows(t)) for t in range(3000)
             if adaptation_windows(t) != _stans_windows(t)]
    assert not wrong, f"{len(wrong)} values of tune differ from Stan's, first {wrong[:3]}"


def test_dual_averaging_moves_the_step_against_the_acceptance_error():
    # the iterates start near 10 ε (the shrinkage point log 10ε): judge them after 20
    low, high = StepSizeAdaptation(1.0, 0.8), StepSizeAdaptation(1.0, 0.8)
    for _ in range(20):
        low.update(0.2)
        high.update(1.0)
    assert low.step_size < 1.0 and low.final() < 1.0, \
        f"an acceptance of 0.2 left the step at {low.step_size:.3g} (average {low.final():.3g})"
    assert high.step_size > 1.0 and high.final() > 1.0, \
        f"full acceptance left the step at {high.step_size:.3g} (average {high.final():.3g})"


def test_a_cold_start_learns_variances_far_below_one():
    """The engines' cold start (unit metric, no Laplace) shrinks each window's estimate
    towards Stan's 1e-3·I with 5 pseudo-draws. Shrunk towards the unit start with 10, a
    variance of 1e-5 was estimated at ~0.02 and the step size fell ~1000-fold (the real
    k = 168 slider record: 220 s, min ESS 70). Target sds 1, 1e-2 and 3e-3: the tuned
    metric must hold each variance within a factor 4 (Stan's regulariser itself floors
    a variance near 5e-3/(n + 5), ~1.6e-5 for the last window's ~300 draws: 2–3 times
    the smallest here), and the step size stay near the unit-scale one a matched metric
    allows (above 0.3)."""
    from janssen.inference.engines import COLD_PRIOR_WEIGHT
    from janssen.inference.sampler import STAN_REGULARISER

    sd = np.array([1.0, 1e-2, 3e-3])
    f = _gaussian(np.zeros(3), np.diag(sd**2))
    X, stats, info = _chains(f, 0.5 * sd, np.ones(3), chains=1, draws=500, tune=600,
                             seed=3, target_accept=0.85, prior_weight=COLD_PRIOR_WEIGHT,
                             shrink_target=STAN_REGULARISER * np.ones(3))
    ratio = info["inverse_mass"] / sd**2
    assert np.all((ratio > 0.5) & (ratio < 4.0)), \
        f"tuned variances / true variances {np.round(ratio, 3)} (want within 0.5–4)"
    assert info["step_size"] > 0.3, f"step size {info['step_size']:.3g} after tuning"
    _check_moments(X, np.zeros(3), sd, "cold start")


@pytest.mark.parametrize("a, b", [
    (0.0, 0.0), (-1.5, -1.5), (3.0, -2.0), (-2.0, 3.0), (1e-300, -1e-300), (700.0, -700.0),
    (-750.0, -760.0), (1e308, 1e308), (-math.inf, 2.0), (2.0, -math.inf),
    (-math.inf, -math.inf), (math.inf, 1.0), (math.inf, math.inf), (math.inf, -math.inf),
    (math.nan, 1.0), (1.0, math.nan)])
def test_logaddexp_is_numpys_to_the_bit(a, b):
    """The tree's weights are summed with a math-module logaddexp (NumPy's costs ~1 µs of
    dispatch a call); it must give NumPy's value exactly, at equal arguments, far apart,
    at ±inf and NaN, so that the draws stay NumPy's."""
    from janssen.inference.sampler import _logaddexp

    got, want = _logaddexp(a, b), float(np.logaddexp(a, b))
    assert got == want or (math.isnan(got) and math.isnan(want)), (a, b, got, want)


def test_a_flat_target_stops_the_step_size_search_with_stans_error():
    """An improper (flat) log density accepts every leapfrog step: the initial search
    doubles the step past 1e7 and raises, as Stan's ``init_stepsize`` does (the old
    search stopped after 50 doublings and sampled on with ε = 2⁵⁰ silently)."""
    from janssen.inference.sampler import StepSizeSearchError

    with pytest.raises(StepSizeSearchError, match="improper") as err:
        nuts_chain(lambda x: (0.0, np.zeros(2)), np.zeros(2), draws=10, tune=10,
                   rng=np.random.default_rng(0), inverse_mass=np.ones(2))
    assert err.value.step_size > 1e7


def test_a_start_without_a_finite_gradient_stops_the_search_at_zero():
    """A finite log density whose gradient is NaN at the start: no step, however small,
    gives a finite energy; the search halves down to 0 and raises (the old one returned
    2⁻⁵⁰ silently, and the chain sat there)."""
    from janssen.inference.sampler import StepSizeSearchError

    def f(x):
        return (0.0 if np.all(np.isfinite(x)) else -np.inf), np.full(1, np.nan)

    with pytest.raises(StepSizeSearchError, match="not finite or not continuous") as err:
        nuts_chain(f, np.zeros(1), draws=10, tune=10, rng=np.random.default_rng(0),
                   inverse_mass=np.ones(1))
    assert err.value.step_size == 0.0


def test_the_extra_subtree_checks_keep_a_100_dimensional_gaussian_efficient():
    """The generalised no-U-turn criterion checked across merged subtrees too (Stan
    PR 2800, "NUTS misses U-turns, runs in circles until max treedepth"). On 100 iid
    unit normals at a step size of 0.2, with the checks: trees of depth 4–5, ~23
    gradients a draw, ESS of x² 0.022 per gradient (seeds 1–4). With only the check
    between the trajectory's ends (the extra checks deleted from ``build`` and the
    transition): about a fifth of the trees run to the cap of 10, 220–285 gradients a
    draw, ESS of x² 0.0017–0.0023 per gradient. E[x²] = 1 stays right either way (the
    chain's target is unchanged); its Monte Carlo error per gradient is what fails."""
    d, eps = 100, 0.2

    def f(x):
        return -0.5 * float(x @ x), -x

    X, st, _ = nuts_chain(f, np.random.default_rng(11).standard_normal(d), draws=300,
                          tune=0, rng=np.random.default_rng(1), inverse_mass=np.ones(d),
                          step_size=eps)
    x2 = X**2
    ess = np.array([float(ess_bulk(x2[None, :, j])) for j in range(d)])
    gradients = int(st["n_steps"].sum())
    per_gradient = ess.mean() / gradients
    assert st["reached_max_treedepth"].sum() == 0, \
        f"{st['reached_max_treedepth'].sum()} of 300 trees ran to the depth cap"
    assert per_gradient > 0.01, (f"ESS of x² {per_gradient:.4f} per gradient "
                                 f"({gradients / 300:.0f} gradients a draw; 0.022 expected)")
    z = (x2.mean() - 1.0) / math.sqrt(2.0 / ess.sum())
    assert abs(z) < Z_FAIL, f"E[x²] = {x2.mean():.4f} against 1: {z:+.1f} MCSE"
