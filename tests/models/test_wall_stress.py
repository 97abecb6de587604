"""Wall normal stress ``σ_rr = K·σ_zz(H − z)`` (:func:`log_wall_stress`, DESIGN.md §7).

The reference integrates Janssen's slice balance ``dσ_zz/dh = ρg + ε(2p/R)σ_zz``,
``σ_zz(0) = 0``, with mpmath's ODE solver (Taylor series at high precision): it
shares only the constants with the code, not the closed form.
"""

import numpy as np
import pytest
from helpers.checks import check_grad
from helpers.references import mp, mpf
from janssen.models import PAPER
from janssen.models.janssen import log_janssen_force, log_wall_stress

R = PAPER.radius_m
RHO_G = PAPER.bulk_density_kg_m3 * PAPER.gravity_m_s2


def mp_wall_stress(height, sensor, K, p, direction):
    """``K·σ_zz(H − z)`` from the ODE, integrated in mpmath."""
    rho_g, slope = mpf(RHO_G), mpf(direction) * 2 * mpf(p) / mpf(R)
    with mp.workdps(30):
        sigma = mp.odefun(lambda h, s: rho_g + slope * s, 0, mpf(0))
        return mpf(K) * sigma(mpf(height) - mpf(sensor))


@pytest.mark.parametrize("direction", [1, -1])
def test_matches_the_integrated_slice_balance(direction):
    """log σ_rr agrees with the mpmath integration of the ODE to 1e-10 over sensor
    depths 1 mm … 30 cm and p = 0 … 0.5 (x = 2ph/R up to 17), both directions."""
    cases = [(0.077, 0.0, 1.08, 0.14), (0.077, 0.05, 1.08, 0.14), (0.077, 0.076, 0.9, 0.2),
             (0.3, 0.0, 1.2, 0.5), (0.05, 0.02, 1.0, 0.0), (0.1, 0.03, 0.5, 1e-9)]
    for h, z, K, p in cases:
        want = float(mp.log(mp_wall_stress(h, z, K, p, direction)))
        got = float(log_wall_stress(h, z, K=K, p=p, direction=direction))
        assert abs(got - want) <= 1e-10, (
            f"log σ_rr(H={h}, z={z}, K={K}, p={p}, ε={direction}) = {got!r}, "
            f"ODE {want!r}: off by {abs(got - want):.2e}")


@pytest.mark.parametrize("direction", [1, -1])
def test_at_the_piston_it_is_K_times_the_piston_force_over_the_area(direction):
    """σ_rr(z = 0) = K·F_ε(H)/(πR²) (eq. (1)), to 1e-12, from x = 0 exactly to 10⁴."""
    heights = np.array([0.005, 0.077, 1.0, 0.077, 0.077])
    p = np.array([0.14, 0.14, 0.14, 0.0, 1e4 * R / (2 * 0.077)])  # last: x = 10⁴
    with np.errstate(over="raise", invalid="raise", divide="raise"):
        got = log_wall_stress(heights, 0.0, K=1.08, p=p, direction=direction)
    want = (np.log(1.08) + log_janssen_force(heights, p=p, direction=direction)
            - np.log(np.pi * R**2))
    assert np.all(np.isfinite(got)), f"non-finite log σ_rr: {got}"
    miss = np.max(np.abs(got - want))
    assert miss <= 1e-12, f"σ_rr at the piston off K·F/(πR²) by {miss:.2e} in log"


def test_tiny_depth_is_hydrostatic():
    """A sensor 1 µm below the free surface reads K ρ g h (friction has not acted yet)."""
    got = log_wall_stress(0.077, 0.077 - 1e-6, K=1.08, p=0.14, direction=1)
    want = np.log(1.08 * RHO_G * 1e-6)
    assert abs(got - want) < 1e-5, f"log σ_rr at h = 1 µm off K ρ g h by {abs(got - want):.2e}"


@pytest.mark.parametrize("direction", [1, -1])
def test_gradient_matches_finite_differences(direction):
    """∂ log σ_rr / ∂(H, z, K, p) from PyTensor agree with finite differences."""
    check_grad(lambda height_m, sensor_height_m, K, p: log_wall_stress(
        height_m, sensor_height_m, K=K, p=p, direction=direction),
        {"height_m": np.array([0.077, 0.3]), "sensor_height_m": np.array([0.02, 0.1]),
         "K": np.array([1.08, 0.8]), "p": np.array([0.14, 0.0])}, h_floor=1e-3)
