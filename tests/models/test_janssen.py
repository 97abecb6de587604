"""Janssen force, eq. (1): against mpmath, in its limits, broadcast, inverted.

``F_ε = W(H)·(e^{εx} − 1)/(εx)``, ``x = 2pH/R``, ``W = ρgπR²H`` (DESIGN.md
§2). The mpmath reference (``helpers.references.mp_janssen``) is that formula at
``helpers.references.DPS`` digits; only the constants are shared with the code.
"""

import warnings

import numpy as np
import pytest
from helpers.checks import assert_rel, check_grad, run
from helpers.references import mp, mp_janssen, mp_weight, mpf
from janssen.models import PAPER, Constants
from janssen.models.janssen import (
    hydrostatic_weight,
    invert_janssen,
    janssen_argument,
    janssen_force,
    log_janssen_force,
    saturation_force,
)

RTOL = 1e-10  # the bound for the force and the log force

R = PAPER.radius_m
HEIGHTS = np.array([0.005, 0.02, 0.077, 0.3, 1.0, 5.0])  # m; 0.077 m = 4.3 R, the paper's
PRODUCTS = np.array([0.0, 1e-12, 1e-8, 1e-4, 0.01, 0.1, 0.1836, 0.5, 1.0])  # p = K·µ
GRID_H, GRID_P = np.meshgrid(HEIGHTS, PRODUCTS, indexing="ij")  # x from 0 to 556


def mp_log_force(h, p, direction):
    return mp.log(mp_janssen(h, p, direction))


@pytest.mark.parametrize("direction", [1, -1])
def test_force_matches_mpmath(direction):
    """F_ε agrees with the mpmath formula to 1e-10 relative over H = 5 mm … 5 m and
    p = 0 … 1 (x up to 556), for both directions."""
    ref = np.vectorize(lambda h, p: float(mp_janssen(h, p, direction)))(GRID_H, GRID_P)
    got = janssen_force(GRID_H, p=GRID_P, direction=direction)
    assert_rel(got, ref, RTOL, f"janssen_force(ε={direction})", where=list(zip(
        GRID_H.ravel(), GRID_P.ravel(), strict=True)))


@pytest.mark.parametrize("direction", [1, -1])
def test_log_force_matches_mpmath(direction):
    """log F_ε agrees with mpmath to 1e-10 (absolute in log F, i.e. relative in F)
    over the grid and at x = 10⁴, where F₊₁ itself overflows float64."""
    h = np.append(GRID_H.ravel(), [0.077, 1.0])
    p = np.append(GRID_P.ravel(), [1e4 * R / (2 * 0.077), 1e4 * R / 2])  # x = 10⁴
    ref = np.array([float(mp_log_force(a, b, direction)) for a, b in zip(h, p, strict=True)])
    with np.errstate(over="raise", invalid="raise", divide="raise"):
        got = log_janssen_force(h, p=p, direction=direction)
    miss = np.abs(got - ref)
    worst = int(np.argmax(miss))
    assert np.all(miss <= RTOL), (
        f"log_janssen_force(ε={direction}) missed by {miss[worst]:.2e} at H={h[worst]}, "
        f"p={p[worst]} (got {got[worst]!r}, mpmath {ref[worst]!r})")


def test_weight_and_argument_match_their_definitions():
    """W = ν ρ_bead g π R² H and x = 2pH/R, for the paper's and for changed constants."""
    custom = Constants(radius_m=0.025, compacity=0.6, bead_density_kg_m3=2500.0)
    for c in (PAPER, custom):
        assert_rel(hydrostatic_weight(HEIGHTS, constants=c),
                   [float(mp_weight(mpf(h), c)) for h in HEIGHTS], 1e-15, "W(H)")
        assert_rel(janssen_argument(HEIGHTS, p=0.18, constants=c),
                   2 * 0.18 * HEIGHTS / c.radius_m, 1e-15, "x = 2pH/R")
    assert_rel(janssen_force(0.077, p=0.18, constants=custom),
               float(mp_janssen(0.077, 0.18, 1, custom)), RTOL, "F with custom constants")


@pytest.mark.parametrize("direction", [1, -1])
def test_hydrostatic_limit(direction):
    """p → 0 gives W(H): exactly W at p = 0, and W·(1 + εx/2) to second order as p → 0."""
    w = hydrostatic_weight(HEIGHTS)
    at_zero = janssen_force(HEIGHTS, p=0.0, direction=direction)
    assert np.array_equal(at_zero, w), (
        f"F(p=0, ε={direction}) is not exactly W: off by {np.max(np.abs(at_zero / w - 1)):.2e}")
    log_f = log_janssen_force(HEIGHTS, p=0.0, direction=direction)
    assert np.all(log_f == np.log(w)), f"log F(p=0) − log W = {log_f - np.log(w)}"
    for p in (1e-300, 1e-12, 1e-8, 1e-5):
        x = janssen_argument(HEIGHTS, p=p)
        got = janssen_force(HEIGHTS, p=p, direction=direction) / w - 1
        miss = np.abs(got - direction * x / 2)
        assert np.all(miss <= x**2 / 6 * (1 + x) + 4e-16), (
            f"F/W − 1 at p={p}, ε={direction} is {got}, not εx/2 = {direction * x / 2} "
            f"(miss {miss.max():.2e})")


@pytest.mark.parametrize("h_over_r", [50.0, 100.0, 1e3, 1e5])
def test_upward_friction_saturates_at_rho_g_pi_r2_lambda(h_over_r):
    """ε = −1 for a tall column: F₋₁ = ρgπR²λ·(1 − e^{−x}) → ρgπR²λ, λ = R/(2p)."""
    p = 0.1836
    h = h_over_r * R
    sat = saturation_force(p=p)
    ref_sat = float(mp_weight(mp.mpf(1)) * mpf(R) / (2 * mpf(p)))
    assert_rel(sat, ref_sat, 1e-14, "saturation_force = ρgπR²·R/(2p)")
    x = janssen_argument(h, p=p)
    f = janssen_force(h, p=p, direction=-1)
    assert_rel(f, sat * -np.expm1(-x), 1e-13, f"F₋₁ at H/R={h_over_r} vs sat·(1−e^(−x))")
    if x > 40:
        assert_rel(f, sat, 1e-15, f"F₋₁ at H/R={h_over_r} (x={x:.0f}) vs saturation")


def test_downward_friction_grows_exponentially():
    """ε = +1: F₊₁ = ρgπR²λ·(eˣ − 1), so log F₊₁ − log F₋₁ = x exactly (1e-12) and
    F₊₁ grows by e per screening length λ once x is large."""
    p = 0.1836
    h = np.linspace(0.005, 1.5, 40)  # x up to 30.6
    x = janssen_argument(h, p=p)
    up, down = janssen_force(h, p=p, direction=1), janssen_force(h, p=p, direction=-1)
    assert_rel(up, saturation_force(p=p) * np.expm1(x), 1e-13, "F₊₁ vs ρgπR²λ(eˣ−1)")
    assert_rel(np.log(up) - np.log(down), x, 1e-12, "log F₊₁ − log F₋₁ vs x")
    lam = R / (2 * p)
    ratio = janssen_force(h[-1] + lam, p=p) / janssen_force(h[-1], p=p)
    assert_rel(ratio, np.e, 1e-12, "growth over one λ at x = 30")


@pytest.mark.parametrize("fn", [log_janssen_force, janssen_force], ids=lambda f: f.__name__)
def test_broadcast_batch_equals_loop_and_numpy(fn, input_kind):
    """H (6,1,1) × p (1,9,1) × ε (1,1,2) broadcast to (6,9,2); equal to a scalar loop and,
    for every input type (ndarray, TensorConstant, TensorVariable), to NumPy (1e-13)."""
    h, p = HEIGHTS[:, None, None], PRODUCTS[None, :, None]
    eps = np.array([1.0, -1.0])[None, None, :]
    batched = run(lambda height_m, p, direction: fn(height_m, p=p, direction=direction),
                  input_kind, {"height_m": h, "p": p, "direction": eps})
    assert batched.shape == (6, 9, 2), f"broadcast shape {batched.shape}"
    looped = np.empty((6, 9, 2))
    for i, j, k in np.ndindex(looped.shape):
        looped[i, j, k] = fn(float(h[i, 0, 0]), p=float(p[0, j, 0]),
                             direction=float(eps[0, 0, k]))
    assert_rel(batched, looped, 1e-13, f"{fn.__name__} batched ({input_kind}) vs loop")


@pytest.mark.parametrize("fn", [hydrostatic_weight, saturation_force, janssen_argument],
                         ids=lambda f: f.__name__)
def test_simple_forward_functions_on_every_input_type(fn, input_kind):
    """W(H), ρgπR²λ and x give NumPy's values on every input type."""
    calls = {
        hydrostatic_weight: (lambda height_m: hydrostatic_weight(height_m), {"height_m": HEIGHTS}),
        saturation_force: (lambda p: saturation_force(p=p), {"p": PRODUCTS[1:]}),
        janssen_argument: (lambda height_m, p: janssen_argument(height_m, p=p),
                           {"height_m": HEIGHTS[:, None], "p": PRODUCTS[None, :]}),
    }
    call, args = calls[fn]
    assert_rel(run(call, input_kind, args), call(**args), 1e-15, f"{fn.__name__} {input_kind}")


def test_simple_forward_function_gradients_match_finite_differences():
    """W(H), x(H, p) and ρgπR²λ(p) differentiate correctly (1e-6)."""
    check_grad(lambda height_m: hydrostatic_weight(height_m), {"height_m": HEIGHTS[:3]})
    check_grad(lambda height_m, p: janssen_argument(height_m, p=p),
               {"height_m": HEIGHTS[:3], "p": PRODUCTS[4:7]}, h_floor=0.0)
    check_grad(lambda p: saturation_force(p=p), {"p": PRODUCTS[4:7]}, h_floor=0.0)


@pytest.mark.parametrize("direction", [1, -1])
def test_log_force_gradient_matches_finite_differences(direction):
    """∂ log F/∂H and ∂ log F/∂p match central differences (1e-6), from p = 0 exactly
    (where ∂ log F/∂p = εH/R) to x = 10⁴. A saturated column (ε = −1, large x) has
    ∂ log F/∂H ≈ 0 by cancellation, where FD is rounding noise of order
    ε_mach·|log F|/h: with h = 10⁻⁵ H that is ~10⁻⁹, under the absolute 1e-8 (at
    h = 10⁻⁶ H it was ~1.3e-8, and the last bit of log F decided the test)."""
    h = np.array([0.005, 0.077, 0.077, 0.3, 0.077, 1.0])
    p = np.array([0.0, 1e-9, 0.1836, 0.5, 1e4 * R / (2 * 0.077), 1e4 * R / 2])
    report = check_grad(lambda height_m, p: log_janssen_force(height_m, p=p,
                                                              direction=direction),
                        {"height_m": h, "p": p}, rtol=1e-6, atol=1e-8,
                        h_rel={"height_m": 1e-5, "p": 1e-6},
                        h_floor={"height_m": 0.0, "p": 1e-3})
    slope_at_zero = np.diag(report["p"][0])[0]
    assert_rel(slope_at_zero, direction * h[0] / R, 1e-12, "∂ log F/∂p at p = 0")


def test_force_gradient_matches_finite_differences():
    """∂F/∂H, ∂F/∂p of F = W·exprel(εx) match central differences (1e-6), both ε
    (absolute 1e-8 N/m for ∂F₋₁/∂H ≈ 0 of a saturated column)."""
    h = np.array([0.005, 0.077, 0.3, 0.077, 1.0])
    p = np.array([0.0, 0.1836, 0.5, 0.1836, 0.5])
    eps = np.array([1.0, 1.0, 1.0, -1.0, -1.0])
    check_grad(lambda height_m, p, direction: janssen_force(height_m, p=p,
                                                            direction=direction),
               {"height_m": h, "p": p, "direction": eps}, wrt=["height_m", "p"],
               rtol=1e-6, atol=1e-8, h_rel=1e-6, h_floor={"height_m": 0.0, "p": 1e-3})


@pytest.mark.parametrize("direction", [1, -1])
def test_invert_round_trips_the_force(direction):
    """invert_janssen(janssen_force(H, p)) = p for both ε: to 1e-12 relative in
    x = 2pH/R, plus an absolute 8 ulp in x (near p = 0 the force only carries x
    to its rounding: F/W − 1 ≈ εx/2), and exactly 0 at p = 0."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a valid force must invert without a warning
        force = janssen_force(GRID_H, p=GRID_P, direction=direction)
        p_back = invert_janssen(force, GRID_H, direction=direction)
    x, x_back = janssen_argument(GRID_H, p=GRID_P), janssen_argument(GRID_H, p=p_back)
    miss = np.abs(x_back - x)
    bad = ~(miss <= 1e-12 * x + 8 * np.finfo(float).eps)
    assert not bad.any(), (
        f"ε={direction}: p did not round-trip at H={GRID_H[bad]}, p={GRID_P[bad]}: "
        f"got {p_back[bad]} (x miss {miss[bad]})")
    assert np.all(p_back[GRID_P == 0] == 0), f"p = 0 came back as {p_back[GRID_P == 0]}"


@pytest.mark.parametrize("direction", [1, -1])
def test_force_round_trips_through_the_inverse(direction):
    """janssen_force(invert_janssen(F)) = F (1e-12) for forces across the attainable range:
    F/W from 1 to 1e200 for ε = +1 and from 1e-4 to 1 for ε = −1 (up to x = 10⁴)."""
    h = 0.077
    w = hydrostatic_weight(h)
    ratio = np.logspace(0, 200, 41) if direction == 1 else np.logspace(-4, 0, 41)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        p = invert_janssen(ratio * w, h, direction=direction)
    assert np.all(np.isfinite(p) & (p >= 0)), f"no p for F/W = {ratio[~np.isfinite(p)]}"
    assert_rel(janssen_force(h, p=p, direction=direction), ratio * w, 1e-12,
               f"F after the inverse, ε={direction}", where=ratio)


def test_invert_gives_nan_where_no_friction_gives_that_force():
    """No p ≥ 0 gives F < W pushing up (ε = +1), F > W pulling down (ε = −1), F ≤ 0 or
    F = inf: those rows are NaN, the rest of the batch is unaffected."""
    h = 0.077
    w = hydrostatic_weight(h)
    force = np.array([0.5 * w, 2 * w, w, 0.0, -1.0, np.inf, 2 * w, 0.5 * w])
    eps = np.array([1, -1, 1, 1, -1, 1, 1, -1])
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # log of F ≤ 0 may warn
        p = invert_janssen(force, h, direction=eps)
    want_nan = np.array([True, True, False, True, True, True, False, False])
    assert np.array_equal(np.isnan(p), want_nan), f"NaN pattern {np.isnan(p)} != {want_nan}"
    assert p[2] == 0.0, f"F = W should give p = 0, got {p[2]}"
    assert_rel(janssen_force(h, p=p[6:], direction=eps[6:]), force[6:], 1e-12,
               "valid rows beside NaN rows")


def test_invert_broadcasts_like_its_inputs():
    """F (3,1) against H (1,4): p has shape (3,4) and each entry equals the scalar inverse."""
    h = np.array([0.02, 0.077, 0.3, 1.0])[None, :]
    force = np.array([1.5, 3.0, 6.0])[:, None] * hydrostatic_weight(h)
    p = invert_janssen(force, h)
    assert p.shape == (3, 4), f"shape {p.shape}"
    looped = np.vectorize(lambda f, hh: float(invert_janssen(f, hh)))(force, h)
    assert_rel(p, looped, 1e-14, "batched vs looped invert_janssen")
