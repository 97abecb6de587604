"""Column stick-slip as one generative model: strength scatter, then the root (issue 29, item 7).

What these tests prove:

- the likelihood is the density of what ``janssen simulate stickslip --noise`` draws:
  ε = log F_max − log S(t) of simulated cycles is N(0, σ) truncated at the threshold
  of sticking ε_min (KS), the histogram of log F_max follows φ(ε(y)/σ)/σ · J(y) (χ²; a
  missing Jacobian fails it), and the steady fraction is Φ(ε_min/σ) (binomial), at a
  velocity far below the transition and at two near it (on both sides of V_c);
- ε_min (the steady rows' threshold) equals an independent minimisation of log(F_min +
  kVt) − log S(t) (scipy) from 1 nm/s to 100 µm/s, is 0 at V_c, its loop's gradient and
  the Op's equal finite differences, and it has its edges (no aging: S constant);
- the log Jacobian's continuation below its floor is C¹ at the floor, finite and
  without NaN gradients past the slip branch, and the exact one is −∞ there;
- the likelihood fitted to a simulated transition file has no divergence and covers
  the truth (a few seconds).
"""

import math

import numpy as np
import pandas as pd
import pytest
from helpers.checks import check_grad, chi2_against_density
from janssen.inference.simulation import simulate
from janssen.models.constants import PAPER
from janssen.models.stick import (
    JACOBIAN_FLOOR,
    column_log_jacobian,
    log_strength,
    margin_rows,
    solve_peak_gap,
)
from scipy import optimize, stats

K, MU0, BETA, FMIN, H = 1.08, 0.125, 0.018, 6.92, 0.077
#: V_c of these parameters (an independent solve, issue 29): max g = 0 at ε = 0.
V_C = 4.38905


def _cycles(velocity, n, *, sigma, seed):
    """``n`` cycles of one design row (F_min exact: a design column) from simulate."""
    design = pd.DataFrame({"velocity_um_s": [velocity] * n, "height_mm": H * 1e3,
                           "force_min_N": FMIN})
    return simulate("stickslip", design, params={"K": K, "mu_s0": MU0, "beta_s": BETA},
                    noise_rel=sigma, seed=seed)


def _epsilon(log_fmax, velocity):
    f = np.exp(log_fmax)
    t = (f - FMIN) / (PAPER.stiffness_N_m * velocity * 1e-6)
    eps = log_fmax - log_strength(t, height_m=H, p_s0=K * MU0, q_s=K * BETA)
    log_j = column_log_jacobian(t, f / (f - FMIN), height_m=H, p_s0=K * MU0, q_s=K * BETA)
    return eps, log_j


@pytest.mark.parametrize("velocity", [0.1, 4.3, 4.45])  # far below, and either side of V_c
def test_the_likelihood_is_the_density_of_what_simulate_draws(velocity):
    """simulate scatters the strength (ε ~ N(0, σ)) and solves the root; the likelihood
    reads ε back at t = (F_max − F_min)/(kV) with the Jacobian, and gives a steady row
    Φ(ε_min/σ). At 4.3 and 4.45 µm/s (ε_min/σ ≈ −0.05 and +0.06) about half the rows
    stick and the Jacobian ranges down to 0: the old model's simulate decided the
    regime from ε = 0 (all rows stick at 4.3, none at 4.45)."""
    sigma, n = 0.01, 40000
    table = _cycles(velocity, n, sigma=sigma, seed=5)
    eps_min = float(margin_rows(velocity, FMIN, H, K * MU0, K * BETA)[0])
    steady = int((table["regime"] == "steady").sum())
    p_steady = stats.norm.cdf(eps_min / sigma)
    z = (steady - n * p_steady) / math.sqrt(n * p_steady * (1 - p_steady) + 1e-300)
    assert abs(z) < 4 or (p_steady < 1e-9 and steady == 0), (
        f"V = {velocity}: {steady} of {n} rows steady, the model's Φ(ε_min/σ) gives "
        f"{n * p_steady:.1f} (z = {z:.1f})")
    cycles = table[table["regime"] == "stick-slip"]
    y = np.log(cycles["force_max_N"].to_numpy())
    eps, log_j = _epsilon(y, velocity)
    assert np.all(eps >= eps_min - 1e-9), "a simulated cycle below the threshold of sticking"
    tail = stats.norm.sf(eps_min / sigma)
    ks = stats.kstest(eps / sigma, lambda u: (stats.norm.cdf(u) - stats.norm.cdf(
        eps_min / sigma)) / tail)
    assert ks.pvalue > 1e-3, f"V = {velocity}: ε/σ not truncated N(0, 1): KS p = {ks.pvalue:.2g}"
    edges = np.quantile(y, np.linspace(0, 1, 31))
    grid = np.linspace(edges[0], edges[-1], 60001)
    eps_grid, log_j_grid = _epsilon(grid, velocity)
    density = stats.norm.pdf(eps_grid, scale=sigma) * np.exp(log_j_grid)
    # the density integrates to P(stick) = 1 − Φ(ε_min/σ): the likelihood's two parts
    # are one distribution
    total = np.trapezoid(density, grid)
    assert total <= tail * (1 + 1e-3), (total, tail)
    chi2, dof, p = chi2_against_density(y, grid, density, edges)
    assert p > 1e-3, (f"V = {velocity}: log F_max histogram off the likelihood's density, "
                      f"χ² = {chi2:.1f} on {dof} dof (p = {p:.2g})")
    if velocity > 4:
        assert np.exp(log_j).min() < 0.05, "the near-tangent rows should test the Jacobian"


def _reference_margin(v, fmin, h, p0, q):
    def h_of(u):
        load = fmin + PAPER.stiffness_N_m * v * 1e-6 * math.exp(u)
        return math.log(load) - float(log_strength(math.exp(u), height_m=h, p_s0=p0, q_s=q))

    grid = np.linspace(math.log(1e-12), math.log(1e12), 481)
    u0 = grid[int(np.argmin([h_of(u) for u in grid]))]
    res = optimize.minimize_scalar(h_of, bounds=(u0 - 0.2, u0 + 0.2), method="bounded",
                                   options={"xatol": 1e-11})
    return min(res.fun, h_of(u0))


@pytest.mark.parametrize("velocity", [1e-3, 0.005, 1.0, V_C, 10.0, 100.0])
def test_the_threshold_of_sticking_against_an_independent_minimisation(velocity):
    """ε_min = min_t log(F_min + kVt) − log S(t), from the loop (compiled and
    interpreted) and from scipy's bounded minimisation after a grid; 0 at V_c."""
    got = margin_rows(velocity, FMIN, H, K * MU0, K * BETA)[0]
    interpreted = margin_rows(velocity, FMIN, H, K * MU0, K * BETA, compiled=False)[0]
    want = _reference_margin(velocity, FMIN, H, K * MU0, K * BETA)
    assert abs(got - want) < 1e-10, (velocity, float(got), want)
    assert got == interpreted
    if velocity == V_C:
        # max g = 0 at V_c: the strength at ε = 0 just catches the load
        gap = solve_peak_gap(velocity_um_s=V_C, force_min_N=FMIN, height_m=H,
                             p_s0=K * MU0, q_s=K * BETA)[1]
        assert abs(got) < 1e-6 and abs(gap) < 1e-5, (float(got), float(gap))


def test_the_threshold_at_its_edges():
    """No aging (q = 0): S is constant and the minimum is at t → 0, ε_min = log(F_min/S);
    far above the transition ε_min > 0, far below < 0; every value finite."""
    s0 = float(np.exp(log_strength(1.0, height_m=H, p_s0=K * MU0, q_s=0.0)))
    got = float(margin_rows(1.0, FMIN, H, K * MU0, 0.0)[0])
    assert abs(got - math.log(FMIN / s0)) < 1e-9, (got, math.log(FMIN / s0))
    v = np.logspace(-3, 3, 25)
    eps, jac = margin_rows(v, FMIN, H, K * MU0, K * BETA)
    assert np.all(np.isfinite(eps)) and np.all(np.isfinite(jac))
    assert np.all(np.diff(eps) > 0), "a faster drive must need a stronger strength to stick"


def test_the_threshold_gradient_equals_finite_differences():
    """The loop's envelope-theorem Jacobian and the Op's gradient, against finite
    differences in (V, F_min, H, p_s0, q_s)."""
    from janssen.models.stick_ops import strength_margin_tensor

    point = {"velocity_um_s": np.array([0.01, 1.0, 4.0, 20.0]), "force_min_N": np.array(
        [6.9, 7.0, 6.8, 6.92]), "height_m": np.array([0.077, 0.05, 0.077, 0.1]),
             "p_s0": np.array([0.135, 0.13, 0.14, 0.135]),
             "q_s": np.array([0.0194, 0.01, 0.03, 0.0194])}
    check_grad(lambda **kw: strength_margin_tensor(**kw), point, rtol=1e-6)
    x = [point[k] for k in point]
    _, jac = margin_rows(*x)
    for i in range(5):
        h = 1e-6 * np.abs(x[i])
        up, down = list(x), list(x)
        up[i], down[i] = x[i] + h, x[i] - h
        fd = (margin_rows(*up)[0] - margin_rows(*down)[0]) / (2 * h)
        np.testing.assert_allclose(jac[i], fd, rtol=1e-5, atol=1e-9, err_msg=f"input {i}")


def test_the_log_jacobian_continuation_and_its_edges():
    """Above the floor the exact log J; at the floor C¹; past the slip branch (J ≤ 0)
    finite with a finite gradient (the exact one is −∞ there); equal on NumPy and
    PyTensor."""
    import pytensor
    import pytensor.tensor as pt

    kw = dict(height_m=H, p_s0=K * MU0, q_s=K * BETA)
    t = 2.0
    # J = 1 − a·ratio: the ratio at which J equals the floor, and around it
    a = 1.0 - float(np.exp(column_log_jacobian(t, 1.0, **kw)))
    at_floor = (1.0 - JACOBIAN_FLOOR) / a
    ratios = np.array([at_floor * (1 - 1e-7), at_floor, at_floor * (1 + 1e-7), 1.2 / a,
                       5.0 / a])
    exact = column_log_jacobian(t, ratios, **kw)
    continued = column_log_jacobian(t, ratios, floor=JACOBIAN_FLOOR, **kw)
    assert exact[0] == continued[0] and np.isfinite(continued).all()
    assert np.all(exact[3:] == -np.inf), exact
    assert abs(continued[1] - math.log(JACOBIAN_FLOOR)) < 1e-6
    slope_above = (continued[1] - continued[0]) / (ratios[1] - ratios[0])
    slope_below = (continued[2] - continued[1]) / (ratios[2] - ratios[1])
    assert abs(slope_above / slope_below - 1) < 1e-4, (slope_above, slope_below)
    r, q = pt.dvector("r"), pt.dscalar("q")
    out = column_log_jacobian(t, r, height_m=H, p_s0=K * MU0, q_s=q, floor=JACOBIAN_FLOOR)
    f = pytensor.function([r, q], [out, pt.grad(out.sum(), [r, q])[0],
                                   pt.grad(out.sum(), q)])
    value, g_r, g_q = f(ratios, K * BETA)
    np.testing.assert_allclose(value, continued, rtol=1e-12)
    assert np.all(np.isfinite(g_r)) and np.isfinite(g_q), (g_r, g_q)


def test_the_log_jacobian_gradient_is_finite_far_from_the_data():
    """The compiled (rewritten) gradient of the continued log J is finite on a grid far
    past any data: stick times 10⁻² … 10⁶ s, F_max/(F_max − F_min) 1 … 10⁸, K·µs0 0.1 … 3,
    K·βs 0 … 100, where a leapfrog step of an early tuning phase may go. (With the
    1/expm1 cap at 700 the gradient was NaN at K·βs = 19, t = 10⁴ s, ratio 10⁸: the
    overflow of expm1² that EXPM1_CAP now prevents, models/special.py.)"""
    import pytensor
    import pytensor.tensor as pt

    t, r, p0, q = pt.dvector("t"), pt.dvector("r"), pt.dscalar("p0"), pt.dscalar("q")
    out = column_log_jacobian(t, r, height_m=H, p_s0=p0, q_s=q, floor=JACOBIAN_FLOOR).sum()
    f = pytensor.function([t, r, p0, q], [out, *pt.grad(out, [t, r, p0, q])])
    times, ratios = np.meshgrid(np.logspace(-2, 6, 9), np.logspace(0, 8, 9))
    bad = []
    for p_s0 in (0.1, 1.0, 3.0):
        for q_s in (0.0, 0.02, 1.0, 5.0, 10.0, 19.0, 30.0, 100.0):
            values = f(times.ravel(), ratios.ravel(), p_s0, q_s)
            if not all(np.all(np.isfinite(v)) for v in values):
                bad.append((p_s0, q_s))
    assert not bad, f"non-finite log J or gradient at (K·µs0, K·βs) = {bad}"


def test_a_simulated_transition_file_fits_without_divergences(tmp_path):
    """The bundled transition design simulated at the paper-like truth (seed 11): the
    default NUTS fit has no divergence (the exact log J's wall gave 33–68) and its 94 %
    intervals hold K·µs0, K·βs and the level."""
    from janssen.data import path as data_path
    from janssen.inference.fitting import fit
    from janssen.inference.loading import load_dataset
    from janssen.inference.simulation import read_design

    truth = {"K": K, "mu_s0": MU0, "beta_s": BETA, "f_min": FMIN, "f_min_slope": 0.0,
             "sigma_f_min": 0.03}
    design = read_design(data_path("designs/stickslip_transition.csv"))
    table = simulate("stickslip", design, params=truth, noise_rel=0.01, seed=11)
    path = tmp_path / "transition.csv"
    table.to_csv(path, index=False, na_rep="")
    result = fit([load_dataset(path)], seed=0)
    assert result.diagnostics["divergences"] == 0, result.diagnostics
    for name, value in (("p_s0", K * MU0), ("q_s", K * BETA), ("f_min", FMIN)):
        s = result.summary[name]
        assert s["ci_low"] <= value <= s["ci_high"], (
            f"{name} = {value} outside its 94 % interval [{s['ci_low']:.5g}, "
            f"{s['ci_high']:.5g}]")
