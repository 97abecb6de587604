"""The model holds only what the data inform; its log density is finite and
differentiable at the start for every bundled dataset (no sampling here)."""

import numpy as np
import pandas as pd
import pytest
from helpers import datasets as sd
from janssen.data import DATA_DIR
from janssen.inference.loading import load_dataset, load_datasets
from janssen.models.priors import DEFAULT_PRIORS, RATIONALE
from janssen.models.scenes import build_model, held_parameters


def held(paths, **kw):
    return held_parameters(load_datasets(paths), **kw)


def test_column_at_one_velocity_has_no_b_and_no_humidity_slope(tmp_path):
    assert held([sd.column_heights(tmp_path)]) == ["K", "mu_d_ref", "sigma_column"]


def test_column_over_velocity_and_rh_holds_b_and_c_rh(tmp_path):
    assert held([sd.column_velocity(tmp_path)]) == ["K", "mu_d_ref", "b", "c_rh",
                                                    "sigma_column"]


def test_per_point_force_sd_replaces_the_noise_parameter(tmp_path):
    path = sd.column_heights(tmp_path, extra={"force_sd_N": 0.01})
    assert "sigma_column" not in held([path])


def test_slider_at_one_velocity_has_no_b_slider(tmp_path):
    frame = pd.DataFrame({"velocity_um_s": [1.0] * 5, "mu": [0.1, 0.11, 0.1, 0.09, 0.1]})
    path = sd.write(tmp_path, "s.csv", frame)
    assert held([path]) == ["mu_ref_slider", "sigma_slider"]


def test_stickslip_at_one_velocity_has_no_aging_rate(tmp_path):
    path = sd.stickslip(tmp_path, velocities=np.full(4, 0.1))
    assert "beta_s" not in held([path])
    assert "beta_s" in held([sd.stickslip(tmp_path, name="many.csv")])


def test_tripod_alone_has_no_K_and_static_janssen_brings_it(tmp_path):
    assert held([sd.tripod(tmp_path)]) == ["mu_s_static", "sigma_tilt"]
    both = held([sd.tripod(tmp_path), sd.static_janssen(tmp_path)])
    assert both[0] == "K" and "mu_s_static" in both and "sigma_static" in both


def test_mu_s_static_prior_is_described_as_the_weak_prior_it_is():
    """The rationale printed by janssen check gave the paper's ± 0.005 as if it were the
    prior; the prior's sd is 0.1 (weak: the tripod data decide, DESIGN.md §4)."""
    sigma = DEFAULT_PRIORS["mu_s_static"].args["sigma"]
    text = RATIONALE["mu_s_static"]
    assert f"sd {sigma:g}" in text and "weak" in text, (sigma, text)


def test_joint_fit_shares_one_K(tmp_path):
    names = held([sd.column_heights(tmp_path), sd.stickslip(tmp_path),
                  sd.static_janssen(tmp_path)])
    assert names.count("K") == 1
    assert {"mu_d_ref", "mu_s0", "beta_s", "mu_s_static"} <= set(names)


def test_gap_laws_need_slider_and_several_velocities(tmp_path):
    with pytest.raises(ValueError, match="needs column and slider"):
        held([sd.column_velocity(tmp_path)], column_law="K_moves")
    with pytest.raises(ValueError, match="needs column and slider"):
        held([sd.column_heights(tmp_path), sd.slider(tmp_path)], column_law="shared")
    laws = {law: held([sd.column_velocity(tmp_path), sd.slider(tmp_path)], column_law=law)
            for law in ("shared", "K_moves", "mu_differs")}
    assert "b" not in laws["shared"] and "kappa" in laws["K_moves"]
    assert "b_col" in laws["mu_differs"]


def test_fixed_parameter_that_the_model_does_not_hold_is_refused(tmp_path):
    with pytest.raises(ValueError, match="not a parameter of this model"):
        build_model(load_datasets([sd.column_heights(tmp_path)]), fixed={"beta_s": 0.02})


BUNDLED = sorted(p.name for p in DATA_DIR.glob("*.csv"))


@pytest.mark.parametrize("name", BUNDLED)
def test_logp_and_gradient_finite_at_the_start(name):
    """Each bundled file builds a model whose logp and gradient are finite at the
    data-driven start (where the samplers begin)."""
    spec = build_model([load_dataset(DATA_DIR / name)])
    model = spec.model
    from pymc.initial_point import make_initial_point_fn

    point = make_initial_point_fn(model=model, overrides=spec.initvals, jitter_rvs=set())(0)
    logp = model.compile_logp()(point)
    grad = model.compile_dlogp()(point)
    assert np.isfinite(logp), f"{name}: logp {logp} at the start {spec.initvals}"
    assert np.all(np.isfinite(grad)), f"{name}: gradient {grad} at the start"


def test_product_parameterisation_keeps_the_prior_of_mu(tmp_path):
    """Sampling (K, z = K·µ) with density π_K(K)·π_µ(z/K)/K is the prior of (K, µ):
    at a fixed K the prior terms of the model, as a function of z, integrate to 1
    over z (the 1/K Jacobian is right)."""
    import pytensor

    spec = build_model(load_datasets([sd.column_heights(tmp_path)]))
    model = spec.model
    k = 1.1
    terms = pytensor.function([model["K"], model["p"]],
                              model["prior_mu_d_ref"], on_unused_input="ignore")
    z = np.linspace(1e-6, 1.0, 20001)
    density = np.exp([terms(k, zi) for zi in z])
    total = np.trapezoid(density, z)
    assert abs(total - 1.0) < 1e-3, f"∫ π_µ(z/K)/K dz = {total}, expected 1"
