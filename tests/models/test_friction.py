"""Friction laws (DESIGN.md §2): values, invariants, the paper's numbers, gradients.

    µd(V, RH) = µd_ref + b·log10(V/V_ref) + c_rh·(RH − RH_ref)
    µs(t)     = µs0 + βs·log10(t / 1 s)
    α         = 2·log10(e)·H·K·βs / R
    µs        = tan θ
"""

import math

import numpy as np
import pytest
from helpers.checks import assert_rel, check_grad, run
from helpers.references import mp, mpf
from janssen.models import PAPER, Constants
from janssen.models.friction import aging_exponent, mu_dynamic, mu_from_tilt, mu_static_aged
from janssen.models.special import dlog_exprel
from janssen.models.stick import strength

V = np.logspace(-3, 2, 11)  # µm/s, 1 nm/s to 100 µm/s
RH = np.array([3.0, 40.0, 53.0, 72.0])  # %


def test_mu_dynamic_values_match_the_law():
    """µd = µ_ref + b log10(V/V_ref) + c_rh (RH − RH_ref) on a V × RH grid (mpmath, 1e-14)."""
    mu_ref, b, c_rh = 0.13, 0.027, 4e-4
    got = mu_dynamic(V[:, None], RH[None, :], mu_ref=mu_ref, b=b, c_rh=c_rh)
    ref = np.array([[float(mpf(mu_ref) + mpf(b) * mp.log10(mpf(v)) + mpf(c_rh) * (mpf(r) - 40))
                     for r in RH] for v in V])
    assert_rel(got, ref, 1e-14, "mu_dynamic")


def test_mu_dynamic_reference_point_and_slopes():
    """At V_ref and RH_ref µd = µ_ref exactly; +b per decade of V; +c_rh per % RH;
    rh=None means RH_ref; V_ref and RH_ref come from the constants."""
    kw = {"mu_ref": 0.13, "b": 0.027, "c_rh": 4e-4}
    assert mu_dynamic(1.0, 40.0, **kw) == 0.13, "µd(V_ref, RH_ref) != µ_ref"
    assert mu_dynamic(1.0, **kw) == 0.13, "µd(V_ref) without RH != µ_ref"
    assert_rel(mu_dynamic(100.0, **kw) - mu_dynamic(10.0, **kw), 0.027, 1e-12, "per decade")
    assert_rel(mu_dynamic(1.0, 41.0, **kw) - mu_dynamic(1.0, 40.0, **kw), 4e-4, 1e-9, "per %")
    assert_rel(mu_dynamic(V, **kw), mu_dynamic(V, 40.0, **kw), 0.0, "rh=None vs RH_ref")
    moved = Constants(v_ref_um_s=16.0, rh_ref_pct=42.0)
    assert mu_dynamic(16.0, 42.0, **kw, constants=moved) == 0.13, "custom V_ref, RH_ref"


def test_mu_dynamic_paper_velocity_strengthening():
    """The paper's column: µd(16) = 0.130 and b = 1.2e-2 per decade give µd(100 µm/s) =
    0.1395, inside the published 0.135 ± 0.005."""
    mu_100 = mu_dynamic(100.0, mu_ref=0.130, b=1.2e-2,
                        constants=Constants(v_ref_um_s=16.0))
    assert abs(mu_100 - 0.135) <= 0.005, f"µd(100 µm/s) = {mu_100:.4f}, paper 0.135 ± 0.005"
    assert_rel(mu_100, 0.130 + 1.2e-2 * math.log10(100 / 16), 1e-15, "µd(100 µm/s)")


def test_mu_static_aged_at_one_second_and_per_decade():
    """µs(t = 1 s) = µs0 exactly; each decade of stick time adds βs."""
    assert mu_static_aged(1.0, mu_s0=0.17, beta_s=0.018) == 0.17, "µs(1 s) != µs0"
    t = np.logspace(-2, 6, 9)
    got = mu_static_aged(t, mu_s0=0.17, beta_s=0.018)
    assert_rel(got, 0.17 + 0.018 * np.arange(-2, 7), 1e-14, "µs0 + βs·log10 t")
    assert_rel(np.diff(got), 0.018, 1e-12, "µs per decade")


def test_aging_exponent_formula_with_the_papers_numbers():
    """α = 2 log10(e) H K βs / R; with H = 4.3 R (7.7 cm), K = 1.08, βs = 1.8e-2 it is
    0.0726, well inside the concave regime α < 1."""
    h = 4.3 * PAPER.radius_m
    alpha = aging_exponent(h, K=1.08, beta_s=0.018)
    ref = float(2 * mp.log10(mp.e) * mpf(4.3) * mpf(1.08) * mpf(0.018))
    assert_rel(alpha, ref, 1e-14, "α for the paper's column")
    assert abs(alpha - 0.0726) < 5e-5, f"α = {alpha:.5f}, expected ≈ 0.0726"
    # Last decade of the paper (βs ≈ 6e-2): still α < 1.
    last = aging_exponent(h, K=1.08, beta_s=0.06)
    assert last < 1, f"α = {last:.3f} with βs = 6e-2 leaves the concave regime"


def test_aging_exponent_is_the_local_power_law_of_a_tall_columns_strength():
    """d ln S/d ln t = α·dlog_exprel(x) exactly, → α as the column grows (x ≫ 1): the
    exponent the stick solver's concavity rests on."""
    k_mu_s0, k_beta_s = 1.08 * 0.17, 1.08 * 0.018
    for h_over_r in (4.3, 50.0, 1000.0):
        h = h_over_r * PAPER.radius_m
        t = 100.0
        s_lo, s_hi = (strength(t * f, height_m=h, p_s0=k_mu_s0, q_s=k_beta_s)
                      for f in (1 - 1e-6, 1 + 1e-6))
        local = (np.log(s_hi) - np.log(s_lo)) / (np.log1p(1e-6) - np.log1p(-1e-6))
        alpha = aging_exponent(h, K=1.0, beta_s=k_beta_s)
        x = 2 * (k_mu_s0 + k_beta_s * 2) * h / PAPER.radius_m
        assert_rel(local, alpha * dlog_exprel(x), 1e-7, f"local exponent at H/R={h_over_r}")
    assert abs(local / alpha - 1) < 3e-3, f"H/R=1000: local exponent {local} vs α {alpha}"


def test_mu_from_tilt():
    """µs = tan θ: the tripod sliding at atan(0.17) gives 0.17; 45° gives 1; 0° gives 0."""
    theta = math.degrees(math.atan(0.17))
    assert_rel(mu_from_tilt(theta), 0.17, 1e-15, "µs at θ = atan(0.17)")
    assert_rel(mu_from_tilt(45.0), 1.0, 1e-15, "µs at 45°")
    assert mu_from_tilt(0.0) == 0.0, f"µs at 0° = {mu_from_tilt(0.0)!r}"
    theta = np.linspace(1.0, 30.0, 30)
    ref = [float(mp.tan(mpf(t) * mp.pi / 180)) for t in theta]
    assert_rel(mu_from_tilt(theta), ref, 1e-14, "tan θ vs mpmath")


CALLS = {
    "mu_dynamic": (lambda velocity_um_s, rh_pct, mu_ref, b, c_rh: mu_dynamic(
        velocity_um_s, rh_pct, mu_ref=mu_ref, b=b, c_rh=c_rh),
        {"velocity_um_s": V[:, None], "rh_pct": RH[None, :], "mu_ref": 0.13, "b": 0.027,
         "c_rh": 4e-4}),
    "mu_static_aged": (lambda stick_time_s, mu_s0, beta_s: mu_static_aged(
        stick_time_s, mu_s0=mu_s0, beta_s=beta_s),
        {"stick_time_s": np.logspace(-2, 6, 9), "mu_s0": np.array([0.15, 0.17, 0.19])[:, None],
         "beta_s": 0.018}),
    "aging_exponent": (lambda height_m, K, beta_s: aging_exponent(height_m, K=K, beta_s=beta_s),
                       {"height_m": np.array([0.02, 0.077, 0.3]), "K": 1.08,
                        "beta_s": np.array([0.011, 0.018, 0.06])[:, None]}),
    "mu_from_tilt": (lambda tilt_deg: mu_from_tilt(tilt_deg),
                     {"tilt_deg": np.linspace(0.0, 40.0, 9)}),
}


@pytest.mark.parametrize("name", list(CALLS))
def test_every_input_type_gives_the_numpy_values(name, input_kind):
    """ndarray, TensorConstant and TensorVariable inputs give NumPy's values (1e-15) and
    the broadcast batch equals a loop over scalars."""
    call, args = CALLS[name]
    got = run(call, input_kind, args)
    want = call(**args)
    assert_rel(got, want, 1e-15, f"{name} on {input_kind}")
    shape = np.broadcast_shapes(*(np.shape(a) for a in args.values()))
    assert got.shape == shape, f"{name}: shape {got.shape} != broadcast shape {shape}"
    flat = {k: np.broadcast_to(v, shape) for k, v in args.items()}
    looped = np.array([call(**{k: float(v[i]) for k, v in flat.items()})
                       for i in np.ndindex(shape)]).reshape(shape)
    assert_rel(got, looped, 1e-15, f"{name} batched vs loop")


@pytest.mark.parametrize("name", list(CALLS))
def test_gradients_match_finite_differences(name):
    """Every friction law differentiates correctly in all its arguments (1e-6)."""
    call, args = CALLS[name]
    args = {k: np.ravel(v)[:3] if np.ndim(v) else v for k, v in args.items()}
    if name == "mu_from_tilt":
        args = {"tilt_deg": np.array([1.0, 9.7, 40.0])}
    check_grad(call, args, rtol=1e-6, atol=1e-12, h_rel=1e-5)
